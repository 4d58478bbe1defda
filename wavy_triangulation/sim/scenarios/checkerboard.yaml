# A 10x8-square board under water seen through the flat ports, no water surface in between
# (air_index = water index), in many poses: for the calibration. Frames 0-11: ~0.9 m away,
# seen by both cameras (the rig extrinsics). Frames 12-23 (left) and 24-35 (right): about
# 0.43 m from one port, tilted up to 35 deg, filling that camera's view: the wide ray angles
# at the image's edges are what separate the air gap from the board distance (Agrawal §7;
# with the far poses alone its standard error is 24-35 %, with these 4 %).
name: checkerboard
fps: 10
frames: 36
rig: {cameras: 2, baseline: 0.275, depth: 0.10, focal_px: 500.0, size: [640, 480], air_index: 1.333,
      housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]}}
waves: {mode: flat}
targets:
  - center: [0.0, 0.0, 0.9]
    size: [0.3, 0.24]
    texture: checkerboard 10x8
    poses:   # x, y, z (m), roll, pitch, yaw (deg)
      - [0.0, 0.0, 0.90, 0, 0, 0]
      - [0.05, 0.02, 0.85, 15, 0, 5]
      - [-0.05, -0.02, 0.95, -15, 0, -5]
      - [0.0, 0.04, 0.88, 0, 20, 10]
      - [0.02, -0.04, 0.92, 0, -20, -10]
      - [0.06, 0.0, 1.00, 10, 10, 30]
      - [-0.03, 0.0, 0.88, -10, -10, -30]
      - [0.0, 0.0, 1.05, 20, -15, 0]
      - [0.03, 0.03, 0.80, -20, 15, 15]
      - [-0.03, -0.03, 0.90, 5, 25, -15]
      - [0.0, 0.05, 0.95, -5, -25, 45]
      - [0.0, -0.05, 0.87, 25, 5, -45]
      # close to the left port (camera at x = -0.1375), then the right (x = +0.1375)
      - [-0.116, -0.038, 0.439, -20, -33, -16]
      - [-0.138, 0.029, 0.426, 32, -18, 3]
      - [-0.117, -0.005, 0.426, 28, -24, -7]
      - [-0.133, 0.001, 0.434, 16, -5, -3]
      - [-0.131, 0.008, 0.431, -4, -11, 4]
      - [-0.151, -0.016, 0.433, -25, 20, 2]
      - [-0.16, 0.01, 0.422, 14, 18, 0]
      - [-0.152, -0.021, 0.418, -25, -4, -8]
      - [-0.137, 0.001, 0.435, -22, -17, 4]
      - [-0.136, 0.021, 0.434, 28, 10, 4]
      - [-0.14, -0.026, 0.411, -26, 20, 3]
      - [-0.132, -0.02, 0.419, -29, 3, 3]
      - [0.154, -0.005, 0.439, -23, -17, 6]
      - [0.12, -0.011, 0.433, 4, 1, 0]
      - [0.11, -0.02, 0.437, -18, -3, -8]
      - [0.142, 0.034, 0.43, 31, 11, 1]
      - [0.125, 0.002, 0.426, 32, 13, 5]
      - [0.129, 0.019, 0.429, 14, 2, 0]
      - [0.124, -0.001, 0.423, -5, 3, 0]
      - [0.149, -0.019, 0.434, -22, -14, 2]
      - [0.128, -0.005, 0.421, 12, 15, 5]
      - [0.133, 0.02, 0.419, 17, -9, 7]
      - [0.142, 0.012, 0.427, 25, -5, -6]
      - [0.142, 0.012, 0.439, 28, -27, 0]

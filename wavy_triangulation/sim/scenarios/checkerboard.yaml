# A 10x8-square board under water seen through the flat ports, no water surface in between
# (air_index = water index), in many poses: for the calibration issue.
name: checkerboard
fps: 10
frames: 12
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

# A board under water seen through the flat ports, no water surface in between (air_index = water):
# for the calibration issue. (Board poses beyond this one are still to come.)
name: checkerboard
fps: 10
frames: 3
rig: {cameras: 2, baseline: 0.275, depth: 0.10, focal_px: 500.0, size: [640, 480], air_index: 1.333,
      housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]}}
waves: {mode: flat}
targets:
  - {center: [0.0, 0.0, 0.9], size: [0.4, 0.32], texture: checkerboard 10x8}

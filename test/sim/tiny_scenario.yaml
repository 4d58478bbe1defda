# A small, fast scenario for the tests: 160x120 images, 3 frames, gentle lab ripples.
name: tiny
fps: 30
frames: 3
rig: {cameras: 2, baseline: 0.275, depth: 0.12, focal_px: 140.0, size: [160, 120]}
waves:
  mode: lab
  ripples: [[0.0015, 0.09, 20.0, 0.0], [0.001, 0.05, -60.0, 1.0]]
targets:
  - {center: [0.0, 0.0, 1.2], size: [1.2, 1.0], texture: grace_hopper.jpg}

# Alterman et al. 2017 §7.1: lab tank, cameras 10 cm deep, hand-made waves (ripple trains),
# objects about 82 and 133 cm from the cameras.
name: lab_tank
fps: 30
frames: 30
rig:
  cameras: 2
  baseline: 0.275
  depth: 0.10
  focal_px: 500.0
  size: [640, 480]
  housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]}
waves:
  mode: lab
  ripples: [[0.003, 0.12, 10.0, 0.0], [0.002, 0.07, 75.0, 1.3], [0.0012, 0.04, -40.0, 2.1]]
targets:
  - {center: [0.14, 0.08, 0.82], size: [0.3, 0.3], texture: grace_hopper.jpg}
  - {center: [0.0, -0.08, 1.33], size: [0.8, 0.6], texture: grace_hopper.jpg}

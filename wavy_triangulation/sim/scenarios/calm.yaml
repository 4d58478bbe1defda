# Flat water: the closed-form limit (renders exactly x_flat).
name: calm
fps: 30
frames: 5
rig: {cameras: 2, baseline: 0.275, depth: 0.15, focal_px: 500.0, size: [640, 480]}
waves: {mode: flat}
targets:
  - {center: [0.0, 0.0, 1.45], size: [1.2, 1.0], texture: grace_hopper.jpg}

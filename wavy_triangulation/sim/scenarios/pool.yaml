# Alterman et al. 2017 §6 / §7.2: pool, wind 2.5 m/s, 2 cm peak to peak, baseline 27.5 cm, 15 cm deep,
# targets 1.3-1.8 m up.
name: pool
fps: 30
frames: 30
rig:
  cameras: 2
  baseline: 0.275
  depth: 0.15
  tilt_deg: 0.0
  focal_px: 500.0
  size: [640, 480]
  distortion: [-0.05, 0.01, 0.0, 0.0, 0.0]
  housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]}
waves: {mode: spectral, wind_speed: 2.5, peak_to_peak: 0.02, seed: 1}
targets:
  - {center: [-0.15, 0.0, 1.45], size: [0.9, 0.9], texture: grace_hopper.jpg}
  - {center: [0.35, 0.1, 1.8], size: [0.8, 0.8], texture: grace_hopper.jpg}

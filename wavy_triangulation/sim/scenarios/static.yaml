# A still scene under the pool's waves, for learning Sigma_x (§3.1): 4 s of static targets.
name: static
fps: 30
frames: 120
rig: {cameras: 2, baseline: 0.275, depth: 0.15, focal_px: 500.0, size: [640, 480],
      housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]}}
waves: {mode: spectral, wind_speed: 2.5, peak_to_peak: 0.02, seed: 3}
targets:
  - {center: [0.0, 0.0, 1.4], size: [1.4, 1.1], texture: grace_hopper.jpg}

# Rougher water than the paper's pool: 5 m/s wind, 4 cm peak to peak.
name: rough
fps: 30
frames: 30
rig: {cameras: 2, baseline: 0.275, depth: 0.15, focal_px: 500.0, size: [640, 480],
      housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]}}
waves: {mode: spectral, wind_speed: 5.0, peak_to_peak: 0.04, seed: 2}
targets:
  - {center: [0.0, 0.0, 1.5], size: [1.2, 1.0], texture: grace_hopper.jpg}

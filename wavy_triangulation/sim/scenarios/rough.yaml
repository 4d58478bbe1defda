# Rough water: 5 m/s wind, 10 cm peak to peak, broad spreading, on the pool rig (baseline
# 27.5 cm, cameras 15 cm deep, 640x480, f = 500 px), looking up at four textured boards 1.35,
# 1.45, 1.55 and 1.7 m up filling ~85 % of both views (a photo and three seeded noise
# patterns, none repeated). 600 frames = 20 s; sigma >= 12 px per axis.
#
# `wavy-triangulation simulate rough --output D --stats --frames 1` (240 frames x 100 points):
#   left: sigma = 14.86 px (x), 14.50 px (y); right: 13.75 px (x), 13.99 px (y)
#   cross-view correlation 0.089 (x, along the baseline), 0.229 (y)
#   lag-1 autocorrelation 0.575 (x), 0.612 (y)
#   correlation time 2 frames to 1/e, 5 frames to 0
#   single-frame ML error eps_A (N = 1): mean 0.299 m (17.5 % of the range), median 0.208 m,
#   points 1.38-2.05 m away (the paper's simulated pool: eps_A = 0.34 m)
name: rough
fps: 30
frames: 600
rig: {cameras: 2, baseline: 0.275, depth: 0.15, focal_px: 500.0, size: [640, 480],
      housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]}}
waves: {mode: spectral, wind_speed: 5.0, peak_to_peak: 0.10, spreading: 0.5, seed: 2}
# eta stays within -0.071 .. +0.069 m over 20 s: the ports (13 mm above the lenses) stay 6.6 cm under water
targets:
  - {center: [0.55, -0.36, 1.35], size: [0.95, 0.64], texture: noise 4}
  - {center: [-0.5, -0.36, 1.45], size: [0.9, 0.66], texture: grace_hopper.jpg}
  - {center: [0.62, 0.4, 1.55], size: [1.05, 0.7], texture: noise 5}
  - {center: [-0.58, 0.42, 1.7], size: [1.1, 0.76], texture: noise 6}

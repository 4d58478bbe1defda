# The distortion regime of Alterman et al. 2017's pool (§6, §7.2) for long sequences: the pool
# rig (baseline 27.5 cm, cameras 15 cm deep, 640x480, f = 500 px) under 6 cm peak-to-peak wind
# waves with broad spreading (so both image axes are distorted alike), looking up at four
# textured boards 1.3, 1.5, 1.7 and 1.9 m up that fill ~83 % of both views without occluding
# one another (a photo and three seeded noise patterns: no texture repeats, so the stereo
# matcher's ratio test is not fooled). 600 frames = 20 s.
#
# `wavy-triangulation simulate paper --output D --stats --frames 1` (240 frames x 100 points):
#   left: sigma = 7.56 px (x), 6.85 px (y); right: 7.78 px (x), 6.72 px (y)
#   cross-view correlation 0.131 (x, along the baseline), 0.247 (y)   (paper: 0.12 / 0.16)
#   lag-1 autocorrelation 0.601 (x), 0.553 (y)                          (paper: ~0.6)
#   correlation time 2 frames to 1/e, 5 frames to 0
#   single-frame ML error eps_A (N = 1): mean 0.172 m (9.4 % of the range), median 0.128 m,
#   points 1.33-2.29 m away
# The paper's single-frame eps_A = 0.34 m (its simulated pool) is not reached at this sigma:
# in this geometry eps_A grows ~0.02 m per px of sigma, so 0.3 m needs sigma ~14 px, the
# `rough` scene (eps_A 0.30 m). This scene keeps sigma at the issue's "pool-like" ~7 px.
name: paper
fps: 30
frames: 600
rig: {cameras: 2, baseline: 0.275, depth: 0.15, focal_px: 500.0, size: [640, 480],
      distortion: [-0.05, 0.01, 0.0, 0.0, 0.0], housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]}}
waves: {mode: spectral, wind_speed: 2.5, peak_to_peak: 0.06, spreading: 0.5, seed: 11}
# eta stays within -0.037 .. +0.043 m over 20 s: the ports (13 mm above the lenses) stay 9.6 cm under water
targets:
  - {center: [-0.52, -0.34, 1.3], size: [0.9, 0.6], texture: grace_hopper.jpg}
  - {center: [0.58, -0.38, 1.5], size: [1.0, 0.68], texture: noise 1}
  - {center: [-0.62, 0.42, 1.7], size: [1.1, 0.72], texture: noise 2}
  - {center: [0.68, 0.46, 1.9], size: [1.2, 0.8], texture: noise 3}

# A sea state that grows during the sequence: the paper scene (pool rig, baseline 27.5 cm,
# cameras 15 cm deep, 640x480, f = 500 px; the same four boards 1.3-1.9 m up and the same
# wind sea, seed 11) with the waves starting at a third of paper's height (2.1 cm peak to
# peak) and their elevation, so their slopes and the distortion, ramped linearly 4x over the
# 20 s (waves.ramp: eta(t) x a(t), a = 1 at 0 s -> 4 at 20 s; sim/wave_ramp.py).
# The sidecar's distortion_sigma_px gives the true sigma of every frame (sim/distortion_sigma.py).
#
# True sigma (rms of x(t) - x_flat over 256 target points) per frame, left x/y, right x/y (px):
#   frame 0: 2.14/2.74, 2.07/4.35;   frame 300: 4.66/5.59, 4.46/6.14;   frame 599: 7.47/6.65, 9.83/9.02
#   rms over the first second (frames 0-29): 2.26/2.36, 2.07/2.72; over the last (570-599): 10.21/9.67, 10.49/8.88
#   the same waves unramped (a = 1), rms over the 20 s: 2.42/2.44, 2.53/2.33: ~2.4 px x a(t), ~2.5 -> ~10 px
# A single frame's sigma swings by tens of % with the waves in view (1.4 .. 17.2 px over the
# run); its ratio to the same frame unramped is a(t) to within 4 % in 90 % of frames and views
# (median 1.000; the spread grows with a: refraction is not quite linear in the slope).
name: growing_sea
fps: 30
frames: 600
rig: {cameras: 2, baseline: 0.275, depth: 0.15, focal_px: 500.0, size: [640, 480],
      distortion: [-0.05, 0.01, 0.0, 0.0, 0.0], housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]}}
waves: {mode: spectral, wind_speed: 2.5, peak_to_peak: 0.021, spreading: 0.5, seed: 11,
        ramp: {start_s: 0.0, duration_s: 20.0, factor: 4.0}}
# eta (ramped) stays within -0.048 .. +0.052 m over the 20 s (every frame): the ports (13 mm above the
# lenses) stay at least 8.9 cm under water
targets:
  - {center: [-0.52, -0.34, 1.3], size: [0.9, 0.6], texture: grace_hopper.jpg}
  - {center: [0.58, -0.38, 1.5], size: [1.0, 0.68], texture: noise 1}
  - {center: [-0.62, 0.42, 1.7], size: [1.1, 0.72], texture: noise 2}
  - {center: [0.68, 0.46, 1.9], size: [1.2, 0.8], texture: noise 3}

# The paper regime (rig, waves and the four boards of paper.yaml) seen from a moored buoy: the rig
# heaves +-3 cm at 0.45 Hz, rolls +-4 deg at 0.33 Hz and pitches +-3 deg at 0.27 Hz (no horizontal
# motion), 600 frames = 20 s. Each camera is rendered where the buoy has it at its own stamp; the
# bag carries /rig/imu (100 Hz, attitude +-0.05 deg white noise, exact rates), /rig/pressure
# (20 Hz, absolute, +-5 Pa) and /rig/odom (50 Hz, +-2 mm, +-0.05 deg), all from the same pose.
#
# Ports stay under water: the highest port top (13 mm above the lens, 2 cm rim) reaches
# z = 0.051 m in the 20 s (0.052 m with heave, roll and pitch at their extremes together: the
# scenario check) against the mean level 0.15 m; under the paper's waves (eta -0.037 .. +0.043 m)
# the thinnest water over a port is 0.084 m (at t = 5.0 s).
# Of the sample points (8 x 8 per board) in both views at frame 0, 90 % are in both views at the
# last frame (80 % at the worst frame): the boards wobble in the view, none leaves it. They cover
# 67 .. 84 % of the left image (mean 77 %; 83 % at rest).
name: buoy
fps: 30
frames: 600
rig: {cameras: 2, baseline: 0.275, depth: 0.15, focal_px: 500.0, size: [640, 480],
      distortion: [-0.05, 0.01, 0.0, 0.0, 0.0], housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]},
      motion: {kind: buoy, heave_m: 0.03, heave_hz: 0.45, roll_deg: 4.0, roll_hz: 0.33, pitch_deg: 3.0,
               pitch_hz: 0.27, sensors: [imu, pressure, odom]}}
waves: {mode: spectral, wind_speed: 2.5, peak_to_peak: 0.06, spreading: 0.5, seed: 11}
targets:
  - {center: [-0.52, -0.34, 1.3], size: [0.9, 0.6], texture: grace_hopper.jpg}
  - {center: [0.58, -0.38, 1.5], size: [1.0, 0.68], texture: noise 1}
  - {center: [-0.62, 0.42, 1.7], size: [1.1, 0.72], texture: noise 2}
  - {center: [0.68, 0.46, 1.9], size: [1.2, 0.8], texture: noise 3}

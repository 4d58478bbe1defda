# The paper regime (its rig and waves) on a drifting vehicle: 0.12 m/s forward (along the rig's
# x, the baseline), 0.03 m/s to its left, the heading turning at 3 deg/s (an arc: after 20 s the
# rig is 2.36 m away at (1.70, 1.64) m, heading 60 deg), rolling +-2 deg at 0.3 Hz. 600 frames =
# 20 s. The bag carries /rig/odom (50 Hz, +-2 mm, +-0.05 deg) and /rig/imu (100 Hz, +-0.05 deg).
#
# Targets: a field of 24 boards (1.0 x 0.75 m, each its own seeded noise, so nothing repeats) on
# one plane rising across the track (40 deg, the mean direction of the drift): rows at 1.30,
# 1.53, 1.77 and 2.00 m, so every frame sees the whole range of heights, six boards along the
# track so new boards enter as old ones leave. Boards on one plane seen from below never occlude
# one another (checked: no sample point is hidden in any frame). They cover 80 .. 84 % of the
# left image over the sequence.
# Of the sample points (8 x 8 per board) in both views at frame 0: 56 % are still in both views
# at frame 150 (5 s), 34 % at frame 300, 5 % at frame 450 and none (0 %) at the last frame: the
# rig drifts further than the view is wide (even a plane at 2.0 m keeps only 2 % to the end).
#
# Ports stay under water: the highest port top (13 mm above the lens, 2 cm rim) reaches
# z = 0.014 m against the mean level 0.15 m; under the waves along the path the thinnest water
# over a port is 0.105 m. The rig crosses 2.4 m of the 4 m periodic wave field: it never sees
# the same water twice.
name: drift
fps: 30
frames: 600
rig: {cameras: 2, baseline: 0.275, depth: 0.15, focal_px: 500.0, size: [640, 480],
      distortion: [-0.05, 0.01, 0.0, 0.0, 0.0], housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]},
      motion: {kind: drift, forward_mps: 0.12, sideways_mps: 0.03, yaw_rate_dps: 3.0, roll_deg: 2.0, roll_hz: 0.3,
               sensors: [odom, imu]}}
waves: {mode: spectral, wind_speed: 2.5, peak_to_peak: 0.06, spreading: 0.5, seed: 11}
targets:
  - {center: [-0.341, -2.083, 1.300], size: [1.0, 0.75], texture: noise 11, rpy: [15.93, 0.0, 40.0]}
  - {center: [0.501, -1.375, 1.300], size: [1.0, 0.75], texture: noise 12, rpy: [15.93, 0.0, 40.0]}
  - {center: [1.344, -0.668, 1.300], size: [1.0, 0.75], texture: noise 13, rpy: [15.93, 0.0, 40.0]}
  - {center: [2.187, 0.039, 1.300], size: [1.0, 0.75], texture: noise 14, rpy: [15.93, 0.0, 40.0]}
  - {center: [3.029, 0.746, 1.300], size: [1.0, 0.75], texture: noise 15, rpy: [15.93, 0.0, 40.0]}
  - {center: [3.872, 1.453, 1.300], size: [1.0, 0.75], texture: noise 16, rpy: [15.93, 0.0, 40.0]}
  - {center: [-0.867, -1.456, 1.533], size: [1.0, 0.75], texture: noise 17, rpy: [15.93, 0.0, 40.0]}
  - {center: [-0.024, -0.749, 1.533], size: [1.0, 0.75], texture: noise 18, rpy: [15.93, 0.0, 40.0]}
  - {center: [0.819, -0.042, 1.533], size: [1.0, 0.75], texture: noise 19, rpy: [15.93, 0.0, 40.0]}
  - {center: [1.661, 0.665, 1.533], size: [1.0, 0.75], texture: noise 20, rpy: [15.93, 0.0, 40.0]}
  - {center: [2.504, 1.372, 1.533], size: [1.0, 0.75], texture: noise 21, rpy: [15.93, 0.0, 40.0]}
  - {center: [3.347, 2.079, 1.533], size: [1.0, 0.75], texture: noise 22, rpy: [15.93, 0.0, 40.0]}
  - {center: [-1.392, -0.830, 1.767], size: [1.0, 0.75], texture: noise 23, rpy: [15.93, 0.0, 40.0]}
  - {center: [-0.549, -0.123, 1.767], size: [1.0, 0.75], texture: noise 24, rpy: [15.93, 0.0, 40.0]}
  - {center: [0.293, 0.584, 1.767], size: [1.0, 0.75], texture: noise 25, rpy: [15.93, 0.0, 40.0]}
  - {center: [1.136, 1.291, 1.767], size: [1.0, 0.75], texture: noise 26, rpy: [15.93, 0.0, 40.0]}
  - {center: [1.979, 1.998, 1.767], size: [1.0, 0.75], texture: noise 27, rpy: [15.93, 0.0, 40.0]}
  - {center: [2.821, 2.705, 1.767], size: [1.0, 0.75], texture: noise 28, rpy: [15.93, 0.0, 40.0]}
  - {center: [-1.917, -0.204, 2.000], size: [1.0, 0.75], texture: noise 29, rpy: [15.93, 0.0, 40.0]}
  - {center: [-1.075, 0.503, 2.000], size: [1.0, 0.75], texture: noise 30, rpy: [15.93, 0.0, 40.0]}
  - {center: [-0.232, 1.210, 2.000], size: [1.0, 0.75], texture: noise 31, rpy: [15.93, 0.0, 40.0]}
  - {center: [0.611, 1.917, 2.000], size: [1.0, 0.75], texture: noise 32, rpy: [15.93, 0.0, 40.0]}
  - {center: [1.453, 2.624, 2.000], size: [1.0, 0.75], texture: noise 33, rpy: [15.93, 0.0, 40.0]}
  - {center: [2.296, 3.331, 2.000], size: [1.0, 0.75], texture: noise 34, rpy: [15.93, 0.0, 40.0]}

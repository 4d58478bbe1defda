# The drift scene's vehicle (its rig, waves and motion: 0.12 m/s forward, 0.03 m/s to the left, the
# heading turning at 3 deg/s, rolling +-2 deg at 0.3 Hz; 600 frames = 20 s, /rig/odom and /rig/imu) under
# something far: a deck 5.0 m above the cameras, nine boards of 3.5 x 3.5 m (each its own seeded noise) on one
# horizontal plane, 10.5 x 10.5 m about the middle of the track. The view is 6.4 x 4.8 m there, so the rig's
# 2.4 m of drift does not carry it past what it saw first, but its 60 deg of yaw turns every patch in the
# image: a template kept from birth no longer matches after ~10 s (vision.template_map).
#
# The boards fill the whole left image in every frame (a pixel grid checked every 50 frames). Of the sample
# points (8 x 8 per board) in both views at frame 0, 86 % are in both views at frame 150, 74 % at 300, 53 %
# at the last; of those in view at the last frame, the median one has been in view for 84 % of the frames
# (drift.yaml: 25 %), so a landmark that lives as long as its point is in view can meet an age target
# that the drift scene's cannot.
name: drift_far
fps: 30
frames: 600
rig: {cameras: 2, baseline: 0.275, depth: 0.15, focal_px: 500.0, size: [640, 480],
      distortion: [-0.05, 0.01, 0.0, 0.0, 0.0], housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]},
      motion: {kind: drift, forward_mps: 0.12, sideways_mps: 0.03, yaw_rate_dps: 3.0, roll_deg: 2.0, roll_hz: 0.3,
               sensors: [odom, imu]}}
waves: {mode: spectral, wind_speed: 2.5, peak_to_peak: 0.06, spreading: 0.5, seed: 11}
targets:
  - {center: [-2.650, -2.680, 5.000], size: [3.5, 3.5], texture: noise 40, rpy: [0.0, 0.0, 0.0]}
  - {center: [0.850, -2.680, 5.000], size: [3.5, 3.5], texture: noise 41, rpy: [0.0, 0.0, 0.0]}
  - {center: [4.350, -2.680, 5.000], size: [3.5, 3.5], texture: noise 42, rpy: [0.0, 0.0, 0.0]}
  - {center: [-2.650, 0.820, 5.000], size: [3.5, 3.5], texture: noise 43, rpy: [0.0, 0.0, 0.0]}
  - {center: [0.850, 0.820, 5.000], size: [3.5, 3.5], texture: noise 44, rpy: [0.0, 0.0, 0.0]}
  - {center: [4.350, 0.820, 5.000], size: [3.5, 3.5], texture: noise 45, rpy: [0.0, 0.0, 0.0]}
  - {center: [-2.650, 4.320, 5.000], size: [3.5, 3.5], texture: noise 46, rpy: [0.0, 0.0, 0.0]}
  - {center: [0.850, 4.320, 5.000], size: [3.5, 3.5], texture: noise 47, rpy: [0.0, 0.0, 0.0]}
  - {center: [4.350, 4.320, 5.000], size: [3.5, 3.5], texture: noise 48, rpy: [0.0, 0.0, 0.0]}

# Lab tank rig of Alterman et al. 2017 §7.1 (the `lab_tank` scenario, bags/lab_tank): two
# cameras 10 cm below the surface, baseline 27.5 cm, looking up through flat acrylic ports
# at hand-made ripple trains; objects ~82 and ~133 cm from the cameras.
# Frame: "rig", gravity-aligned, +z to the zenith, origin midway between the cameras.
# rpy = 0 means the camera looks straight up (image right = rig +x, image down = rig +y).
#
# Sigma_x (distortion.covariance, px^2 of the 640x480 images): the covariance of the scene's
# exact distortions (true distorted minus flat pixels of 5x5 points per object over 240
# frames, `sim.distortion_statistics.true_pixels` on the lab_tank scenario; its
# `simulate lab_tank --stats`: sigma 27.5 / 25.3 px (x / y) left, 24.8 / 24.3 px right,
# lag-1 0.38 / 0.37, cross-view correlation 0.67 / 0.79). `learn-distortion` could not measure
# it: on `simulate lab_tank --frames 90` tracks last 1-3 frames at this distortion whatever
# starting Sigma_x (9, 100, 400, 900 px^2): "only 0 tracks lasted 8 frames"; with
# --min-frames 3 it fits 246 px (x) from tracks that jumped. Re-learn it once the tracker
# follows sigma ~25 px (issue 15, point 3):
#   wavy-triangulation learn-distortion STATIC_LAB_BAG --params config/lab_tank.yaml --output learned.yaml
/**/triangulation_node:  # any namespace: `run ... -- -r __ns:=/rig1` reads it too
  ros__parameters:
    frame_id: rig
    water:
      index: 1.333
      air_index: 1.0
      surface_height: 0.10          # m; replaced by /rig/pressure when it arrives
      density: 1000.0               # kg/m^3 (fresh water)
      atmospheric_pressure: 101325.0
      pressure_sensor_z: 0.0        # the pressure sensor sits at the rig origin
    cameras: [left, right]
    left:
      camera_info_topic: /stereo/left/camera_info
      image_topic: /stereo/left/image_raw
      position: [-0.1375, 0.0, 0.0]
      rpy: [0.0, 0.0, 0.0]
      housing:
        normal: [0.0, 0.0, 1.0]
        distances: [0.005, 0.008]   # 5 mm air gap, 8 mm acrylic
        indices: [1.0, 1.49, 1.333]
      distortion:
        covariance: [755.9, -54.8, -54.8, 642.3]   # px^2, row-major (see the header)
    right:
      camera_info_topic: /stereo/right/camera_info
      image_topic: /stereo/right/image_raw
      position: [0.1375, 0.0, 0.0]
      rpy: [0.0, 0.0, 0.0]
      housing:
        normal: [0.0, 0.0, 1.0]
        distances: [0.005, 0.008]
        indices: [1.0, 1.49, 1.333]
      distortion:
        covariance: [612.8, -61.0, -61.0, 588.7]

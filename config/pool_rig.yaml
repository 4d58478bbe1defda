# Pool rig of Alterman et al. 2017 §6/§7.2: two cameras 15 cm below the surface,
# baseline 27.5 cm, looking up through flat acrylic ports.
# Frame: "rig", gravity-aligned, +z to the zenith, origin midway between the cameras.
# rpy = 0 means the camera looks straight up (image right = rig +x, image down = rig +y).
/**/triangulation_node:  # any namespace: `run ... -- -r __ns:=/rig1` reads it too
  ros__parameters:
    frame_id: rig
    water:
      index: 1.333
      air_index: 1.0
      surface_height: 0.15          # m; replaced by /rig/pressure when it arrives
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
    right:
      camera_info_topic: /stereo/right/camera_info
      image_topic: /stereo/right/image_raw
      position: [0.1375, 0.0, 0.0]
      rpy: [0.0, 0.0, 0.0]
      housing:
        normal: [0.0, 0.0, 1.0]
        distances: [0.005, 0.008]
        indices: [1.0, 1.49, 1.333]

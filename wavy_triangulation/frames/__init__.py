"""Input messages -> paired multi-camera frames (no ROS): decoding, pairing, lenses, water height."""

"""Input messages -> paired multi-camera frames (no ROS): decoding, pairing, lenses, water height, attitude,
and with a pose source the rig's pose per camera (``rig_pose_source``: Odometry, or Imu + pressure).

:class:`FrameAssembler` is the one place frames are made; the bag reader (``bag.stereo_frames``)
and the live node (``ros.node``) both feed it.
"""
from .frame_assembler import FrameAssembler, InputProblem, InputReport, compressed_topic
from .stereo_frame import StereoFrame

__all__ = ['FrameAssembler', 'InputProblem', 'InputReport', 'StereoFrame', 'compressed_topic']

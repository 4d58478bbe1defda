"""A recorded bag as a sequence of approximately paired multi-camera frames (no ROS).

For each camera of the rig the image topic is read raw (``image_topic``) or
compressed (``image_topic + '/compressed'``), whichever the bag has, with its
CameraInfo and the FluidPressure topic (``pressure_topic``; None: no water height
from pressure), with a pose source (``pose``) its Odometry (``odom_topic``) or Imu
(``imu_topic``) -- ``Settings.pose_topics`` names the one to read --, in log-time order,
and fed to a
:class:`~wavy_triangulation.frames.FrameAssembler` holding each frame until the log
passes its stamp (pairing, decoding, refused CameraInfo and problems: see there).
``report``, if given, is filled as the bag is read: what came in per topic and what
became of it (``InputReport``), so a caller can say why nothing came out.
"""
from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from ..frames import FrameAssembler, InputReport, StereoFrame
from ..frames.pairing import DEFAULT_JUMP_NS, DEFAULT_SLOP_NS
from ..frames.rig_pose_source import PoseSourceParams
from ..rig import RigConfig
from ..settings.table import default
from .reader import BagReadError, read_messages


def stereo_frames(bag: str | Path, rig: RigConfig, *, slop_ns: int = DEFAULT_SLOP_NS,
                  queue_size: int = default('queue_size'), jump_ns: int = DEFAULT_JUMP_NS,
                  pressure_topic: str | None = default('pressure_topic'), imu_topic: str | None = None,
                  odom_topic: str | None = None, pose: PoseSourceParams | None = None,
                  report: InputReport | None = None, images_from_ns: int | None = None,
                  images_to_ns: int | None = None) -> Iterator[StereoFrame]:
    """Paired frames of ``bag`` in time order (see the module docstring); ``pressure_topic`` None: no
    pressure is read (the water height stays the parameter's); ``imu_topic``, ``odom_topic`` None: not read.
    ``images_from_ns`` / ``images_to_ns``: images logged more than the pairing slop before / after them are
    neither decoded nor paired (a time chunk of a long bag); of the other topics before it only the last
    message of each is read (the bag is not read before it: ``read_messages``' ``start_ns``), and reading
    stops once the log passes ``images_to_ns`` by more than the slop."""
    early = None if images_from_ns is None else images_from_ns - slop_ns
    late = None if images_to_ns is None else images_to_ns + slop_ns
    frames = FrameAssembler(rig, hold_frames=True, slop_ns=slop_ns, queue_size=queue_size, jump_ns=jump_ns,
                            pressure_topic=pressure_topic, imu_topic=imu_topic, odom_topic=odom_topic, pose=pose,
                            report=report)
    images = frames.image_topics
    messages = read_messages(bag, topics=frames.topics, start_ns=early,
                             latest=[t for t in frames.topics if t not in images])
    while True:
        try:
            item = next(messages, None)
        except BagReadError:  # the bag breaks off: the frame in hand is complete, then say why
            yield from frames.release_held()
            raise
        if item is None or late is not None and item.log_time_ns > late:
            break
        if early is not None and item.log_time_ns < early and item.topic in images:
            continue
        yield from frames.add(item.topic, item.message, log_time_ns=item.log_time_ns)
    yield from frames.finish()

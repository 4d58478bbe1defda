"""The ROS 2 Jazzy typestore (rosbags) that outputs and bags are serialised with, and its Header.

rosbags is a library (no ROS installation, no rclpy): it lets the core serialise a message to
the CDR bytes a rosbag2 writer stores and rclpy's ``Publisher.publish(bytes)`` sends as they are.
"""
from __future__ import annotations

from typing import Any

from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def header(stamp_ns: int, frame_id: str) -> Any:
    """``std_msgs/msg/Header`` (typestore message) of a stamp in integer nanoseconds."""
    types = TYPESTORE.types
    return types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
        frame_id=frame_id)

"""Message stamps as integer nanoseconds (no ROS; headers are duck-typed)."""
from __future__ import annotations

from typing import Any


def stamp_ns(header: Any) -> int:
    """Integer nanoseconds of a ``std_msgs/Header`` stamp (``sec``, ``nanosec``)."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)

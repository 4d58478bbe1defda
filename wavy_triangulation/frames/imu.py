"""The rig's attitude from a sensor_msgs/Imu orientation (no ROS; the message is duck-typed)."""
from __future__ import annotations

import math
from typing import Any

from ..errors import InputError


def attitude_from_imu(msg: Any) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad, REP 103 fixed-axis XYZ: R = Rz(yaw) Ry(pitch) Rx(roll)) of an Imu's
    ``orientation`` quaternion (normalised first); :class:`InputError` if it is not a rotation or the
    Imu says it has no orientation estimate (``orientation_covariance[0] == -1``, REP 145)."""
    q = msg.orientation
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-6:
        raise InputError(f'Imu orientation is not a unit quaternion (norm {norm:.3g})')
    if len(msg.orientation_covariance) and float(msg.orientation_covariance[0]) == -1.0:
        raise InputError('Imu has no orientation estimate (orientation_covariance[0] = -1)')
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw

"""rclpy input messages -> numpy / wavy_triangulation types.

:func:`stamp_ns` of a header, :func:`image_to_grey` (Image or CompressedImage -> (H, W)
uint8, ``ImageDecodeError`` with a one-line reason), :func:`lens_from_info` (CameraInfo ->
``LensModel``), :func:`attitude_from_imu` (Imu orientation -> roll, pitch, yaw). The outputs
are serialised by ``outputs.encoders`` and published as bytes.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..bag.image_decode import ImageDecodeError, decode_image
from ..geometry import LensModel

__all__ = ['ImageDecodeError', 'stamp_ns', 'image_to_grey', 'lens_from_info', 'attitude_from_imu']


def stamp_ns(header: Any) -> int:
    """Integer nanoseconds of a ``std_msgs/Header`` stamp."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def image_to_grey(msg: Any) -> np.ndarray:
    """(H, W) uint8 grey image of an rclpy Image / CompressedImage (``ImageDecodeError`` if impossible).

    rclpy gives ``data`` as ``array('B')``; ``decode_image`` reads it through the buffer
    protocol (no element-wise copy), so rclpy messages are passed as they are.
    """
    return decode_image(msg)


def lens_from_info(msg: Any) -> LensModel:
    """``LensModel`` of an rclpy CameraInfo (ValueError names the bad field)."""
    return LensModel.from_camera_info(msg)


def attitude_from_imu(msg: Any) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad, REP 103 fixed-axis XYZ) of an Imu orientation; ValueError if unset."""
    q = msg.orientation
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-6:
        raise ValueError(f'Imu orientation is not a unit quaternion (norm {norm:.3g})')
    if len(msg.orientation_covariance) and float(msg.orientation_covariance[0]) == -1.0:
        raise ValueError('Imu has no orientation estimate (orientation_covariance[0] = -1)')
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


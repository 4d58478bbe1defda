"""rclpy messages <-> numpy / wavy_triangulation types, and the output message builders.

Inputs: :func:`stamp_ns` of a header, :func:`image_to_grey` (Image or CompressedImage
-> (H, W) uint8, ``ImageDecodeError`` with a one-line reason), :func:`lens_from_info`
(CameraInfo -> ``LensModel``), :func:`attitude_from_imu` (Imu orientation -> roll,
pitch, yaw). Outputs are built from ``output_layout`` (the same layout as the bag
replay): :func:`point_cloud`, :func:`diagnostic_status`; the MarkerArray is serialised
with numpy (``marker_cdr``) and published as bytes.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from ..frames.image_decode import ImageDecodeError, decode_image
from ..geometry import LensModel
from ..output_layout import CLOUD_DTYPE, cloud_array, cloud_fields
from ..pipeline import FrameEstimates

__all__ = ['ImageDecodeError', 'stamp_ns', 'to_time', 'image_to_grey', 'lens_from_info', 'attitude_from_imu',
           'point_cloud', 'diagnostic_status']


def stamp_ns(header: Any) -> int:
    """Integer nanoseconds of a ``std_msgs/Header`` stamp."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def to_time(ns: int) -> Time:
    """``builtin_interfaces/Time`` of integer nanoseconds."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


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


def point_cloud(est: FrameEstimates, frame_id: str) -> PointCloud2:
    """The ``/wavy_triangulation/points`` cloud of one frame (layout of ``output_layout``)."""
    arr = cloud_array(est)
    msg = PointCloud2()
    msg.header = Header(stamp=to_time(est.stamp_ns), frame_id=frame_id)
    msg.height, msg.width = 1, len(arr)
    msg.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
                  for f in cloud_fields()]
    msg.is_bigendian = False
    msg.point_step = CLOUD_DTYPE.itemsize
    msg.row_step = CLOUD_DTYPE.itemsize * len(arr)
    msg.data = arr.tobytes()
    msg.is_dense = True
    return msg


_LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN, 'error': DiagnosticStatus.ERROR,
           'stale': DiagnosticStatus.STALE}


def diagnostic_status(name: str, hardware_id: str, level: str, message: str,
                      values: Mapping[str, Any]) -> DiagnosticStatus:
    """One ``DiagnosticStatus``; floats are printed with 4 significant digits."""
    def fmt(v: Any) -> str:
        return f'{v:.4g}' if isinstance(v, float) else str(v)
    return DiagnosticStatus(level=_LEVELS[level], name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=fmt(v)) for k, v in values.items()])

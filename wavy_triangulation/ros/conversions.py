"""wavy_triangulation results -> rclpy messages: the output message builders.

Outputs are built from ``output_layout`` (the same layout as the bag replay):
:func:`point_cloud`, :func:`diagnostic_status`; the MarkerArray is serialised with numpy
(``marker_cdr``) and published as bytes. The inputs are read by ``frames`` (no ROS).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from ..output_layout import CLOUD_DTYPE, cloud_array, cloud_fields
from ..pipeline import FrameEstimates

__all__ = ['to_time', 'point_cloud', 'diagnostic_status']


def to_time(ns: int) -> Time:
    """``builtin_interfaces/Time`` of integer nanoseconds."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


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

"""The output topics as rosbags (Jazzy typestore) messages, for the replay's output bag.

Layouts come from ``output_layout`` (shared with the live node, which builds the same
messages with rclpy): PointCloud2 of the estimates, MarkerArray of their boxes,
DiagnosticArray of the pipeline's state, and the replay-only track-pixel cloud.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..output_layout import CLOUD_DTYPE, TRACK_DTYPE, box_markers, cloud_array, cloud_fields, track_array
from ..pipeline import FrameEstimates
from .writer import TYPESTORE, header

_T = TYPESTORE.types

# the output bag's topics (the node publishes the first three under its namespace)
POINTS, BOXES, DIAGNOSTICS, TRACKS = '/wavy_triangulation/points', '/wavy_triangulation/boxes', '/diagnostics', \
    '/wavy_triangulation/track_pixels'
# keys of metadata.yaml's custom_data naming what the output was made from (replay writes them)
INPUT_BAG_KEY, PARAMS_KEY = 'wavy_triangulation.input_bag', 'wavy_triangulation.params'


def _cloud(data: np.ndarray, dtype: np.dtype, stamp_ns: int, frame_id: str) -> Any:
    fields = [_T['sensor_msgs/msg/PointField'](name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
              for f in cloud_fields(dtype)]
    return _T['sensor_msgs/msg/PointCloud2'](
        header=header(stamp_ns, frame_id), height=1, width=len(data), fields=fields, is_bigendian=False,
        point_step=dtype.itemsize, row_step=dtype.itemsize * len(data),
        data=np.frombuffer(data.tobytes(), dtype=np.uint8), is_dense=True)


def point_cloud(est: FrameEstimates, frame_id: str) -> Any:
    """sensor_msgs/PointCloud2 of the estimates (fields of DESIGN.md)."""
    return _cloud(cloud_array(est), CLOUD_DTYPE, est.stamp_ns, frame_id)


def track_pixels(est: FrameEstimates, frame_id: str) -> Any:
    """sensor_msgs/PointCloud2 of every live track's id and pixels in views 0 and 1."""
    return _cloud(track_array(est), TRACK_DTYPE, est.stamp_ns, frame_id)


def marker_array(est: FrameEstimates, frame_id: str, box_color_scale_m: float = 0.2) -> Any:
    """visualization_msgs/MarkerArray: DELETEALL, then one CUBE per estimate's box."""
    marker = _T['visualization_msgs/msg/Marker']
    vec3, quat = _T['geometry_msgs/msg/Vector3'], _T['geometry_msgs/msg/Quaternion']
    point, pose = _T['geometry_msgs/msg/Point'], _T['geometry_msgs/msg/Pose']
    color, duration = _T['std_msgs/msg/ColorRGBA'], _T['builtin_interfaces/msg/Duration']
    texture = _T['sensor_msgs/msg/CompressedImage'](header=header(0, ''), format='', data=np.zeros(0, np.uint8))
    mesh = _T['visualization_msgs/msg/MeshFile'](filename='', data=np.zeros(0, np.uint8))

    def make(mid: int, action: int, centre: np.ndarray, size: np.ndarray, rgba: tuple[float, ...]) -> Any:
        return marker(header=header(est.stamp_ns, frame_id), ns='wavy_triangulation', id=mid, type=marker.CUBE,
                      action=action, pose=pose(position=point(x=float(centre[0]), y=float(centre[1]),
                                                              z=float(centre[2])),
                                               orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0)),
                      scale=vec3(x=float(size[0]), y=float(size[1]), z=float(size[2])),
                      color=color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]), lifetime=duration(sec=0, nanosec=0),
                      frame_locked=False, points=[], colors=[], texture_resource='', texture=texture,
                      uv_coordinates=[], text='', mesh_resource='', mesh_file=mesh,
                      mesh_use_embedded_materials=False)

    zero = np.zeros(3)
    markers = [make(0, marker.DELETEALL, zero, zero, (0.0, 0.0, 0.0, 0.0))]
    markers += [make(b.id, marker.ADD, b.center, b.size, b.rgba) for b in box_markers(est, box_color_scale_m)]
    return _T['visualization_msgs/msg/MarkerArray'](markers=markers)


def diagnostics(stamp_ns: int, name: str, level: int, message: str, values: Mapping[str, object]) -> Any:
    """diagnostic_msgs/DiagnosticArray with one status (level 0 OK, 1 WARN, 2 ERROR)."""
    kv = _T['diagnostic_msgs/msg/KeyValue']
    status = _T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=level, name=name, message=message, hardware_id='wavy_triangulation',
        values=[kv(key=str(k), value=str(v)) for k, v in values.items()])
    return _T['diagnostic_msgs/msg/DiagnosticArray'](header=header(stamp_ns, ''), status=[status])

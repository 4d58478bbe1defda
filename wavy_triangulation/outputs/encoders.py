"""One encoder per output: a frame's estimates -> the serialised (CDR) message of each topic.

The live node publishes these bytes (rclpy ``Publisher.publish(bytes)`` sends them as they
are) and the replay writes them into its output bag (``BagWriter.write_serialized``): live and
replay outputs are byte-identical by construction. Messages are serialised with the Jazzy
typestore of rosbags (no rclpy); the MarkerArray with numpy (``marker_cdr``: rclpy's own
conversion of 200 markers costs ~50 ms).

:class:`OutputEncoder` gives a frame's ``points``, ``boxes`` and ``track_pixels``, and its
``rig_pose`` (a geometry_msgs/PoseStamped in the world frame) when the frame used one;
:func:`diagnostics` a DiagnosticArray of one status (the node's or the replay's);
:func:`distortion_diagnostics` the one of the distortion statistics in use (both write it).
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping
from enum import IntEnum

import numpy as np

from ..estimation.online_distortion import DistortionStatistics
from ..frames.pose_buffer import RigPose
from ..geometry.rotations import matrix_to_quaternion
from ..settings.table import default
from ..pipeline import FrameEstimates
from .layout import cloud_array, cloud_fields, track_array
from .marker_cdr import MarkerArrayEncoder
from .topics import BOXES, DIAGNOSTICS, POINTS, RIG_POSE, TRACK_PIXELS, OutputTopic
from .typestore import TYPESTORE, header


_CLOUD = 'sensor_msgs/msg/PointCloud2'


class DiagnosticLevel(IntEnum):
    """``diagnostic_msgs/DiagnosticStatus`` levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


def encode_cloud(data: np.ndarray, *, stamp_ns: int, frame_id: str) -> bytes:
    """CDR bytes of a ``sensor_msgs/PointCloud2`` of one row of points: ``data`` (N,) is a structured
    array of little-endian float32 / uint32 fields (``layout.CLOUD_DTYPE``, ``TRACK_DTYPE``)."""
    types = TYPESTORE.types
    dtype = data.dtype
    fields = [types['sensor_msgs/msg/PointField'](name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
              for f in cloud_fields(dtype)]
    msg = types[_CLOUD](
        header=header(stamp_ns, frame_id), height=1, width=len(data), fields=fields, is_bigendian=False,
        point_step=dtype.itemsize, row_step=dtype.itemsize * len(data),
        data=np.frombuffer(data.tobytes(), dtype=np.uint8), is_dense=True)
    return bytes(TYPESTORE.serialize_cdr(msg, _CLOUD))


def encode_pose(pose: RigPose, *, stamp_ns: int, frame_id: str) -> bytes:
    """CDR bytes of a ``geometry_msgs/PoseStamped``: ``pose.translation`` (t_world_rig) as the position and
    ``pose.rotation`` (R_world_rig) as the orientation quaternion ``(x, y, z, w)``, ``w >= 0``."""
    types = TYPESTORE.types
    t = np.asarray(pose.translation, dtype=np.float64)
    x, y, z, w = (float(v) for v in matrix_to_quaternion(pose.rotation))
    msg = types[RIG_POSE.msgtype](header=header(stamp_ns, frame_id), pose=types['geometry_msgs/msg/Pose'](
        position=types['geometry_msgs/msg/Point'](x=float(t[0]), y=float(t[1]), z=float(t[2])),
        orientation=types['geometry_msgs/msg/Quaternion'](x=x, y=y, z=z, w=w)))
    return bytes(TYPESTORE.serialize_cdr(msg, RIG_POSE.msgtype))


class OutputEncoder:
    """The serialised outputs of a frame, in the frame ``frame_id``; boxes are fully red from a side of
    ``box_color_scale_m`` (m) up; the rig pose in ``world_frame_id`` (None: ``frame_id``)."""

    def __init__(self, *, frame_id: str, box_color_scale_m: float = default('box_color_scale'),
                 world_frame_id: str | None = None) -> None:
        self.frame_id, self.box_color_scale_m = frame_id, box_color_scale_m
        self.world_frame_id = world_frame_id
        self._boxes = MarkerArrayEncoder(frame_id, box_color_scale_m)

    def points(self, est: FrameEstimates) -> bytes:
        """PointCloud2 of the published estimates (``layout.CLOUD_DTYPE``, one point per track)."""
        return encode_cloud(cloud_array(est), stamp_ns=est.stamp_ns, frame_id=self.frame_id)

    def boxes(self, est: FrameEstimates) -> bytes:
        """MarkerArray: DELETEALL, then one CUBE per published estimate's uncertainty box."""
        return self._boxes.encode(est)

    def track_pixels(self, est: FrameEstimates) -> bytes:
        """PointCloud2 of every live track's id and pixels in views 0 and 1 (``layout.TRACK_DTYPE``)."""
        return encode_cloud(track_array(est), stamp_ns=est.stamp_ns, frame_id=self.frame_id)

    def rig_pose(self, est: FrameEstimates) -> bytes | None:
        """PoseStamped of the rig pose the frame used, stamped with the frame (None: it had none)."""
        if est.pose is None:
            return None
        return encode_pose(est.pose, stamp_ns=est.stamp_ns, frame_id=self.world_frame_id or self.frame_id)

    def frame(self, est: FrameEstimates) -> dict[OutputTopic, bytes]:
        """Every per-frame output of ``est``: topic -> CDR bytes (points, boxes, track pixels, in that order,
        then the rig pose when the frame had one): :meth:`frame_items` collected."""
        return dict(self.frame_items(est))

    def frame_items(self, est: FrameEstimates) -> Iterator[tuple[OutputTopic, bytes]]:
        """The outputs of :meth:`frame` one after the other, each encoded when it is asked for: the node
        publishes the points before the boxes and track pixels are encoded (~2 ms of latency)."""
        yield POINTS, self.points(est)
        yield BOXES, self.boxes(est)
        yield TRACK_PIXELS, self.track_pixels(est)
        pose = self.rig_pose(est)
        if pose is not None:
            yield RIG_POSE, pose


def _value_text(value: object) -> str:
    """A diagnostics value as text: floats with 4 significant digits, anything else as ``str``."""
    return f'{value:.4g}' if isinstance(value, float) else str(value)


def diagnostics(*, stamp_ns: int, level: DiagnosticLevel, name: str, message: str, hardware_id: str,
                values: Mapping[str, object]) -> bytes:
    """CDR bytes of a ``diagnostic_msgs/DiagnosticArray`` with one status; ``values`` become its
    key/value pairs in order (floats printed with 4 significant digits, strings as they are)."""
    types = TYPESTORE.types
    kv = types['diagnostic_msgs/msg/KeyValue']
    status = types['diagnostic_msgs/msg/DiagnosticStatus'](
        level=int(level), name=name, message=message, hardware_id=hardware_id,
        values=[kv(key=str(k), value=_value_text(v)) for k, v in values.items()])
    msg = types[DIAGNOSTICS.msgtype](header=header(stamp_ns, ''), status=[status])
    return bytes(TYPESTORE.serialize_cdr(msg, DIAGNOSTICS.msgtype))


DISTORTION_STATUS = 'wavy_triangulation: distortion'  # the status name readers (the report) look for


def distortion_values(stats: DistortionStatistics, cameras: list[str]) -> dict[str, float]:
    """Per camera: ``<camera>.sigma_x_px``, ``.sigma_y_px``, ``.xy_correlation``, ``.lag1``, ``.residuals``;
    with a shape over the image (``estimation.distortion_shape``) also ``.sigma_ratio_min`` and
    ``.sigma_ratio_max``, the least and most distorted cell's sigma over the view's."""
    sigma, xy = stats.sigma, stats.xy_correlation
    values: dict[str, float] = {}
    for v, name in enumerate(cameras):
        values.update({f'{name}.sigma_x_px': float(sigma[v, 0]), f'{name}.sigma_y_px': float(sigma[v, 1]),
                       f'{name}.xy_correlation': float(xy[v]), f'{name}.lag1': float(stats.lag1[v]),
                       f'{name}.residuals': float(stats.residuals[v]) if len(stats.residuals) else 0.0})
        if stats.shape is not None:
            values.update({f'{name}.sigma_ratio_min': float(np.sqrt(stats.shape.ratios[v].min())),
                           f'{name}.sigma_ratio_max': float(np.sqrt(stats.shape.ratios[v].max()))})
    return values


def distortion_diagnostics(stats: DistortionStatistics, *, stamp_ns: int, cameras: list[str],
                           hardware_id: str = 'wavy_triangulation') -> bytes:
    """A DiagnosticArray with the status ``DISTORTION_STATUS``: each view's online Sigma_x (sigma x, y and
    their correlation) and lag-1 (:func:`distortion_values`); WARN while a sudden change is followed."""
    sudden = [name for name, flag in zip(cameras, stats.sudden) if flag]
    level = DiagnosticLevel.WARN if sudden else DiagnosticLevel.OK
    message = f'sudden change of the distortion in {", ".join(sudden)}: following it' if sudden else 'online'
    return diagnostics(stamp_ns=stamp_ns, level=level, name=DISTORTION_STATUS, message=message,
                       hardware_id=hardware_id, values=distortion_values(stats, cameras))

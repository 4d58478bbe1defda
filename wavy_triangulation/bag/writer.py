"""Writing rosbag2 directories (MCAP storage) with the rig's topics, via ``rosbags``.

Message builders take stamps in integer nanoseconds and build messages of the
ROS 2 Jazzy typestore: CameraInfo (plumb_bob from a ``LensModel``),
CompressedImage (png/jpeg via OpenCV) or raw Image (mono8), FluidPressure, Imu, Odometry.
"""
from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer

from .. import __version__, yaml_io
from ..errors import OutputError
from ..geometry import LensModel
from ..outputs.typestore import TYPESTORE, header
from .output_dir import MARKER, OutputRefused, is_our_bag, marker_text, plan_output, remove_our_bag

_T = TYPESTORE.types


def camera_info(lens: LensModel, stamp_ns: int, frame_id: str) -> Any:
    """sensor_msgs/CameraInfo of a lens (``P`` = ``[K | 0]``, ``R`` = I: raw, unrectified images)."""
    p = np.zeros((3, 4))
    p[:, :3] = lens.K
    return _T['sensor_msgs/msg/CameraInfo'](
        header=header(stamp_ns, frame_id), height=lens.height, width=lens.width, distortion_model=lens.model,
        d=np.asarray(lens.D, dtype=np.float64), k=lens.K.reshape(-1).astype(np.float64),
        r=np.eye(3).reshape(-1), p=p.reshape(-1), binning_x=0, binning_y=0,
        roi=_T['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def compressed_image(image: np.ndarray, stamp_ns: int, frame_id: str, fmt: str = 'png') -> Any:
    """sensor_msgs/CompressedImage of a grey uint8 image."""
    if fmt not in ('png', 'jpeg'):
        raise ValueError(f"image format must be 'png' or 'jpeg', got {fmt!r}")
    ok, buf = cv2.imencode('.png' if fmt == 'png' else '.jpg', image)
    if not ok:
        raise ValueError('image could not be encoded')
    return _T['sensor_msgs/msg/CompressedImage'](header=header(stamp_ns, frame_id), format=fmt,
                                                 data=np.frombuffer(buf.tobytes(), dtype=np.uint8))


def raw_image(image: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    """sensor_msgs/Image, mono8."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    return _T['sensor_msgs/msg/Image'](header=header(stamp_ns, frame_id), height=img.shape[0], width=img.shape[1],
                                       encoding='mono8', is_bigendian=0, step=img.shape[1],
                                       data=img.reshape(-1))


def fluid_pressure(pressure_pa: float, stamp_ns: int, frame_id: str, variance: float = 4.0) -> Any:
    return _T['sensor_msgs/msg/FluidPressure'](header=header(stamp_ns, frame_id), fluid_pressure=float(pressure_pa),
                                               variance=float(variance))


def imu(quaternion_xyzw: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    """sensor_msgs/Imu with orientation only (rates and accelerations marked unknown by -1 covariance)."""
    q = np.asarray(quaternion_xyzw, dtype=np.float64)
    vec = _T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    unknown = np.zeros(9)
    unknown[0] = -1.0
    return _T['sensor_msgs/msg/Imu'](
        header=header(stamp_ns, frame_id),
        orientation=_T['geometry_msgs/msg/Quaternion'](x=q[0], y=q[1], z=q[2], w=q[3]),
        orientation_covariance=np.eye(3).reshape(-1) * 1e-6, angular_velocity=vec,
        angular_velocity_covariance=unknown, linear_acceleration=vec, linear_acceleration_covariance=unknown.copy())



def odometry(position: np.ndarray, quaternion_xyzw: np.ndarray, stamp_ns: int, frame_id: str, child_frame_id: str,
             *, pose_covariance: np.ndarray | None = None, linear_velocity: np.ndarray | None = None,
             angular_velocity: np.ndarray | None = None, twist_covariance: np.ndarray | None = None) -> Any:
    """nav_msgs/Odometry: the pose of ``child_frame_id`` in ``frame_id`` (``position`` (3,), orientation
    ``(x, y, z, w)``) with its 6x6 covariance (x, y, z, rotation about x, y, z; default zero), and the
    twist in ``child_frame_id`` (``linear_velocity``, ``angular_velocity``, 6x6 covariance). Without a
    twist it is zero and marked unknown (covariance[0] = -1, as :func:`imu` marks its rates)."""
    pos = np.asarray(position, dtype=np.float64)
    q = np.asarray(quaternion_xyzw, dtype=np.float64)
    pose_cov = np.zeros(36) if pose_covariance is None else np.asarray(pose_covariance, dtype=np.float64).reshape(36)
    if linear_velocity is None and angular_velocity is None:
        lin = ang = np.zeros(3)
        twist_cov = np.zeros(36)
        twist_cov[0] = -1.0
    else:
        lin = np.zeros(3) if linear_velocity is None else np.asarray(linear_velocity, dtype=np.float64)
        ang = np.zeros(3) if angular_velocity is None else np.asarray(angular_velocity, dtype=np.float64)
        twist_cov = np.zeros(36) if twist_covariance is None else \
            np.asarray(twist_covariance, dtype=np.float64).reshape(36)
    vec = _T['geometry_msgs/msg/Vector3']
    pose = _T['geometry_msgs/msg/Pose'](
        position=_T['geometry_msgs/msg/Point'](x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
        orientation=_T['geometry_msgs/msg/Quaternion'](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
    twist = _T['geometry_msgs/msg/Twist'](linear=vec(x=float(lin[0]), y=float(lin[1]), z=float(lin[2])),
                                          angular=vec(x=float(ang[0]), y=float(ang[1]), z=float(ang[2])))
    return _T['nav_msgs/msg/Odometry'](
        header=header(stamp_ns, frame_id), child_frame_id=child_frame_id,
        pose=_T['geometry_msgs/msg/PoseWithCovariance'](pose=pose, covariance=pose_cov),
        twist=_T['geometry_msgs/msg/TwistWithCovariance'](twist=twist, covariance=twist_cov))

class BagWriter:
    """A rosbag2 directory with MCAP storage; ``write(topic, stamp_ns, msg)`` in any topic order.

    Use as a context manager. The output is checked first (:func:`.output_dir.plan_output`:
    an existing directory is replaced only if it is a bag of ours and ``overwrite``; never an
    input, the current or the home directory) and nothing is deleted before the bag is
    complete: it is written into ``<path>.partial`` (marked as ours from the start) and renamed
    into place on a clean exit. :meth:`flush` ends the current MCAP chunk, so a process killed
    later leaves a readable ``<path>.partial`` up to there (the reader recovers a bag whose
    writer never closed it).

    A run that ends by an exception, or that the caller marked :meth:`incomplete` (stopped by a
    signal, input broken off), still closes the bag (readable); it is renamed to ``path`` only
    if nothing is there, else it stays at ``<path>.partial`` and the previous output is kept.
    :attr:`location` says where the bag is after the ``with`` block.
    """

    def __init__(self, path: str | Path, *, overwrite: bool = False, inputs: Iterable[str | Path] = (),
                 command: str = '', custom_data: Mapping[str, str] | None = None) -> None:
        self.plan = plan_output(path, inputs=inputs, overwrite=overwrite)
        self.path = self.plan.final
        self.location = self.plan.final
        self._command = command
        self._custom_data = dict(custom_data or {})  # into metadata.yaml (what a report shows of the run)
        self._complete = True
        self._writer: Writer | None = None
        self._connections: dict[str, Any] = {}

    @property
    def directory(self) -> Path:
        """The directory being written (sidecar files such as ground_truth.json go here)."""
        return self.plan.staging

    def __enter__(self) -> 'BagWriter':
        staging = self.plan.staging
        try:
            remove_our_bag(staging)  # a leftover of ours, allowed by the plan (overwrite)
            self._writer = Writer(staging, version=9, storage_plugin=StoragePlugin.MCAP)
            self._writer.set_custom_data('wavy_triangulation', __version__)
            for key, value in self._custom_data.items():
                self._writer.set_custom_data(key, str(value))
            self._writer.open()
            (staging / MARKER).write_text(marker_text(self._command))
        except OSError as exc:
            raise _cannot_write(staging, exc) from None
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        assert self._writer is not None
        try:
            self._writer.close()  # flushed even on error: what was written stays readable
            self._writer = None
            self._name_storage_after(self.plan.final.name)
            if exc_type is None and self._complete:
                self._replace_final()
            elif not os.path.lexists(self.plan.final):
                self.plan.staging.rename(self.plan.final)
                self.location = self.plan.final
            else:
                self.location = self.plan.staging
        except OSError as failed:
            if exc is None:  # else the run's own error is the one to report
                raise _cannot_write(self.plan.staging, failed) from None

    @property
    def complete(self) -> bool:
        """False once :meth:`incomplete` was called."""
        return self._complete

    def incomplete(self) -> None:
        """The run did not finish: do not replace a previous output with this bag."""
        self._complete = False

    def flush(self) -> None:
        """Write the pending MCAP chunk to the file now (it survives a kill from here on)."""
        storage = getattr(self._writer, 'storage', None)
        chunk = getattr(storage, 'chunk', None)
        if chunk is None or not hasattr(storage, 'close_chunk'):
            return
        try:
            if chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        except OSError as exc:
            raise _cannot_write(self.plan.staging, exc) from None

    def write(self, topic: str, stamp_ns: int, message: Any) -> None:
        self.write_serialized(topic, stamp_ns, message.__msgtype__, TYPESTORE.serialize_cdr(message,
                                                                                         message.__msgtype__))

    def write_serialized(self, topic: str, stamp_ns: int, msgtype: str, data: bytes | memoryview) -> None:
        """Write CDR bytes already serialised (e.g. by ``outputs.encoders``) as a ``msgtype`` message."""
        assert self._writer is not None, 'BagWriter is written inside its with block'
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE)
            self._connections[topic] = conn
        try:
            self._writer.write(conn, int(stamp_ns), data)
        except OSError as exc:
            raise _cannot_write(self.plan.staging, exc) from None

    def _name_storage_after(self, name: str) -> None:
        """``<name>.partial.mcap`` -> ``<name>.mcap``, and metadata.yaml to match."""
        staging = self.plan.staging
        old, new = staging / f'{staging.name}.mcap', staging / f'{name}.mcap'
        if not old.is_file():
            return
        old.rename(new)
        meta = staging / 'metadata.yaml'
        info = yaml_io.safe_load(meta.read_text(encoding='utf-8'))
        bag = info['rosbag2_bagfile_information']
        bag['relative_file_paths'] = [new.name if p == old.name else p for p in bag.get('relative_file_paths', [])]
        for entry in bag.get('files') or []:
            if entry.get('path') == old.name:
                entry['path'] = new.name
        tmp = meta.with_suffix('.yaml.tmp')
        tmp.write_text(yaml.safe_dump(info, sort_keys=False), encoding='utf-8')
        tmp.replace(meta)

    def _replace_final(self) -> None:
        final, staging = self.plan.final, self.plan.staging
        old = None
        if os.path.lexists(final):
            old = final.with_name(f'{final.name}.replaced-{os.getpid()}')
            remove_our_bag(old)
            if not is_our_bag(final):  # checked at the start; checked again right before it moves
                raise OutputRefused(f'{final} is no longer a bag written by wavy-triangulation; '
                                    f'the new bag is in {staging}')
            final.rename(old)
        staging.rename(final)
        self.location = final
        if old is not None:
            remove_our_bag(old)


def _cannot_write(where: Path, exc: OSError) -> OutputError:
    """A file-system failure while writing the bag (disk full, permission denied, ...), in one line."""
    return OutputError(f'{where}: the output bag cannot be written ({exc.strerror or exc})')

"""Writing rosbag2 directories (MCAP storage) with the rig's topics, via ``rosbags``.

Message builders take stamps in integer nanoseconds and build messages of the
ROS 2 Jazzy typestore: CameraInfo (plumb_bob from a ``LensModel``),
CompressedImage (png/jpeg via OpenCV) or raw Image (mono8), FluidPressure, Imu.
"""
from __future__ import annotations

import shutil
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ..geometry import LensModel

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_T = TYPESTORE.types


def header(stamp_ns: int, frame_id: str) -> Any:
    return _T['std_msgs/msg/Header'](
        stamp=_T['builtin_interfaces/msg/Time'](sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
        frame_id=frame_id)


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


class BagWriter:
    """A rosbag2 directory with MCAP storage; ``write(topic, stamp_ns, msg)`` in any topic order.

    Use as a context manager; an existing directory is replaced when ``overwrite``.
    """

    def __init__(self, path: str | Path, *, overwrite: bool = True) -> None:
        self.path = Path(path)
        if self.path.exists():
            if not overwrite:
                raise FileExistsError(f'bag already exists: {self.path}')
            shutil.rmtree(self.path)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._connections: dict[str, Any] = {}

    def __enter__(self) -> 'BagWriter':
        self._writer.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._writer.close()  # flushed even on error: what was written stays readable

    def write(self, topic: str, stamp_ns: int, message: Any) -> None:
        self.write_serialized(topic, stamp_ns, message.__msgtype__, TYPESTORE.serialize_cdr(message,
                                                                                         message.__msgtype__))

    def write_serialized(self, topic: str, stamp_ns: int, msgtype: str, data: bytes | memoryview) -> None:
        """Write CDR bytes already serialised (e.g. by ``marker_cdr``) as a ``msgtype`` message."""
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE)
            self._connections[topic] = conn
        self._writer.write(conn, int(stamp_ns), data)

"""The layout of the published estimates, shared by the ROS node and the bag replay (no ROS).

``points`` (sensor_msgs/PointCloud2): one point per published track, little-endian, float32
``x y z x_min x_max y_min y_max z_min z_max`` then uint32 ``n_frames id`` (44 bytes per
point), packed from a numpy structured array (never byte by byte). ``track_pixels``
(PointCloud2): every live track's uint32 ``id`` and float32 pixels ``u0 v0 u1 v1`` in views 0
and 1. ``boxes`` (visualization_msgs/MarkerArray): one CUBE per track at the box centre with the
box size, coloured from green (small box) to red (``box_color_scale_m`` or larger, the largest
box side), plus a DELETEALL marker first so boxes of tracks that ended disappear. Topic names:
``topics``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..pipeline import FrameEstimates

FLOAT32, UINT32 = 7, 6  # sensor_msgs/PointField datatypes
FIELD_NAMES = ('x', 'y', 'z', 'x_min', 'x_max', 'y_min', 'y_max', 'z_min', 'z_max', 'n_frames', 'id')
CLOUD_DTYPE = np.dtype([(n, '<f4') for n in FIELD_NAMES[:9]] + [('n_frames', '<u4'), ('id', '<u4')])


# track pixels (for reports and debugging): every live track's id and current pixel in views 0 and 1
TRACK_DTYPE = np.dtype([('id', '<u4'), ('u0', '<f4'), ('v0', '<f4'), ('u1', '<f4'), ('v1', '<f4')])


@dataclass(frozen=True)
class PointFieldSpec:
    name: str
    offset: int
    datatype: int
    count: int = 1


def cloud_fields(dtype: np.dtype = CLOUD_DTYPE) -> list[PointFieldSpec]:
    """The PointCloud2 fields (name, byte offset, datatype) of a structured dtype, in order."""
    return [PointFieldSpec(n, dtype.fields[n][1], FLOAT32 if dtype.fields[n][0].kind == 'f' else UINT32)
            for n in dtype.names]


def track_array(est: FrameEstimates) -> np.ndarray:
    """Structured array (N,) of ``TRACK_DTYPE``: the live tracks' pixels in views 0 and 1."""
    out = np.zeros(len(est.track_ids), dtype=TRACK_DTYPE)
    out['id'] = est.track_ids.astype(np.uint64) & 0xFFFFFFFF
    for v in range(2):
        out[f'u{v}'] = est.track_pixels[:, v, 0]
        out[f'v{v}'] = est.track_pixels[:, v, 1]
    return out


def cloud_array(est: FrameEstimates) -> np.ndarray:
    """Structured array (M,) of ``CLOUD_DTYPE``; its ``tobytes()`` is the PointCloud2 data."""
    out = np.zeros(len(est), dtype=CLOUD_DTYPE)
    for k, axis in enumerate('xyz'):
        out[axis] = est.points[:, k]
        out[f'{axis}_min'] = est.box_min[:, k]
        out[f'{axis}_max'] = est.box_max[:, k]
    out['n_frames'] = est.n_frames
    out['id'] = est.ids.astype(np.uint64) & 0xFFFFFFFF
    return out


def decode_cloud(data: bytes | np.ndarray, point_step: int, width: int, dtype: np.dtype = CLOUD_DTYPE) -> np.ndarray:
    """The inverse of :func:`cloud_array` (or :func:`track_array`) for a received cloud (checks the layout:
    ``InputError`` when it is not ours)."""
    if point_step != dtype.itemsize:
        raise InputError(f'point_step {point_step} is not {dtype.itemsize}: not a wavy_triangulation cloud')
    buf = np.asarray(data, dtype=np.uint8).reshape(-1) if not isinstance(data, bytes) else np.frombuffer(data, np.uint8)
    if buf.size < width * point_step:
        raise InputError(f'cloud data is {buf.size} bytes, shorter than {width} points x {point_step}')
    return buf[:width * point_step].view(dtype).copy()


def box_arrays(est: FrameEstimates, box_color_scale_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box centres (M, 3), sizes (M, 3) and RGBA (M, 4): green (small) to red at ``box_color_scale_m``
    (the largest side), alpha 0.6."""
    size = np.maximum(est.box_max - est.box_min, 1e-4)
    centre = 0.5 * (est.box_max + est.box_min)
    u = np.clip(size.max(axis=1) / box_color_scale_m, 0.0, 1.0)
    rgba = np.stack([u, 1.0 - u, np.zeros_like(u), np.full_like(u, 0.6)], axis=1)
    return centre, size, rgba


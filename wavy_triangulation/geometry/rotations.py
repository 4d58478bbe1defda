"""Rotations as ROS carries them: quaternions ``(x, y, z, w)`` (geometry_msgs/Quaternion order),
fixed-axis roll-pitch-yaw (REP 103), and the spherical interpolation between two attitudes.

All functions are vectorised over leading dimensions and use float64.
"""
from __future__ import annotations

import numpy as np

from ..errors import GeometryError

_UNIT_TOL = 1e-3  # |q| this far from 1 is not a rotation (a float32 message is good to ~1e-7)


def rotation_from_rpy(rpy: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (fixed-axis XYZ, as REP 103 / tf2) of ``rpy`` (3,) in rad -> (3, 3)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def unit_quaternion(q: np.ndarray, *, name: str = 'quaternion') -> np.ndarray:
    """``q`` (..., 4) ``(x, y, z, w)`` normalised; :class:`GeometryError` naming ``name`` when a norm is not
    within 1e-3 of 1 or a component is not finite (a message whose orientation was never filled is all 0)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise GeometryError(f'{name} must have 4 components (x, y, z, w), got shape {q.shape}')
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.isfinite(q).all() or np.any(np.abs(norm - 1.0) > _UNIT_TOL):
        worst = float(np.max(np.abs(np.where(np.isfinite(norm), norm, np.inf) - 1.0)))
        raise GeometryError(f'{name} is not a unit quaternion (| |q| - 1 | = {worst:.3g}; all components '
                            'must be finite)')
    return q / norm


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions ``q`` (..., 4) ``(x, y, z, w)`` (normalised first;
    :func:`unit_quaternion`). ``R v`` rotates ``v`` by ``q`` (Hamilton convention, as tf2)."""
    x, y, z, w = np.moveaxis(unit_quaternion(q), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def matrix_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) ``(x, y, z, w)`` with ``w >= 0`` of rotation matrices ``rot`` (..., 3, 3).

    Shepperd's method (J. Guidance and Control 1978): each matrix uses the largest of ``4w^2, 4x^2, 4y^2,
    4z^2`` (read off the trace and the diagonal) as the divisor, so no branch divides by a small number."""
    m = np.asarray(rot, dtype=np.float64)
    if m.shape[-2:] != (3, 3):
        raise GeometryError(f'rotation matrices must be (..., 3, 3), got shape {m.shape}')
    d0, d1, d2 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    cand = np.stack([1 + d0 + d1 + d2, 1 + d0 - d1 - d2, 1 - d0 + d1 - d2, 1 - d0 - d1 + d2], axis=-1)
    k = np.argmax(cand, axis=-1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(cand, k[..., None], axis=-1)[..., 0], 1e-300))
    a, b, c = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    e, f, g = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    q = np.select([k[..., None] == i for i in range(4)], [
        np.stack([a / s, b / s, c / s, s / 4], axis=-1),
        np.stack([s / 4, e / s, f / s, a / s], axis=-1),
        np.stack([e / s, s / 4, g / s, b / s], axis=-1),
        np.stack([f / s, g / s, s / 4, c / s], axis=-1),
    ])
    q = np.where(q[..., 3:4] < 0, -q, q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation (Shoemake, SIGGRAPH 1985) from unit ``q0`` to ``q1`` (..., 4) at
    fractions ``s`` (...,) in [0, 1], along the shorter arc (``q1`` is flipped when ``q0 . q1 < 0``);
    nearly equal attitudes (angle < 1e-6 rad) are interpolated linearly and renormalised."""
    a, b = unit_quaternion(q0, name='slerp q0'), unit_quaternion(q1, name='slerp q1')
    s = np.asarray(s, dtype=np.float64)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-6
    sin = np.where(small, 1.0, np.sin(theta))
    wa = np.where(small, 1.0 - s, np.sin((1.0 - s) * theta) / sin)
    wb = np.where(small, s, np.sin(s * theta) / sin)
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def without_yaw(rot: np.ndarray) -> np.ndarray:
    """``rot`` (..., 3, 3) with its heading removed: ``Rz(-yaw) rot``, ``yaw`` the angle of ``rot``'s
    x axis about the zenith (REP 103 ``Rz(yaw) Ry(pitch) Rx(roll)``), so roll and pitch relative to
    gravity stay and the x axis points along the world's x-z plane. For an IMU without a magnetometer,
    whose yaw drifts."""
    r = np.asarray(rot, dtype=np.float64)
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    c, s = np.cos(-yaw), np.sin(-yaw)
    z, o = np.zeros_like(c), np.ones_like(c)
    rz = np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)
    return rz @ r

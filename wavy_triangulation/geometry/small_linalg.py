"""Tiny fixed-size linear algebra, vectorised over leading axes.

``np.einsum`` and batched ``matmul`` / ``linalg.solve`` on (N, 3, 2) or
(N, 2, 2) arrays spend most of their time in per-matrix overhead; writing the
3 or 4 products out keeps the Jacobian path of ``x_flat`` several times faster.
"""
from __future__ import annotations

import numpy as np


def dot_const(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``sum_i v[i] t[..., i, :]``: a constant 3-vector (3,) times tangents (..., 3, K) -> (..., K)."""
    return v[0] * t[..., 0, :] + v[1] * t[..., 1, :] + v[2] * t[..., 2, :]


def mat_const(m: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Constant matrix (A, 3) times tangents (..., 3, K) -> (..., A, K)."""
    return np.stack([dot_const(row, t) for row in m], axis=-2)


def solve2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``a x = b`` for (..., 2, 2) ``a`` and (..., 2, K) ``b`` by Cramer's rule."""
    det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    inv = 1.0 / det
    x0 = (a[..., 1, 1, None] * b[..., 0, :] - a[..., 0, 1, None] * b[..., 1, :]) * inv[..., None]
    x1 = (a[..., 0, 0, None] * b[..., 1, :] - a[..., 1, 0, None] * b[..., 0, :]) * inv[..., None]
    return np.stack([x0, x1], axis=-2)


def inv3(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse (..., 3, 3) and determinant (...) of 3x3 matrices by the adjugate.

    Singular matrices give inf/NaN entries (check the determinant).
    """
    a00, a01, a02 = a[..., 0, 0], a[..., 0, 1], a[..., 0, 2]
    a10, a11, a12 = a[..., 1, 0], a[..., 1, 1], a[..., 1, 2]
    a20, a21, a22 = a[..., 2, 0], a[..., 2, 1], a[..., 2, 2]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    adj = np.stack([
        np.stack([c00, a02 * a21 - a01 * a22, a01 * a12 - a02 * a11], axis=-1),
        np.stack([c01, a00 * a22 - a02 * a20, a02 * a10 - a00 * a12], axis=-1),
        np.stack([c02, a01 * a20 - a00 * a21, a00 * a11 - a01 * a10], axis=-1),
    ], axis=-2)
    with np.errstate(divide='ignore', invalid='ignore'):
        return adj / det[..., None, None], det

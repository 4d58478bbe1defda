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

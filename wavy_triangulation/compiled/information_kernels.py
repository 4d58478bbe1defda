"""One frame's linearised least squares per landmark in one compiled loop (``estimation.track_accumulator``).

:func:`shift_steps` is the kernel of ``TrackAccumulator._shift_steps_numpy`` (its reference): the same
``G = sum_v J_v^T W_v J_v``, inverted by the adjugate as ``geometry.small_linalg.inv3`` does, so the two
agree to rounding.
"""
from __future__ import annotations

import math

import numpy as np

from . import kernel, warms


@kernel
def shift_steps(jac: np.ndarray, precision: np.ndarray, weights: np.ndarray, seen: np.ndarray,
                mean: np.ndarray) -> np.ndarray:
    """``G^-1 sum_v J_v^T W_v d_v`` (M, 3), ``G = sum_v J_v^T W_v J_v``, over the views ``seen`` (M, V) of each
    landmark, with ``J_v`` = ``jac`` (M, V, 2, 3), ``W_v`` = ``precision`` (V, 2, 2) times ``weights`` (M, V)
    (NaN: 0) and ``d_v`` = ``mean`` (M, V, 2); 0 where ``G`` is singular or the step is not finite."""
    m_count, v_count = seen.shape
    out = np.zeros((m_count, 3))
    g = np.zeros((3, 3))
    r = np.zeros(3)
    for m in range(m_count):
        g[:] = 0.0
        r[:] = 0.0
        for v in range(v_count):
            if not seen[m, v]:
                continue
            w = weights[m, v]
            if math.isnan(w):
                w = 0.0
            p00, p01 = precision[v, 0, 0] * w, precision[v, 0, 1] * w
            p10, p11 = precision[v, 1, 0] * w, precision[v, 1, 1] * w
            d0, d1 = mean[m, v, 0], mean[m, v, 1]
            for j in range(3):
                wj0 = p00 * jac[m, v, 0, j] + p01 * jac[m, v, 1, j]  # (W J)[0, j]
                wj1 = p10 * jac[m, v, 0, j] + p11 * jac[m, v, 1, j]
                r[j] += wj0 * d0 + wj1 * d1
                for i in range(3):
                    g[i, j] += jac[m, v, 0, i] * wj0 + jac[m, v, 1, i] * wj1
        c00 = g[1, 1] * g[2, 2] - g[1, 2] * g[2, 1]
        c01 = g[1, 2] * g[2, 0] - g[1, 0] * g[2, 2]
        c02 = g[1, 0] * g[2, 1] - g[1, 1] * g[2, 0]
        det = g[0, 0] * c00 + g[0, 1] * c01 + g[0, 2] * c02
        if not abs(det) > 0.0:
            continue
        s0 = (c00 * r[0] + (g[0, 2] * g[2, 1] - g[0, 1] * g[2, 2]) * r[1]
              + (g[0, 1] * g[1, 2] - g[0, 2] * g[1, 1]) * r[2]) / det
        s1 = (c01 * r[0] + (g[0, 0] * g[2, 2] - g[0, 2] * g[2, 0]) * r[1]
              + (g[0, 2] * g[1, 0] - g[0, 0] * g[1, 2]) * r[2]) / det
        s2 = (c02 * r[0] + (g[0, 1] * g[2, 0] - g[0, 0] * g[2, 1]) * r[1]
              + (g[0, 0] * g[1, 1] - g[0, 1] * g[1, 0]) * r[2]) / det
        if math.isfinite(s0) and math.isfinite(s1) and math.isfinite(s2):
            out[m, 0], out[m, 1], out[m, 2] = s0, s1, s2
    return out


@warms
def _warm() -> None:
    jac = np.zeros((1, 2, 2, 3))
    jac[0, :, 0, 0] = jac[0, :, 1, 1] = 1.0
    jac[0, 1, 0, 2] = 1.0
    shift_steps(jac, np.stack([np.eye(2)] * 2), np.ones((1, 2)), np.ones((1, 2), np.bool_), np.ones((1, 2, 2)))

"""One frame's linearised least squares per landmark in one C loop (``estimation.track_accumulator``).

:func:`shift_steps` is the kernel of the numpy path of ``TrackAccumulator._shift_steps`` (its reference):
the same ``G = sum_v J_v^T W_v J_v``, inverted by the adjugate as ``geometry.small_linalg.inv3`` does, so
the two agree to rounding.
"""
from __future__ import annotations

import numpy as np

from . import extension


def shift_steps(jac: np.ndarray, precision: np.ndarray, weights: np.ndarray, seen: np.ndarray,
                mean: np.ndarray, *, visible: np.ndarray | None = None) -> np.ndarray:
    """``G^-1 sum_v J_v^T W_v d_v`` (M, 3), ``G = sum_v J_v^T W_v J_v`` over the ``visible`` (M, V) views of each
    landmark (default: ``seen``), with ``J_v`` = ``jac`` (M, V, 2, 3), ``W_v`` = ``precision`` (V, 2, 2) times
    ``weights`` (M, V) (NaN: 0) and ``d_v`` = ``mean`` (M, V, 2) in the views ``seen`` (M, V) with a shift (0 in
    the others); 0 where ``G`` is singular or the step is not finite."""
    s = np.ascontiguousarray(seen, dtype=np.bool_)
    m, v = s.shape
    vis = s if visible is None else np.ascontiguousarray(visible, dtype=np.bool_)
    if vis.shape != (m, v):
        raise ValueError(f'shift_steps: visible {vis.shape} for seen {s.shape}')
    out = np.empty((m, 3))
    extension().shift_steps(np.ascontiguousarray(jac, dtype=np.float64).reshape(m, v, 2, 3),
                            np.ascontiguousarray(precision, dtype=np.float64).reshape(v, 2, 2),
                            np.ascontiguousarray(weights, dtype=np.float64).reshape(m, v), vis, s,
                            np.ascontiguousarray(mean, dtype=np.float64).reshape(m, v, 2), m, v, out)
    return out

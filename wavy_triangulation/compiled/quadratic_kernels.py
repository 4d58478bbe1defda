"""The quadratic forms of the track accumulators in C loops (``estimation.track_accumulator``,
``estimation.world_accumulator``).

:func:`mixture_stats` is the kernel of ``TrackAccumulator._mixture_stats_numpy`` (its reference): the
core responsibilities of each frame's pixels about the predicted flat pixels
(``DistortionModel.core_responsibility``), ``QuadraticStats.from_mixture`` of them and
``QuadraticStats.weighted`` by the views' shape weights, without the (M, F, V) intermediates; sums run
frame by frame here, so the two agree to rounding. :func:`slot_terms` is the kernel of
``WorldTrackAccumulator._slot_terms_numpy``.
"""
from __future__ import annotations

import numpy as np

from . import extension


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def mixture_stats(pixels: np.ndarray, flat: np.ndarray, weights: np.ndarray, core: np.ndarray,
                  tail: np.ndarray, gap: np.ndarray, log_odds: np.ndarray, mixture: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``A`` (M, V, 2, 2), ``b`` (M, V, 2), ``c`` (M, V), ``n`` (M, V) of frames ``pixels`` (M, F, V, 2) (NaN:
    skipped) with precision ``g C + (1 - g) P`` (Alterman eq. 40's IRLS weight), times ``weights`` (M, V).

    ``g = 1 / (1 + exp(min(r^T D r / 2 + log_odds, 700)))`` for a ``mixture`` view (V,) bool, with ``r =
    sqrt(w) (flat - x)``, ``D`` = ``gap`` (V, 2, 2) the core minus the tail precision; 1 otherwise.
    ``C``/``P`` = ``core``/``tail`` (V, 2, 2)."""
    px = _f64(pixels)
    m, f, v, _ = px.shape
    a, b, c, n = np.empty((m, v, 2, 2)), np.empty((m, v, 2)), np.empty((m, v)), np.empty((m, v))
    extension().mixture_stats(px, m, f, v, _f64(flat).reshape(m, v, 2), _f64(weights).reshape(m, v), _f64(core),
                              _f64(tail), _f64(gap), _f64(log_odds), np.ascontiguousarray(mixture, dtype=np.bool_),
                              a, b, c, n)
    return a, b, c, n


def slot_terms(rows: np.ndarray, slots: np.ndarray, ring: np.ndarray, visible: np.ndarray, jac: np.ndarray,
               flat: np.ndarray, x: np.ndarray, root: np.ndarray, core: np.ndarray, tail: np.ndarray,
               h_core: np.ndarray, b_core: np.ndarray, h_tail: np.ndarray, b_tail: np.ndarray) -> None:
    """A moving rig's window-frame terms in place: for each pair (``rows[k]``, ``slots[k]``) and view,
    ``J^T W J`` and ``J^T W z`` with ``z = x_px - f + J x0`` of the frame's linearisation (``jac`` (R, K, V, 2,
    3), ``flat`` (R, K, V, 2), ``x`` (R, K, 3), ``visible`` (R, K, V)) and pixel ``ring`` (R, K, V, 2), for ``W``
    the core and the tail precision (V, 2, 2), ``J`` and ``z`` over ``root`` (n, V) (the square root of the
    place's variance ratio), into ``h_core``, ``h_tail`` (R, K, V, 3, 3) and ``b_core``, ``b_tail`` (R, K, V, 3);
    zero where the view has no pixel or is not visible. The state arrays must be C-contiguous float64 (bool
    ``visible``): they are written in place."""
    outs = (h_core, b_core, h_tail, b_tail)
    if not all(o.flags.c_contiguous and o.dtype == np.float64 for o in outs):
        raise ValueError('slot_terms: the outputs must be C-contiguous float64 (they are written in place)')
    r, k, v, _ = ring.shape
    rr, ss = np.ascontiguousarray(rows, dtype=np.int64), np.ascontiguousarray(slots, dtype=np.int64)
    extension().slot_terms(rr, ss, len(rr), r, k, v, _f64(ring), np.ascontiguousarray(visible, dtype=np.bool_),
                           _f64(jac), _f64(flat), _f64(x), _f64(root).reshape(len(rr), v), _f64(core), _f64(tail),
                           *outs)

"""The quadratic forms of the track accumulators in compiled loops (``estimation.track_accumulator``,
``estimation.world_accumulator``).

:func:`mixture_stats` is the kernel of ``TrackAccumulator``'s numpy path (its reference): the core
responsibilities of each frame's pixels about the predicted flat pixels
(``DistortionModel.core_responsibility``), ``QuadraticStats.from_mixture`` of them and
``QuadraticStats.weighted`` by the views' shape weights, without the (M, F, V) intermediates; sums
run frame by frame here, so the two agree to rounding. :func:`slot_terms` is the kernel of
``WorldTrackAccumulator._slot_terms_numpy``.
"""
from __future__ import annotations

import math

import numpy as np

from . import kernel, warms


@kernel
def mixture_stats(pixels: np.ndarray, flat: np.ndarray, weights: np.ndarray, core: np.ndarray,
                  tail: np.ndarray, gap: np.ndarray, log_odds: np.ndarray, mixture: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``A`` (M, V, 2, 2), ``b`` (M, V, 2), ``c`` (M, V), ``n`` (M, V) of frames ``pixels`` (M, F, V, 2) (NaN:
    skipped) with precision ``g C + (1 - g) P`` (Alterman eq. 40's IRLS weight), times ``weights`` (M, V).

    ``g = 1 / (1 + exp(min(r^T D r / 2 + log_odds, 700)))`` for a ``mixture`` view (V,) bool, with ``r =
    sqrt(w) (flat - x)``, ``D`` = ``gap`` (V, 2, 2) the core minus the tail precision; 1 otherwise.
    ``C``/``P`` = ``core``/``tail`` (V, 2, 2)."""
    m_count, f_count, v_count, _ = pixels.shape
    a = np.zeros((m_count, v_count, 2, 2))
    b = np.zeros((m_count, v_count, 2))
    c = np.zeros((m_count, v_count))
    n = np.zeros((m_count, v_count))
    for m in range(m_count):
        for v in range(v_count):
            w = weights[m, v]
            root = math.sqrt(w)
            c00, c01, c11 = core[v, 0, 0], core[v, 0, 1], core[v, 1, 1]
            t00, t01, t11 = tail[v, 0, 0], tail[v, 0, 1], tail[v, 1, 1]
            d00, d01, d11 = gap[v, 0, 0], gap[v, 0, 1], gap[v, 1, 1]
            big_g, count, gx0, gx1, hx0, hx1, quad = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
            for f in range(f_count):
                x0, x1 = pixels[m, f, v, 0], pixels[m, f, v, 1]
                if not (math.isfinite(x0) and math.isfinite(x1)):
                    continue
                g = 1.0
                if mixture[v]:
                    r0 = (flat[m, v, 0] - x0) * root
                    r1 = (flat[m, v, 1] - x1) * root
                    half_gap = 0.5 * (d00 * r0 * r0 + 2.0 * d01 * r0 * r1 + d11 * r1 * r1)
                    g = 1.0 / (1.0 + math.exp(min(half_gap + log_odds[v], 700.0)))
                h = 1.0 - g
                count += 1.0
                big_g += g
                gx0 += g * x0
                gx1 += g * x1
                hx0 += h * x0
                hx1 += h * x1
                x00, x01, x11 = x0 * x0, x0 * x1, x1 * x1
                quad += g * (c00 * x00 + 2.0 * c01 * x01 + c11 * x11) + h * (t00 * x00 + 2.0 * t01 * x01 + t11 * x11)
            rest = count - big_g
            for i in range(2):
                for j in range(2):
                    a[m, v, i, j] = (big_g * core[v, i, j] + rest * tail[v, i, j]) * w
            b[m, v, 0] = (c00 * gx0 + c01 * gx1 + t00 * hx0 + t01 * hx1) * w
            b[m, v, 1] = (core[v, 1, 0] * gx0 + c11 * gx1 + tail[v, 1, 0] * hx0 + t11 * hx1) * w
            c[m, v] = quad * w
            n[m, v] = count
    return a, b, c, n




@kernel
def slot_terms(rows: np.ndarray, slots: np.ndarray, ring: np.ndarray, visible: np.ndarray, jac: np.ndarray,
               flat: np.ndarray, x: np.ndarray, root: np.ndarray, core: np.ndarray, tail: np.ndarray,
               h_core: np.ndarray, b_core: np.ndarray, h_tail: np.ndarray, b_tail: np.ndarray) -> None:
    """A moving rig's window-frame terms in place (``WorldTrackAccumulator._slot_terms``, its reference):
    for each pair (``rows[k]``, ``slots[k]``) and view, ``J^T W J`` and ``J^T W z`` with ``z = x_px - f + J x0``
    of the frame's linearisation (``jac`` (R, K, V, 2, 3), ``flat`` (R, K, V, 2), ``x`` (R, K, 3), ``visible``
    (R, K, V)) and pixel ``ring`` (R, K, V, 2), for ``W`` the core and the tail precision (V, 2, 2), ``J`` and
    ``z`` over ``root`` (n, V) (the square root of the place's variance ratio); zero where the view has no
    pixel or is not visible."""
    v_count = ring.shape[2]
    for k in range(rows.shape[0]):
        r, s = rows[k], slots[k]
        x0, x1, x2 = x[r, s, 0], x[r, s, 1], x[r, s, 2]
        if not math.isfinite(x0):
            x0 = 0.0
        if not math.isfinite(x1):
            x1 = 0.0
        if not math.isfinite(x2):
            x2 = 0.0
        for v in range(v_count):
            px0, px1 = ring[r, s, v, 0], ring[r, s, v, 1]
            use = math.isfinite(px0) and math.isfinite(px1) and visible[r, s, v]
            j = np.zeros((2, 3))
            z0, z1 = 0.0, 0.0
            if use:
                q = root[k, v]
                for i in range(2):
                    for c in range(3):
                        j[i, c] = jac[r, s, v, i, c]
                z0 = px0 - flat[r, s, v, 0] + (j[0, 0] * x0 + j[0, 1] * x1 + j[0, 2] * x2)
                z1 = px1 - flat[r, s, v, 1] + (j[1, 0] * x0 + j[1, 1] * x1 + j[1, 2] * x2)
                for i in range(2):
                    for c in range(3):
                        j[i, c] /= q
                z0, z1 = z0 / q, z1 / q
            for which in range(2):
                w = core if which == 0 else tail
                h_out = h_core if which == 0 else h_tail
                b_out = b_core if which == 0 else b_tail
                for a in range(3):
                    wj0 = w[v, 0, 0] * j[0, a] + w[v, 0, 1] * j[1, a]  # (W J)[0, a]
                    wj1 = w[v, 1, 0] * j[0, a] + w[v, 1, 1] * j[1, a]
                    b_out[r, s, v, a] = wj0 * z0 + wj1 * z1
                    for c in range(3):
                        h_out[r, s, v, c, a] = j[0, c] * wj0 + j[1, c] * wj1


@warms
def _warm() -> None:
    eye = np.eye(2).reshape(1, 2, 2)
    mixture_stats(np.ones((1, 1, 1, 2)), np.ones((1, 1, 2)), np.ones((1, 1)), eye, eye, eye, np.zeros(1),
                  np.ones(1, np.bool_))
    at = np.zeros(1, np.int64)
    h, b = np.zeros((1, 1, 1, 3, 3)), np.zeros((1, 1, 1, 3))
    slot_terms(at, at, np.ones((1, 1, 1, 2)), np.ones((1, 1, 1), np.bool_), np.ones((1, 1, 1, 2, 3)),
               np.ones((1, 1, 1, 2)), np.ones((1, 1, 3)), np.ones((1, 1)), eye, eye, h, b, h.copy(), b.copy())

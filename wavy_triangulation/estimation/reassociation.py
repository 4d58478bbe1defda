"""Which new tracks continue a known landmark: a gated, appearance-checked, unambiguous assignment.

For a static point the pixel in view ``v`` is ``x_flat_v(A) + d_v``, ``d_v ~ N(0, Sigma_v)`` (Alterman et
al. 2017 eq. 13), and the landmark's estimate ``A_hat`` has covariance ``C``. A new track's pixels ``x_v``
are therefore consistent with the landmark when the innovation ``r_v = x_v - x_flat_v(A_hat)`` passes

    d2 = sum_v r_v^T (Sigma_v + J_v C J_v^T)^-1 r_v  <=  chi2_{2V}(gate)

(``J_v`` the Jacobian of ``x_flat_v`` at ``A_hat``). Neighbouring points on one target often pass the
gate together, so appearance decides between them: the zero-mean NCC of the new track's patch
against the landmark's last template in every view must reach ``min_ncc``; the cost
``d2 + ncc_weight * (1 - mean NCC)`` orders the candidates, and a new track whose second-best
candidate is within ``margin`` of its best is left alone (a new landmark is cheap, a wrong
re-association biases a point for good). The assignment is greedy by cost, one-to-one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .chi_square import chi2_quantile
from ..vision.lk_tracker import ncc


@dataclass(frozen=True)
class ReassociationParams:
    gate: float = 0.999        # chi-square quantile of the innovation gate
    min_ncc: float = 0.6       # in every view
    ncc_weight: float = 20.0
    margin: float = 3.0

    def __post_init__(self) -> None:
        if not 0.0 < self.gate < 1.0:
            raise ValueError(f'ReassociationParams.gate must be in (0, 1), got {self.gate!r}')
        if not -1.0 <= self.min_ncc <= 1.0:
            raise ValueError(f'ReassociationParams.min_ncc must be in [-1, 1], got {self.min_ncc!r}')
        for name in ('ncc_weight', 'margin'):
            if not getattr(self, name) >= 0:
                raise ValueError(f'ReassociationParams.{name} must be >= 0, got {getattr(self, name)!r}')


def innovation_d2(pixels: np.ndarray, flat: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """``d2`` (B, L) of new pixels (B, V, 2) against landmarks' flat pixels (L, V, 2) with innovation
    covariances (L, V, 2, 2) (module docstring); inf where a view is not finite."""
    r = pixels[:, None] - flat[None]                                      # (B, L, V, 2)
    a, b, d = covariance[..., 0, 0], covariance[..., 0, 1], covariance[..., 1, 1]
    det = a * d - b * b
    with np.errstate(invalid='ignore', divide='ignore'):
        q = (d * r[..., 0] ** 2 - 2 * b * r[..., 0] * r[..., 1] + a * r[..., 1] ** 2) / det  # (B, L, V)
    d2 = q.sum(axis=-1)
    return np.where(np.isfinite(d2), d2, np.inf)


def reassociate(pixels: np.ndarray, templates: np.ndarray, flat: np.ndarray, covariance: np.ndarray,
                landmark_templates: np.ndarray, params: ReassociationParams = ReassociationParams()
                ) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (new track index (K,), landmark index (K,)) of new tracks that continue a landmark.

    ``pixels`` (B, V, 2) and ``templates`` (B, V, s, s) of the new tracks; the landmarks' ``flat`` pixels
    (L, V, 2), innovation ``covariance`` (L, V, 2, 2) and ``landmark_templates`` (L, V, s, s)."""
    none = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    if not len(pixels) or not len(flat):
        return none
    views = pixels.shape[1]
    d2 = innovation_d2(pixels, flat, covariance)
    bi, li = np.nonzero(d2 <= chi2_quantile(params.gate, 2 * views))
    if not len(bi):
        return none
    s = np.stack([ncc(templates[bi, v], landmark_templates[li, v]) for v in range(views)], axis=1)  # (K, V)
    ok = (s >= params.min_ncc).all(axis=1)
    bi, li, cost = bi[ok], li[ok], d2[bi[ok], li[ok]] + params.ncc_weight * (1.0 - s[ok].mean(axis=1))
    if not len(bi):
        return none
    # ambiguity: a new track whose runner-up is nearly as good keeps no candidate
    order = np.lexsort((cost, bi))
    bi, li, cost = bi[order], li[order], cost[order]
    first = np.r_[True, bi[1:] != bi[:-1]]
    starts = np.flatnonzero(first)
    best = np.repeat(cost[starts], np.diff(np.r_[starts, len(bi)]))
    runner = np.full(len(starts), np.inf)
    has_second = np.diff(np.r_[starts, len(bi)]) > 1
    runner[has_second] = cost[starts[has_second] + 1]
    clear = np.repeat(runner - cost[starts] > params.margin, np.diff(np.r_[starts, len(bi)]))
    keep = first & clear
    del best
    bi, li, cost = bi[keep], li[keep], cost[keep]
    # one-to-one: cheapest first; a landmark claimed by two new tracks goes to the cheaper
    order = np.argsort(cost, kind='stable')
    bi, li = bi[order], li[order]
    _, uniq = np.unique(li, return_index=True)
    uniq = np.sort(uniq)
    return bi[uniq], li[uniq]

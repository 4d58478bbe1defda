"""The distortion of this very frame near a pixel, from the tracks around it.

The refractive distortion ``d(t) = x(t) - x_flat(A)`` of a static point is random in time but smooth
across the image at one instant: lines of sight a few tens of pixels apart cross nearly the same
patch of the wavy surface (the distortion's spatial correlation is ~0.75 within 60 px on the pool
waves; Alterman et al. 2017 §5 measures the related cross-view correlation). So the live tracks'
residuals ``x_j(t) - x_flat(A_hat_j)`` around a pixel predict where a lost point must be now far
better than ``Sigma_x`` alone: the prediction is the median residual of the (at most 64 nearest)
tracks within ``radius`` px (robust to a mis-tracked one), and its error scale is measured on the tracks
themselves, leave-one-out: for every track, the same prediction from its neighbours without it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_NEIGHBOURS = 3
MIN_ANCHORS = 10
SCALE_SAMPLES = 128
NEAREST = 64           # the median is over at most this many nearest tracks within the radius (~all: a
                       # 60 px disc holds ~10 of 250 tracks on 640x480; the bound caps the cost where they crowd)


@dataclass(frozen=True)
class LocalDistortion:
    """The current residual field of one view: ``anchors`` (N, 2) live tracks' pixels, ``residuals`` (N, 2),
    the neighbourhood ``radius`` (px) and the leave-one-out error scale ``sigma`` (px per axis; NaN when too
    few tracks to measure it)."""

    anchors: np.ndarray
    residuals: np.ndarray
    radius: float
    sigma: float

    @classmethod
    def measure(cls, pixels: np.ndarray, flat: np.ndarray, *, radius: float,
                sigma: float | None = None) -> 'LocalDistortion':
        """From live tracks' ``pixels`` (N, 2) and their landmarks' flat pixels ``flat`` (N, 2) (NaN: no
        estimate yet; left out). ``sigma``: an error scale measured before (it changes with the sea, not from
        frame to frame), which is then not measured again."""
        ok = np.isfinite(pixels).all(axis=1) & np.isfinite(flat).all(axis=1)
        anchors, res = pixels[ok], (pixels - flat)[ok]
        if sigma is not None:
            return cls(anchors, res, float(radius), float(sigma))
        sigma = float('nan')
        if len(anchors) >= MIN_ANCHORS:
            # on an even subset of at most SCALE_SAMPLES tracks (a median scale needs no more; all N would
            # cost an (N, N) sort per axis every frame)
            pick = np.linspace(0, len(anchors) - 1, min(len(anchors), SCALE_SAMPLES)).round().astype(np.int64)
            pred, n = _median_near(anchors[pick], anchors, res, radius, exclude_index=pick)
            dev = np.linalg.norm(res[pick] - pred, axis=1)[n >= MIN_NEIGHBOURS]  # (NaN rows: n < MIN_NEIGHBOURS)
            if len(dev) >= MIN_ANCHORS:
                # the median radius of a 2D Gaussian of per-axis sigma s is s * sqrt(2 ln 2)
                sigma = float(np.median(dev) / np.sqrt(2.0 * np.log(2.0)))
        return cls(anchors, res, float(radius), sigma)

    def predict(self, query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The residual expected at ``query`` pixels (Q, 2) (median of the anchors within ``radius``;
        NaN where fewer than ``MIN_NEIGHBOURS``), and the number of neighbours (Q,)."""
        return _median_near(query, self.anchors, self.residuals, self.radius)


def _median_near(query: np.ndarray, anchors: np.ndarray, values: np.ndarray, radius: float, *,
                 exclude_index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per query, the per-axis median of ``values`` (N, 2) of its ``NEAREST`` nearest anchors within
    ``radius`` (NaN where fewer than ``MIN_NEIGHBOURS``) and their count. ``exclude_index`` (Q,): an anchor
    left out per query (the query itself: leave-one-out). One partition of (Q, N), then sorts of (Q, K)."""
    q = len(query)
    if not q or not len(anchors):
        return np.full((q, 2), np.nan), np.zeros(q, np.int64)
    d2 = ((query[:, None] - anchors[None]) ** 2).sum(axis=-1)  # (Q, N)
    if exclude_index is not None:
        d2[np.arange(q), exclude_index] = np.inf
    k = min(NEAREST, len(anchors))
    idx = np.argpartition(d2, k - 1, axis=1)[:, :k] if k < len(anchors) else np.broadcast_to(
        np.arange(k), (q, k))
    near = np.take_along_axis(d2, idx, axis=1) <= radius * radius  # (Q, K)
    n = near.sum(axis=1)
    lo, hi = np.maximum((n - 1) // 2, 0), np.maximum(n // 2, 0)
    rows = np.arange(q)
    med = np.empty((q, 2))
    for axis in range(2):
        ordered = np.sort(np.where(near, values[idx, axis], np.inf), axis=1)
        med[:, axis] = 0.5 * (ordered[rows, lo] + ordered[rows, hi])
    med[n < MIN_NEIGHBOURS] = np.nan
    return med, n

"""Find a known point again where the distortion statistics say it must be (no tracker history).

For a static point the pixel is ``x_flat(A_hat)`` plus a distortion of covariance ``Sigma_x``
(Alterman et al. 2017 eq. 13), so a point whose track was lost is searched for in a window
centred on its prediction, of half-size ``radius`` (a few sigma), by zero-mean normalised
cross-correlation of its last template (``cv2.matchTemplate``, TM_CCOEFF_NORMED), the peak
refined to sub-pixel by a parabola through its neighbours. One OpenCV call per point and view,
for a bounded number of points per frame (the caller's budget).
"""
from __future__ import annotations

import cv2
import numpy as np


def _subpixel(score: np.ndarray, y: int, x: int) -> tuple[float, float]:
    """Parabolic peak offset (dx, dy) in [-0.5, 0.5] around integer peak (y, x) of ``score``."""
    def offset(a: float, b: float, c: float) -> float:
        den = a - 2.0 * b + c
        return 0.0 if abs(den) < 1e-9 else float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))
    h, w = score.shape
    dx = offset(score[y, x - 1], score[y, x], score[y, x + 1]) if 0 < x < w - 1 else 0.0
    dy = offset(score[y - 1, x], score[y, x], score[y + 1, x]) if 0 < y < h - 1 else 0.0
    return dx, dy


def search(image: np.ndarray, centers: np.ndarray, templates: np.ndarray, radius: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best NCC match of each template near its centre.

    ``image`` (H, W) uint8; ``centers`` (L, 2) predicted pixels (x, y); ``templates`` (L, s, s) float32
    (s odd); ``radius`` (L,) search half-size in px. Returns ``pixels`` (L, 2) (NaN where no search was
    possible: a non-finite centre, a window leaving the image, a flat template), ``score`` (L,) the NCC
    at the peak (-1 there) and ``runner_up`` (L,) the best NCC farther than half a template from the peak
    (-1 where there is none): a repeated texture shows as a runner-up close to the peak."""
    n = len(centers)
    out = np.full((n, 2), np.nan)
    score = np.full(n, -1.0)
    second = np.full(n, -1.0)
    if n == 0:
        return out, score, second
    s = templates.shape[-1]
    half = s // 2
    h, w = image.shape
    img = image.astype(np.float32) if image.dtype != np.float32 else image
    for k in range(n):
        c, r = centers[k], radius[k]
        if not (np.isfinite(c).all() and np.isfinite(r)):
            continue
        x0, y0 = int(round(c[0] - r)) - half, int(round(c[1] - r)) - half
        x1, y1 = int(round(c[0] + r)) + half + 1, int(round(c[1] + r)) + half + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 - x0 < s + 2 or y1 - y0 < s + 2:
            continue
        tpl = templates[k]
        if float(tpl.std()) < 1e-3:
            continue
        res = cv2.matchTemplate(img[y0:y1, x0:x1], tpl, cv2.TM_CCOEFF_NORMED)
        _, best, _, (bx, by) = cv2.minMaxLoc(res)
        dx, dy = _subpixel(res, by, bx)
        out[k] = (x0 + half + bx + dx, y0 + half + by + dy)
        score[k] = best
        res[max(by - half, 0):by + half + 1, max(bx - half, 0):bx + half + 1] = -1.0
        second[k] = float(res.max())
    return out, score, second

"""Find a known point again where the distortion statistics say it must be (no tracker history).

For a static point the pixel is ``x_flat(A_hat)`` plus a distortion of known statistics
(Alterman et al. 2017 eq. 13), so a point whose track was lost is searched for in a window
centred on its prediction, of half-size ``radius`` (a few sigma), by zero-mean normalised
cross-correlation of its template (``cv2.matchTemplate``, TM_CCOEFF_NORMED), the peak refined to
sub-pixel by a parabola through its neighbours (per axis; a peak on the window's edge is not moved
out of the window). A point may have several templates (its looks under different distortions):
the response is then the best of their NCC maps at each position. One OpenCV call per point,
template and view, for a bounded number of points per frame (the caller's budget).
"""
from __future__ import annotations

from concurrent.futures import Executor
from functools import lru_cache

import cv2
import numpy as np

from .template_map import bilinear_taps


def taken(templates: np.ndarray) -> np.ndarray:
    """Mask (...,) over templates (..., s, s): which carry texture (a look not taken yet is all zero, and a
    flat patch has no NCC)."""
    t = np.asarray(templates)
    return t.reshape(t.shape[:-2] + (t.shape[-2] * t.shape[-1],)).std(axis=-1) >= 1e-3


def _parabola(left: np.ndarray, centre: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Offsets (K,) in [-0.5, 0.5] of the vertex of the parabola through (-1, left), (0, centre), (1, right)."""
    den = left - 2.0 * centre + right
    with np.errstate(divide='ignore', invalid='ignore'):
        off = np.where(np.abs(den) > 1e-9, 0.5 * (left - right) / den, 0.0)
    return np.clip(off, -0.5, 0.5)


# the unit stretches and shears of one axis, each way: (row, column) of the 2x2 warp entry, sign
_UNIT_WARPS = tuple((i, k, g) for i, k in ((0, 0), (1, 1), (0, 1), (1, 0)) for g in (1.0, -1.0))


@lru_cache(maxsize=8)
def _warp_matrices(size: int, amount: float) -> np.ndarray:
    """(8, s*s, s*s) float32: row p of matrix j samples a patch (raveled, x fastest) bilinearly at
    ``c + W_j (x_p - c)``, ``W_j = I + amount E_j``, the border replicated (coordinates clamped)."""
    c = (size - 1) / 2.0
    ys, xs = np.mgrid[0:size, 0:size]
    offsets = np.stack([xs.ravel(), ys.ravel()], axis=1) - c  # (P, 2) as (x, y)
    rows = np.arange(size * size)
    out = np.zeros((len(_UNIT_WARPS), size * size, size * size), np.float32)
    for j, (i, k, sign) in enumerate(_UNIT_WARPS):
        w = np.eye(2)
        w[i, k] += sign * amount
        index, weight = bilinear_taps(offsets @ w.T + c, size)
        for tap in range(index.shape[-1]):
            np.add.at(out[j], (rows, index[:, tap]), weight[:, tap])
    return out


def warped(templates: np.ndarray, amount: float) -> np.ndarray:
    """``templates`` (L, s, s) under the eight affine warps ``W = I + amount E`` about the patch centre, ``E`` a
    unit stretch or shear of one axis (x, y, x by y, y by x, each way): (L, 8, s, s) float32, ``out(x) =
    T(c + W (x - c))`` bilinear, the border replicated.

    Refraction stretches and shears a patch by the spatial derivative of the distortion field, tens of
    percent in rough water (sigma ~15 px), differently every frame, which no single template tolerates: a
    point's birth template matched its true patch with NCC >= 0.7 in 36-52 % of the frames LK lost it, the
    best of it and these warps (amount 0.35) in 64-78 %."""
    tpl = np.asarray(templates, np.float32)
    if tpl.ndim != 3 or tpl.shape[1] != tpl.shape[2]:
        raise ValueError(f'templates must have shape (L, s, s), got {tpl.shape}')
    if not np.isfinite(amount) or not 0.0 <= amount < 1.0:
        raise ValueError(f'the warp amount must be in [0, 1), got {amount!r}')
    n, s = tpl.shape[0], tpl.shape[-1]
    m = _warp_matrices(s, float(amount))
    return (tpl.reshape(n, s * s) @ m.reshape(-1, s * s).T).reshape(n, len(_UNIT_WARPS), s, s)


def search(image: np.ndarray, centers: np.ndarray, templates: np.ndarray, radius: np.ndarray, *,
           pool: Executor | None = None, prior_sigma: np.ndarray | None = None, prior_weight: float = 0.0,
           interior: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best NCC match of each template near its centre.

    ``image`` (H, W) uint8; ``centers`` (L, 2) predicted pixels (x, y); ``templates`` (L, s, s) or (L, K, s, s)
    float32 (s odd; K templates per point, flat ones -- not taken -- skipped); ``radius`` (L,) search
    half-size in px. Returns ``pixels`` (L, 2) (NaN where no search was possible: a non-finite centre, a
    window leaving the image, a flat template), ``score`` (L,) the NCC at the peak (-1 there) and
    ``runner_up`` (L,) the best NCC farther than half a template from the peak (-1 where there is none): a
    repeated texture shows as a runner-up close to the peak. ``pool``, optional:
    the points are split between two of its threads (OpenCV releases the GIL; the result is the same).

    ``prior_sigma`` (L,) px and ``prior_weight`` w > 0: the peak is that of ``NCC - w d2 / 2`` instead, ``d2``
    the squared distance from the centre in units of ``prior_sigma`` (a Gaussian prior on where the point
    is, for a caller that knows it well), and ``score``, ``runner_up`` are of that response; the sub-pixel
    step stays on the NCC. ``interior``: a peak on the window's edge (the best match may lie outside), or one
    that is not a local maximum of the NCC itself, is no match (NaN, -1)."""
    n = len(centers)
    out = np.full((n, 2), np.nan)
    score = np.full(n, -1.0)
    second = np.full(n, -1.0)
    if n == 0:
        return out, score, second
    bank = templates if templates.ndim == 4 else templates[:, None]
    s = bank.shape[-1]
    half = s // 2
    h, w = image.shape
    img = image.astype(np.float32) if image.dtype != np.float32 else image
    usable = taken(bank)  # (L, K)
    textured = usable.any(axis=1)
    around = np.zeros((n, 3, 3), np.float32)  # the score around each peak, for the sub-pixel step
    edge_lo, edge_hi = np.full((n, 2), -np.inf), np.full((n, 2), np.inf)
    todo = np.flatnonzero(textured & np.isfinite(centers).all(axis=1) & np.isfinite(radius))

    def run(ks: np.ndarray) -> None:  # each k writes its own rows only
        for k in ks:
            _one(k)

    def _one(k: int) -> None:
        c, r = centers[k], radius[k]
        x0, y0 = int(round(c[0] - r)) - half, int(round(c[1] - r)) - half
        x1, y1 = int(round(c[0] + r)) + half + 1, int(round(c[1] + r)) + half + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 - x0 < s + 2 or y1 - y0 < s + 2:
            return
        window = img[y0:y1, x0:x1]
        maps = [cv2.matchTemplate(window, t, cv2.TM_CCOEFF_NORMED) for t in bank[k][usable[k]]]
        res = raw = maps[0] if len(maps) == 1 else np.maximum.reduce(maps)
        if prior_weight > 0 and prior_sigma is not None:
            gx = (x0 + half + np.arange(res.shape[1]) - c[0]) / prior_sigma[k]
            gy = (y0 + half + np.arange(res.shape[0]) - c[1]) / prior_sigma[k]
            res = res - np.float32(0.5 * prior_weight) * (gy[:, None] ** 2 + gx[None] ** 2).astype(np.float32)
        _, best, _, (bx, by) = cv2.minMaxLoc(res)
        if interior and (bx in (0, res.shape[1] - 1) or by in (0, res.shape[0] - 1)):
            return
        rr = np.clip(np.arange(by - 1, by + 2), 0, res.shape[0] - 1)
        cc = np.clip(np.arange(bx - 1, bx + 2), 0, res.shape[1] - 1)
        around[k] = raw[np.ix_(rr, cc)]
        if interior and around[k, 1, 1] < around[k].max():  # on the NCC's slope, held there by the prior
            return
        out[k] = (x0 + half + bx, y0 + half + by)
        edge_lo[k] = (x0 + half, y0 + half)
        edge_hi[k] = (x0 + half + res.shape[1] - 1, y0 + half + res.shape[0] - 1)
        score[k] = best
        res[max(by - half, 0):by + half + 1, max(bx - half, 0):bx + half + 1] = -1.0
        second[k] = float(res.max())
    if pool is not None and len(todo) > 8:
        list(pool.map(run, (todo[0::2], todo[1::2])))
    else:
        run(todo)
    found = np.isfinite(out).all(axis=1)
    out[found, 0] += _parabola(around[found, 1, 0], around[found, 1, 1], around[found, 1, 2])
    out[found, 1] += _parabola(around[found, 0, 1], around[found, 1, 1], around[found, 2, 1])
    out[found] = np.clip(out[found], edge_lo[found], edge_hi[found])  # a peak on the window's edge stays there
    return out, score, second

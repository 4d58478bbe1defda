"""Patch sampling, NCC and template alignment over many points in one compiled loop (the view threads'
work, ``vision.lk_tracker``).

Each function is the kernel of the numpy function of the same name in ``vision.lk_tracker``, which is
its reference: the patches are the same to the bit (the same float32 operations in the same order), the
NCC and the alignment agree to float32 rounding (sums are accumulated in float64 here, pairwise in
float32 there).
"""
from __future__ import annotations

import math

import numpy as np

from . import kernel, warms


@kernel
def _patch_into(out: np.ndarray, img: np.ndarray, x: float, y: float, size: int) -> None:
    """Bilinear patch ``out`` (size, size) float32 of grey ``img`` (H, W) centred on (x, y): every sample
    shares the centre's sub-pixel fraction, the border is replicated, a non-finite coordinate is moved
    far outside (a flat patch of a border pixel), as ``lk_tracker.sample_patches``."""
    h, w = img.shape
    if not math.isfinite(x):
        x = -1e6
    if not math.isfinite(y):
        y = -1e6
    cx, cy = x - (size - 1) / 2, y - (size - 1) / 2
    bx, by = math.floor(cx), math.floor(cy)
    fx, fy = np.float32(cx - bx), np.float32(cy - by)
    lo, hi = -size - 2, max(h, w) + 2
    bx, by = int(min(max(bx, lo), hi)), int(min(max(by, lo), hi))
    row0 = np.empty(size, np.float32)  # the horizontally interpolated row above the current one
    for r in range(size + 1):
        yy = min(max(by + r, 0), h - 1)
        prev = np.float32(img[yy, min(max(bx, 0), w - 1)])
        for c in range(size):
            nxt = np.float32(img[yy, min(max(bx + c + 1, 0), w - 1)])
            across = prev + fx * (nxt - prev)
            if r > 0:
                out[r - 1, c] = row0[c] + fy * (across - row0[c])
            row0[c] = across
            prev = nxt


@kernel
def sample_patches(img: np.ndarray, points: np.ndarray, size: int) -> np.ndarray:
    """(N, size, size) float32 patches of grey uint8 ``img`` (H, W) at ``points`` (N, 2) float64 (x, y)."""
    n = points.shape[0]
    out = np.empty((n, size, size), np.float32)
    for i in range(n):
        _patch_into(out[i], img, points[i, 0], points[i, 1], size)
    return out


@kernel
def ncc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Zero-mean NCC (N,) float32 of patch rows ``a``, ``b`` (N, K) float32; 0 where a patch is flat
    (``sqrt(|a|^2 |b|^2) <= 1e-3 K`` after removing the means)."""
    n, k = a.shape
    out = np.zeros(n, np.float32)
    for i in range(n):
        ma, mb = 0.0, 0.0
        for j in range(k):
            ma += a[i, j]
            mb += b[i, j]
        ma, mb = ma / k, mb / k
        saa, sbb, sab = 0.0, 0.0, 0.0
        for j in range(k):
            da, db = a[i, j] - ma, b[i, j] - mb
            saa += da * da
            sbb += db * db
            sab += da * db
        den = math.sqrt(saa * sbb)
        if den > 1e-3 * k:
            out[i] = sab / max(den, 1e-12)
    return out


@kernel
def refine_to_templates(image: np.ndarray, points: np.ndarray, standardised: np.ndarray, steps: np.ndarray,
                        textured: np.ndarray, iterations: int, max_shift_px: float, tolerance_px: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Translation-only inverse-compositional alignment (Baker & Matthews 2004, section 3.2) of each point
    (N, 2) to its standardised template (N, s*s) with its step rows ``H^-1 g^T`` (N, 2, s*s), the loop of
    ``lk_tracker.refine_to_templates`` per point: ``p <- p - H^-1 sum g (I(x + p) - T)`` on standardised
    patches until the step is below ``tolerance_px``. Returns the pixels (N, 2) (the input where not ok),
    ok (N,) and the NCC ``1 - mean((I - T)^2) / 2`` (N,) float32 (-1 where not ok)."""
    n, k = standardised.shape
    size = int(round(math.sqrt(k)))
    out = points.copy()
    ok = np.zeros(n, np.bool_)
    similarity = np.full(n, -1.0, np.float32)
    patch = np.empty((size, size), np.float32)
    flat = patch.reshape(k)
    for i in range(n):
        x0, y0 = points[i, 0], points[i, 1]
        if not (textured[i] and math.isfinite(x0) and math.isfinite(y0)):
            continue
        x, y, step, sim = x0, y0, math.inf, -1.0
        for _ in range(iterations):
            _patch_into(patch, image, x, y, size)
            mean = 0.0
            for j in range(k):
                mean += flat[j]
            mean /= k
            var = 0.0
            for j in range(k):
                var += (flat[j] - mean) ** 2
            scale = 1.0 / max(math.sqrt(var / k), 1e-3)
            dx, dy, sse = 0.0, 0.0, 0.0
            for j in range(k):
                e = (flat[j] - mean) * scale - standardised[i, j]
                dx += steps[i, 0, j] * e
                dy += steps[i, 1, j] * e
                sse += e * e
            x -= dx
            y -= dy
            step = math.hypot(dx, dy)
            sim = 1.0 - 0.5 * sse / k
            if step < tolerance_px:
                break
        if step < tolerance_px and math.hypot(x - x0, y - y0) <= max_shift_px:
            out[i, 0], out[i, 1] = x, y
            ok[i] = True
            similarity[i] = sim
    return out, ok, similarity


@warms
def _warm() -> None:
    img = np.zeros((16, 16), np.uint8)
    pts = np.full((1, 2), 8.0)
    sample_patches(img, pts, 3)
    patches = np.ones((1, 9), np.float32)
    ncc(patches, patches)
    refine_to_templates(img, pts, patches, np.zeros((1, 2, 9), np.float32), np.ones(1, np.bool_), 1, 1.0, 0.05)

"""Patch sampling, NCC and template alignment over many points in one C loop each (the view threads' work,
``vision.lk_tracker``).

Each function is the kernel of the numpy function of ``vision.lk_tracker`` it names, its reference: the
patches are the same to the bit (the same float32 operations in the same order), the NCC and the
alignment agree to float32 rounding (sums are accumulated in float64 here, pairwise in float32 there).
"""
from __future__ import annotations

import numpy as np

from . import extension

MAX_SIZE = 255  # the largest patch side the kernels take (their row buffer); larger: the references


def sample_patches(img: np.ndarray, points: np.ndarray, size: int) -> np.ndarray:
    """(N, size, size) float32 patches of grey uint8 ``img`` (H, W) at ``points`` (N, 2) float64 (x, y)
    (``lk_tracker.sample_patches_numpy``)."""
    image = np.ascontiguousarray(img, dtype=np.uint8)
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    out = np.empty((len(pts), size, size), np.float32)
    extension().sample_patches(image, image.shape[0], image.shape[1], pts, len(pts), int(size), out)
    return out


def ncc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Zero-mean NCC (N,) float32 of patch rows ``a``, ``b`` (N, K) float32; 0 where a patch is flat
    (``sqrt(|a|^2 |b|^2) <= 1e-3 K`` after removing the means) (``lk_tracker.ncc_numpy``)."""
    a2, b2 = np.ascontiguousarray(a, dtype=np.float32), np.ascontiguousarray(b, dtype=np.float32)
    if a2.ndim != 2 or a2.shape != b2.shape:
        raise ValueError(f'ncc: two (N, K) stacks of one shape, got {a2.shape} and {b2.shape}')
    out = np.empty(len(a2), np.float32)
    extension().ncc(a2, b2, a2.shape[0], a2.shape[1], out)
    return out


def refine_to_templates(image: np.ndarray, points: np.ndarray, standardised: np.ndarray, steps: np.ndarray,
                        textured: np.ndarray, iterations: int, max_shift_px: float, tolerance_px: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Translation-only inverse-compositional alignment (Baker & Matthews 2004, section 3.2) of each point
    (N, 2) to its standardised template (N, s*s) with its step rows ``H^-1 g^T`` (N, 2, s*s)
    (``lk_tracker._refine_to_templates_numpy``, per point): ``p <- p - H^-1 sum g (I(x + p) - T)`` on
    standardised patches until the step is below ``tolerance_px``. Returns the pixels (N, 2) (the input
    where not ok), ok (N,) and the NCC ``1 - mean((I - T)^2) / 2`` (N,) float32 (-1 where not ok)."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    tpl = np.ascontiguousarray(standardised, dtype=np.float32)
    n = len(pts)
    size = int(round(np.sqrt(tpl.shape[1]))) if tpl.ndim == 2 else -1
    if tpl.shape != (n, size * size) or np.shape(steps) != (n, 2, size * size) or np.shape(textured) != (n,):
        raise ValueError(f'refine_to_templates: templates {tpl.shape}, steps {np.shape(steps)} and textured '
                         f'{np.shape(textured)} for {n} points')
    out, ok, sim = np.empty((n, 2)), np.empty(n, np.bool_), np.empty(n, np.float32)
    extension().refine_to_templates(img, img.shape[0], img.shape[1], pts, n, tpl,
                                    np.ascontiguousarray(steps, dtype=np.float32),
                                    np.ascontiguousarray(textured, dtype=np.bool_), size, int(iterations),
                                    float(max_shift_px), float(tolerance_px), out, ok, sim)
    return out, ok, sim

"""The variance ratio of a distortion shape at many pixels (``estimation.distortion_shape``).

:func:`scale_at` is the kernel of ``DistortionShape.scale_at_numpy`` (its reference), the same float64
operations in the same order: the same bits.
"""
from __future__ import annotations

import numpy as np

from . import extension


def scale_at(grid: np.ndarray, width: float, height: float, pixels: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of ``grid`` (ny, nx) between cell centres of a ``width`` x ``height`` image,
    constant beyond the outermost, at ``pixels`` (N, 2) (x, y); 1 at a pixel with a NaN coordinate."""
    g = np.ascontiguousarray(grid, dtype=np.float64)
    px = np.ascontiguousarray(pixels, dtype=np.float64).reshape(-1, 2)
    if g.ndim != 2:
        raise ValueError(f'scale_at: a (ny, nx) grid, got {g.shape}')
    out = np.empty(len(px))
    extension().scale_at(g, g.shape[0], g.shape[1], float(width), float(height), px, len(px), out)
    return out

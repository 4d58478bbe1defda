"""The variance ratio of a distortion shape at many pixels (``estimation.distortion_shape``).

:func:`scale_at` is the kernel of ``DistortionShape.scale_at_numpy`` (its reference), the same float64
operations in the same order: the same bits.
"""
from __future__ import annotations

import math

import numpy as np

from . import kernel, warms


@kernel
def scale_at(grid: np.ndarray, width: float, height: float, pixels: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of ``grid`` (ny, nx) between cell centres of a ``width`` x ``height`` image,
    constant beyond the outermost, at ``pixels`` (N, 2) (x, y); 1 at a pixel with a NaN coordinate."""
    ny, nx = grid.shape
    n = pixels.shape[0]
    out = np.empty(n)
    sx, sy = nx / width, ny / height
    for k in range(n):
        x, y = pixels[k, 0], pixels[k, 1]
        if not (math.isfinite(x) and math.isfinite(y)):
            out[k] = 1.0
            continue
        fx = min(max(x * sx - 0.5, 0.0), nx - 1.0)
        fy = min(max(y * sy - 0.5, 0.0), ny - 1.0)
        i0 = min(int(fx), max(nx - 2, 0))
        j0 = min(int(fy), max(ny - 2, 0))
        i1, j1 = min(i0 + 1, nx - 1), min(j0 + 1, ny - 1)
        tx, ty = fx - i0, fy - j0
        top = grid[j0, i0] * (1.0 - tx) + grid[j0, i1] * tx
        bottom = grid[j1, i0] * (1.0 - tx) + grid[j1, i1] * tx
        out[k] = top * (1.0 - ty) + bottom * ty
    return out


@warms
def _warm() -> None:
    scale_at(np.ones((2, 2)), 4.0, 4.0, np.ones((1, 2)))

"""How the distortion's variance varies over each view's image, relative to the view's ``Sigma_x``.

Alterman et al. 2017 §3.1: ``Sigma_x`` "depends ... somewhat on x_flat". Behind a flat port the
deviation a surface slope gives a line of sight grows with its incidence angle, so the distortion is
stronger towards the image's edges (on the paper scene sigma 0.8x to 1.14x the mean per cell). One
``Sigma_x`` per view then makes the boxes of the landmarks there too small and those near the centre
too large, and weighs the views of a landmark as if both saw it alike.

:class:`DistortionShape` is a view's variance ratio ``s(x_flat)`` on a coarse grid of cells over its
image, interpolated bilinearly between the cell centres (held constant beyond the outermost ones); a
landmark seen at ``x_flat`` in view ``v`` has ``Sigma_v s_v(x_flat)``. Its estimation is in
:mod:`online_distortion` (the pooled ``r^T Sigma^-1 r / 2`` per cell, shrunk towards 1).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import compiled
from ..compiled import shape_kernels
from ..geometry.checks import ValueEquality

# (nx, ny) of the grid the parameter file's ``distortion.shape`` and the online estimate use: cells of
# 160 x 160 px at 640 x 480, over which the incidence angle, hence the variance, changes by ~20-40 %
SHAPE_CELLS = (4, 3)


@dataclass(frozen=True, eq=False)
class DistortionShape(ValueEquality):
    """Per-view variance ratios on a grid of cells.

    Attributes:
        ratios: (V, ny, nx) the variance ratio of each cell (> 0; 1: the view's ``Sigma_x``); row = image y.
        image_sizes: (V, 2) each view's (width, height) in px; cell ``(j, i)`` covers
            ``x in [i w/nx, (i+1) w/nx)``, ``y in [j h/ny, (j+1) h/ny)``.
    """

    ratios: np.ndarray
    image_sizes: np.ndarray

    def __post_init__(self) -> None:
        ratios = np.asarray(self.ratios, dtype=np.float64)
        sizes = np.asarray(self.image_sizes, dtype=np.float64)
        if ratios.ndim != 3 or min(ratios.shape) < 1 or not np.isfinite(ratios).all() or (ratios <= 0).any():
            raise ValueError(f'DistortionShape.ratios must be (V, ny, nx) finite and > 0, got shape {ratios.shape}')
        if sizes.shape != (len(ratios), 2) or not np.isfinite(sizes).all() or (sizes <= 0).any():
            raise ValueError(f'DistortionShape.image_sizes must be ({len(ratios)}, 2) positive px, got {sizes.tolist()}')
        object.__setattr__(self, 'ratios', ratios)
        object.__setattr__(self, 'image_sizes', sizes)

    @classmethod
    def uniform(cls, image_sizes: np.ndarray, cells: tuple[int, int] = (1, 1)) -> 'DistortionShape':
        """Every ratio 1 (``cells`` = (nx, ny)): each view's ``Sigma_x`` everywhere."""
        sizes = np.asarray(image_sizes, dtype=np.float64).reshape(-1, 2)
        return cls(np.ones((len(sizes), cells[1], cells[0])), sizes)

    @property
    def cells(self) -> tuple[int, int]:
        """(nx, ny)."""
        return int(self.ratios.shape[2]), int(self.ratios.shape[1])

    def cell_of(self, view: int, pixels: np.ndarray) -> np.ndarray:
        """The flat cell index ``j nx + i`` (N,) of ``pixels`` (N, 2) in ``view`` (-1: a NaN pixel); a
        pixel outside the image is in the nearest cell."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        nx, ny = self.cells
        w, h = self.image_sizes[view]
        ok = np.isfinite(px).all(axis=1)
        q = np.nan_to_num(px)
        i = np.clip((q[:, 0] * (nx / w)).astype(np.int64), 0, nx - 1)
        j = np.clip((q[:, 1] * (ny / h)).astype(np.int64), 0, ny - 1)
        return np.where(ok, j * nx + i, -1)

    def scale_at(self, view: int, pixels: np.ndarray) -> np.ndarray:
        """The variance ratio (N,) at ``pixels`` (N, 2) of ``view``: bilinear between cell centres,
        constant beyond the outermost; 1 at a NaN pixel (:meth:`scale_at_numpy`, by its compiled kernel
        where that runs: the same bits)."""
        grid = self.ratios[view]
        if compiled.enabled() and grid.size > 1:
            w, h = self.image_sizes[view]
            return shape_kernels.scale_at(grid, w, h, pixels)
        return self.scale_at_numpy(view, pixels)

    def scale_at_numpy(self, view: int, pixels: np.ndarray) -> np.ndarray:
        """:meth:`scale_at` in numpy (the reference of its kernel)."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        grid = self.ratios[view]
        ny, nx = grid.shape
        if nx == ny == 1:
            return np.full(len(px), float(grid[0, 0]))
        w, h = self.image_sizes[view]
        ok = np.isfinite(px).all(axis=1)
        q = np.nan_to_num(px)
        fx = np.clip(q[:, 0] * (nx / w) - 0.5, 0.0, nx - 1.0)
        fy = np.clip(q[:, 1] * (ny / h) - 0.5, 0.0, ny - 1.0)
        i0 = np.minimum(fx.astype(np.int64), max(nx - 2, 0))
        j0 = np.minimum(fy.astype(np.int64), max(ny - 2, 0))
        i1, j1 = np.minimum(i0 + 1, nx - 1), np.minimum(j0 + 1, ny - 1)
        tx, ty = fx - i0, fy - j0
        top = grid[j0, i0] * (1.0 - tx) + grid[j0, i1] * tx
        bottom = grid[j1, i0] * (1.0 - tx) + grid[j1, i1] * tx
        return np.where(ok, top * (1.0 - ty) + bottom * ty, 1.0)

    def scales(self, pixels: np.ndarray) -> np.ndarray:
        """The variance ratio (..., V) at ``pixels`` (..., V, 2), every view at its own pixel."""
        px = np.asarray(pixels, dtype=np.float64)
        flat = px.reshape(-1, px.shape[-2], 2)
        out = np.stack([self.scale_at(v, flat[:, v]) for v in range(flat.shape[1])], axis=1)
        return out.reshape(px.shape[:-1])

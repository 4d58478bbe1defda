"""Distortion statistics that vary over the image, and across views.

Alterman et al. 2017 §3.1: ``Sigma_x`` "depends ... somewhat on x_flat";
:func:`fit_distortion_field` refits :func:`covariance_fit.fit_distortion` per
cell of a coarse grid over the image (cells with too little data fall back to
the global fit) and :class:`DistortionField` interpolates the covariance
entries bilinearly between cell centres (a weighted average of positive
definite matrices stays positive definite). §5 reports cross-view
correlations of 0.12-0.16: :func:`cross_view_correlation` measures them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry.checks import ValueEquality, finite_array
from .covariance_fit import Temporal, as_tracks, fit_distortion, joint_trimmed_covariance
from .distortion_model import DistortionKind, DistortionModel


def _image_size(value: object) -> tuple[float, float]:
    size = finite_array(value, name='image_size', shape=(2,))
    if np.any(size <= 0):
        raise ValueError(f'image_size must be positive (width, height) in px, got {size.tolist()}')
    return float(size[0]), float(size[1])


@dataclass(frozen=True, eq=False)
class DistortionField(ValueEquality):
    """``Sigma_x`` varying over the image on a coarse grid of cells.

    Attributes:
        covariances: (ny, nx, 2, 2) per-cell ``Sigma_x`` in px^2 (row = y cell,
            column = x cell), each symmetric positive definite.
        image_size: (width, height) in px; cell ``(j, i)`` covers
            ``x in [i w/nx, (i+1) w/nx)``, ``y in [j h/ny, (j+1) h/ny)``.
        global_model: the single-covariance fit of all points; its kind / alpha /
            tail_scale are used for the models returned by :meth:`model_at`.
        counts: (ny, nx) usable samples per cell (points assigned by their
            estimated flat pixel).
        fallback: (ny, nx) bool, cells that had too few samples / points and
            hold the global covariance.

    Between cell centres the covariance entries are interpolated bilinearly
    (a convex combination of SPD matrices, hence SPD); beyond the outermost
    centres they are held constant.
    """

    covariances: np.ndarray
    image_size: tuple[float, float]
    global_model: DistortionModel
    counts: np.ndarray
    fallback: np.ndarray

    def __post_init__(self) -> None:
        cov = finite_array(self.covariances, name='DistortionField.covariances', shape=(-1, -1, 2, 2)).copy()
        if cov.shape[0] < 1 or cov.shape[1] < 1:
            raise ValueError(f'DistortionField.covariances needs at least one cell, got {cov.shape}')
        cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
        if np.any(np.linalg.eigvalsh(cov)[..., 0] <= 0.0):
            raise ValueError('DistortionField.covariances must all be positive definite')
        cov.setflags(write=False)
        object.__setattr__(self, 'covariances', cov)
        object.__setattr__(self, 'image_size', _image_size(self.image_size))
        if not isinstance(self.global_model, DistortionModel):
            raise ValueError(f'DistortionField.global_model must be a DistortionModel, got {self.global_model!r}')
        for attr, dtype in (('counts', np.int64), ('fallback', bool)):
            arr = np.array(getattr(self, attr), dtype=dtype)
            if arr.shape != cov.shape[:2]:
                raise ValueError(f'DistortionField.{attr} must have shape {cov.shape[:2]}, got {arr.shape}')
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)

    @property
    def cells(self) -> tuple[int, int]:
        """Grid size ``(nx, ny)``."""
        return int(self.covariances.shape[1]), int(self.covariances.shape[0])

    @property
    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates: x (nx,) and y (ny,) in px."""
        (w, h), (nx, ny) = self.image_size, self.cells
        return (np.arange(nx) + 0.5) * w / nx, (np.arange(ny) + 0.5) * h / ny

    def models_at(self, pixels: np.ndarray) -> np.ndarray:
        """Interpolated covariances (N, 2, 2) at ``pixels`` (N, 2)."""
        px = finite_array(pixels, name='pixels', shape=(-1, 2))
        (w, h), (nx, ny) = self.image_size, self.cells

        def axis(coord: np.ndarray, n: int, size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            f = np.clip(coord / (size / n) - 0.5, 0.0, n - 1.0)
            i0 = np.minimum(np.floor(f).astype(np.intp), max(n - 2, 0))
            return i0, np.minimum(i0 + 1, n - 1), f - i0

        i0, i1, t = axis(px[:, 0], nx, w)
        j0, j1, s = axis(px[:, 1], ny, h)
        c = self.covariances
        t, s = t[:, None, None], s[:, None, None]
        return ((1 - s) * ((1 - t) * c[j0, i0] + t * c[j0, i1])
                + s * ((1 - t) * c[j1, i0] + t * c[j1, i1]))

    def model_at(self, pixel: np.ndarray) -> DistortionModel:
        """The :class:`DistortionModel` at one pixel (2,)."""
        px = finite_array(pixel, name='pixel', shape=(2,))
        g = self.global_model
        return DistortionModel(covariance=self.models_at(px[None])[0], kind=g.kind, alpha=g.alpha,
                               tail_scale=g.tail_scale)


def fit_distortion_field(
    tracks: np.ndarray,
    image_size: tuple[float, float],
    cells: tuple[int, int] = (4, 3),
    *,
    kind: str | DistortionKind = 'gaussian',
    alpha: float = 0.98,
    tail_scale: float = 7.0,
    min_samples: int = 10,
    min_cell_samples: int = 100,
    min_cell_points: int = 2,
    inlier_probability: float = 0.99,
    temporal: Temporal = 'independent',
) -> DistortionField:
    """Fit ``Sigma_x`` per cell of a coarse ``cells = (nx, ny)`` grid over the image.

    A global :func:`fit_distortion` estimates every point's flat pixel; each
    point is assigned to the cell containing it (clipped into the image) and
    each cell is refitted with :func:`fit_distortion` on its points alone (so
    its own cut-off applies). Cells with fewer than ``min_cell_samples``
    usable samples or ``min_cell_points`` points (or whose fit fails) fall back
    to the global covariance.

    Args:
        tracks: (P, F, 2) as for :func:`fit_distortion`.
        image_size: (width, height) px.
        cells: (nx, ny) grid size, each >= 1.
        Others: as for :func:`fit_distortion`.

    Returns:
        :class:`DistortionField`.
    """
    size = _image_size(image_size)
    try:
        grid = np.asarray(cells)
        ok = grid.shape == (2,) and np.all(grid == np.round(grid)) and np.all(grid >= 1)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f'cells must be two integers (nx, ny) >= 1, got {cells!r}')
    nx, ny = int(grid[0]), int(grid[1])
    if int(min_cell_samples) != min_cell_samples or min_cell_samples < 3:
        raise ValueError(f'min_cell_samples must be an integer >= 3, got {min_cell_samples!r}')
    if int(min_cell_points) != min_cell_points or min_cell_points < 1:
        raise ValueError(f'min_cell_points must be a positive integer, got {min_cell_points!r}')
    opts = {'kind': kind, 'alpha': alpha, 'tail_scale': tail_scale, 'inlier_probability': inlier_probability,
                'temporal': temporal}
    glob = fit_distortion(tracks, min_samples=min_samples, **opts)  # type: ignore[arg-type]
    x, valid = as_tracks(tracks, name='tracks')
    usable = valid.sum(axis=1) >= 2
    n_valid = np.where(usable, valid.sum(axis=1), 0)
    flat = np.where(usable[:, None], glob.flat, 0.0)
    ci = np.clip((flat[:, 0] / (size[0] / nx)).astype(np.intp), 0, nx - 1)
    cj = np.clip((flat[:, 1] / (size[1] / ny)).astype(np.intp), 0, ny - 1)
    cell_id = np.where(usable, cj * nx + ci, -1)
    counts = np.bincount(cell_id[usable], weights=n_valid[usable], minlength=nx * ny).astype(np.int64)
    n_pts = np.bincount(cell_id[usable], minlength=nx * ny)
    covs = np.broadcast_to(glob.covariance, (nx * ny, 2, 2)).copy()
    fallback = np.ones(nx * ny, dtype=bool)
    for k in np.flatnonzero((counts >= min_cell_samples) & (n_pts >= min_cell_points)):
        try:
            fit = fit_distortion(x[cell_id == k], min_samples=min_cell_samples, **opts)  # type: ignore[arg-type]
        except InputError:  # too few or degenerate samples in this cell: the global model stays
            continue
        covs[k] = fit.covariance
        fallback[k] = False
    return DistortionField(covariances=covs.reshape(ny, nx, 2, 2), image_size=size, global_model=glob.model,
                           counts=counts.reshape(ny, nx), fallback=fallback.reshape(ny, nx))


# --------------------------------------------------------------------------- cross-view
def cross_view_correlation(
    tracks_left: np.ndarray,
    tracks_right: np.ndarray,
    *,
    min_samples: int = 10,
    inlier_probability: float = 0.99,
) -> np.ndarray:
    """Per-axis correlation coefficient (2,) of the distortions of the same points in two views.

    Each view is fitted robustly with :func:`fit_distortion` (independent
    frames); the residuals about each point's estimated flat pixel are stacked
    into 4-vectors ``(r_L, r_R)`` per frame, trimmed jointly by their 4-D
    Mahalanobis ellipsoid (chi-square(4) quantile, started from the frames
    that are inliers in both views, which keeps the trimming from biasing the
    correlation) and correlated per image axis,
    ``sum r_L r_R / sqrt(sum r_L^2 sum r_R^2)`` pooled over points (mean
    removal shrinks numerator and denominator alike, so no ``(F-1)/F``
    correction is needed). A diagnostic for Alterman §3.3 / §5 (0.12 along
    and 0.16 across the baseline in the paper's pool).

    Args:
        tracks_left, tracks_right: (P, F, 2) pixels of the same P points over
            the same F frames in the two views (NaN = missing).

    Raises:
        ValueError: shapes differ, or too few joint inlier samples, or as for
            :func:`fit_distortion`.
    """
    xl, _ = as_tracks(tracks_left, name='tracks_left')
    xr, _ = as_tracks(tracks_right, name='tracks_right')
    if xl.shape != xr.shape:
        raise ValueError(f'tracks_left and tracks_right must have the same shape, got {xl.shape} and {xr.shape}')
    left = fit_distortion(xl, min_samples=min_samples, inlier_probability=inlier_probability,
                          _name='tracks_left')
    right = fit_distortion(xr, min_samples=min_samples, inlier_probability=inlier_probability,
                           _name='tracks_right')
    joint = left.inliers & right.inliers
    n = int(joint.sum())
    if n < min_samples:
        raise InputError(f'tracks_left/tracks_right have {n} frames that are inliers in both views, '
                         f'fewer than min_samples={min_samples}')
    ok_l, ok_r = ~np.isnan(xl[..., 0]), ~np.isnan(xr[..., 0])
    both = ok_l & ok_r & (ok_l.sum(axis=1) >= 2)[:, None] & (ok_r.sum(axis=1) >= 2)[:, None]
    z = np.concatenate([xl - left.flat[:, None, :], xr - right.flat[:, None, :]], axis=2)  # (P, F, 4)
    z = np.where(both[..., None], z, 0.0)
    cov, _ = joint_trimmed_covariance(z, both, joint, inlier_probability)
    sd = np.sqrt(np.diag(cov))
    return np.array([cov[0, 2] / (sd[0] * sd[2]), cov[1, 3] / (sd[1] * sd[3])])

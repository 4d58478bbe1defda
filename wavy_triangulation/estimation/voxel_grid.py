"""Regular voxel grid of candidate 3D positions and the estimate drawn from a cost volume on it.

Alterman et al. 2017 §4 ("We work with discrete, regular spatial grids"): the
candidate object locations ``X`` are voxel centres; Algorithm 1 and Algorithm 2
both end with a volume ``S(X)`` on the grid (eq. 32 for Algorithm 2,
``-2 log L(X)`` of eq. 22 for Algorithm 1, the same scale), from which
:func:`estimate_from_cost` takes the ML voxel (eq. 23 / 31), refines it below
the voxel size, and bounds the uncertainty set (eq. 24 / 33)
``Psi = {X : S(X) - S(A_hat) < 2 log(1/tau)}`` by the axis-aligned box of its
voxels ("the minimum and maximum coordinates of the elements of Psi"; each
element is a voxel cell, so the box spans the cells, not only their centres).
"""
from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .distortion_model import DistortionModel, uncertainty_threshold
from .track_estimate import EstimateStatus, TrackEstimate

_NEWTON_MOVES = 8  # block moves of the sub-voxel quadratic fit
_FIT_SCALE = 40.0  # S-scale of the fit's row weights (an exact quadratic is fitted exactly anyway)
_MIN_FIT_POINTS = 13  # unclipped voxels of the 3x3x3 block needed for the 10-term quadratic
_SPREAD_CUTOFF = 40.0  # S - S_min beyond which a voxel's weight exp(-dS/2) < 2e-9 is ignored


@dataclass(frozen=True, eq=False)
class VoxelGrid:
    """Cubic voxels of edge ``voxel`` (m) tiling the box ``[lower, upper]`` (rig frame, m).

    Voxel ``(i, j, k)`` has centre ``lower + (ijk + 0.5) voxel``; the count per
    axis is ``ceil((upper - lower) / voxel)``, so the last layer may overhang
    ``upper`` by less than one voxel. Flat indices are C order over ``shape``.
    """

    lower: np.ndarray
    upper: np.ndarray
    voxel: float
    shape: tuple[int, int, int] = field(init=False)

    def __post_init__(self) -> None:
        lower, upper = (np.asarray(v, dtype=np.float64) for v in (self.lower, self.upper))
        for name, arr in (('lower', lower), ('upper', upper)):
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise ValueError(f'VoxelGrid.{name} must be a finite 3-vector, got {np.asarray(arr).tolist()}')
        voxel = float(self.voxel)
        if not np.isfinite(voxel) or voxel <= 0.0:
            raise ValueError(f'VoxelGrid.voxel must be a finite edge length > 0 m, got {self.voxel}')
        if not np.all(upper > lower):
            raise ValueError(f'VoxelGrid.upper must exceed lower on every axis, got lower={lower.tolist()} '
                             f'upper={upper.tolist()}')
        shape = tuple(int(n) for n in np.maximum(np.ceil((upper - lower) / voxel - 1e-9), 1))
        lower.setflags(write=False)
        upper.setflags(write=False)
        object.__setattr__(self, 'lower', lower)
        object.__setattr__(self, 'upper', upper)
        object.__setattr__(self, 'voxel', voxel)
        object.__setattr__(self, 'shape', shape)

    @classmethod
    def around(cls, point: np.ndarray, half_size: float | np.ndarray, voxel: float) -> VoxelGrid:
        """The grid of the box ``point +- half_size`` (scalar or (3,), m)."""
        p = np.asarray(point, dtype=np.float64)
        half = np.broadcast_to(np.asarray(half_size, dtype=np.float64), (3,))
        if not np.all(np.isfinite(half)) or np.any(half <= 0.0):
            raise ValueError(f'VoxelGrid.around: half_size must be finite and > 0, got {half.tolist()}')
        return cls(p - half, p + half, voxel)

    @property
    def size(self) -> int:
        """Number of voxels ``N``."""
        return int(np.prod(self.shape))

    @property
    def extent_upper(self) -> np.ndarray:
        """Upper corner of the last voxel layer (>= ``upper``)."""
        return self.lower + np.asarray(self.shape) * self.voxel

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Voxel-centre coordinates along x, y, z."""
        return tuple(self.lower[k] + (np.arange(self.shape[k]) + 0.5) * self.voxel for k in range(3))  # type: ignore

    def centers(self) -> np.ndarray:
        """All voxel centres (N, 3), flattened in C order."""
        grids = np.meshgrid(*self.axes(), indexing='ij')
        return np.stack([g.ravel() for g in grids], axis=-1)

    def index_of(self, points: np.ndarray) -> np.ndarray:
        """Flat index (...) of the voxel containing each point (..., 3); -1 outside the grid or NaN."""
        p = np.asarray(points, dtype=np.float64)
        with np.errstate(invalid='ignore'):
            ijk = np.floor((p - self.lower) / self.voxel)
            inside = np.all((ijk >= 0) & (ijk < np.asarray(self.shape)), axis=-1)
        ijk = np.where(inside[..., None], ijk, 0).astype(np.int64)
        flat = np.ravel_multi_index(tuple(np.moveaxis(ijk, -1, 0)), self.shape)
        return np.where(inside, flat, -1)


@dataclass(eq=False)
class CostVolume:
    """Running ``S(X)`` of one track (N,) and what went into it (for the status flags).

    ``view_frames`` (V,) counts the frames in which each view had a finite
    pixel; ``n_frames`` counts frames in which every view had one (as the
    continuous estimator does); ``nan_input`` records skipped pixels;
    ``whitening`` (V, 2, 2) holds ``L_i^T`` with ``L_i L_i^T = Sigma_i^-1`` of
    the latest models (the metric of the sub-voxel fit); ``clipped`` (N,)
    marks voxels whose value was truncated in some frame (Algorithm 1: centre
    outside a sampled likelihood cone), left out of the sub-voxel fit.
    """

    values: np.ndarray
    view_frames: np.ndarray
    n_frames: int = 0
    nan_input: bool = False
    whitening: np.ndarray | None = None
    clipped: np.ndarray | None = None

    @classmethod
    def empty(cls, n_voxels: int, n_views: int) -> CostVolume:
        return cls(np.zeros(int(n_voxels)), np.zeros(int(n_views), dtype=np.int64))

    def record(self, finite: np.ndarray, models: Sequence[DistortionModel]) -> None:
        """Book one frame whose views ``finite`` (V,) were added to ``values``."""
        self.view_frames += finite
        self.nan_input |= not bool(finite.all())
        self.n_frames += int(finite.all())
        self.whitening = np.stack([np.linalg.cholesky(m.precision).T for m in models])

    def pixel_metric(self) -> np.ndarray:
        """(V, 2, 2) maps a flat pixel to coordinates where ``S`` is ~ its squared norm (0 for unseen views)."""
        w = np.zeros((len(self.view_frames), 2, 2)) if self.whitening is None else self.whitening
        return w * np.sqrt(self.view_frames)[:, None, None]


def check_frames(pixels: np.ndarray, n_views: int, *, name: str = 'pixels') -> np.ndarray:
    """``pixels`` as float64 (F, V, 2); NaN/inf entries are allowed (they are skipped)."""
    try:
        px = np.asarray(pixels, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be numeric (F, {n_views}, 2), got {pixels!r}') from exc
    if px.ndim != 3 or px.shape[1:] != (n_views, 2):
        raise ValueError(f'{name} must have shape (F, {n_views}, 2) (frames, views, uv), got {px.shape}')
    return px


def check_models(models: object, n_views: int) -> list[DistortionModel]:
    """One :class:`DistortionModel` per view."""
    seq = list(models) if isinstance(models, Sequence) and not isinstance(models, str) else None
    if seq is None or len(seq) != n_views or not all(isinstance(m, DistortionModel) for m in seq):
        raise ValueError(f'models must be a sequence of {n_views} DistortionModel (one per view), got {models!r}')
    return seq


_NEIGHBOURS = np.array(list(itertools.product((-1, 0, 1), repeat=3)))  # (27, 3), C order


def _quadratic_design(e: np.ndarray) -> np.ndarray:
    """Monomials ``1, e, e^2/2, e_0 e_1, e_0 e_2, e_1 e_2`` of points (K, 3) -> (K, 10)."""
    return np.column_stack([np.ones(len(e)), e, 0.5 * e ** 2, e[:, 0] * e[:, 1], e[:, 0] * e[:, 2],
                            e[:, 1] * e[:, 2]])


def _design_jacobian(e: np.ndarray) -> np.ndarray:
    """d(design row)/de at one point e (3,) -> (10, 3)."""
    jac = np.zeros((10, 3))
    jac[1:4] = np.eye(3)
    jac[4:7] = np.diag(e)
    jac[7, :2] = e[1], e[0]
    jac[8, [0, 2]] = e[2], e[0]
    jac[9, 1:] = e[2], e[1]
    return jac


def _refine(grid: VoxelGrid, cube: np.ndarray, ijk: tuple[int, int, int], s_min: float,
            coordinates: Callable[[np.ndarray], np.ndarray] | None, clipped: np.ndarray | None,
            ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Sub-voxel minimum ``X*`` (3,), its covariance (3, 3) and ``S(X*)`` from ``S`` on a 3x3x3 block, or None.

    ``S`` is fitted by a quadratic in local coordinates ``e`` of the block:
    the three principal directions of ``coordinates(voxels)`` (K, D). With
    the (whitened) flat pixels of every view as coordinates, ``S`` of a
    Gaussian model is quadratic up to the tiny curvature of the epipolar
    manifold, whereas in metric coordinates a coarse voxel next to a thin,
    long likelihood valley sees cubic terms (the lateral curvature changes
    with depth) that move the fitted minimum by a voxel or more. ``X(e)`` is
    fitted by a quadratic too and gives ``X*`` and ``dX/de``; the covariance is
    ``(H/2)^-1`` (``S = -2 log L``) mapped by ``dX/de``. The block moves
    towards the fitted minimum (Newton on the grid) until it lies within one
    voxel of the block centre.
    """
    shape = np.asarray(grid.shape)
    here = np.asarray(ijk)
    flat_cube = cube.reshape(-1)
    for _ in range(_NEWTON_MOVES):
        if np.any(here < 1) or np.any(here > shape - 2):
            return None
        block = here + _NEIGHBOURS
        idx = np.ravel_multi_index(tuple(block.T), grid.shape)
        s = flat_cube[idx]
        if not np.all(np.isfinite(s)):
            return None
        x = grid.lower + (block + 0.5) * grid.voxel
        u = x if coordinates is None else np.asarray(coordinates(idx), dtype=np.float64).reshape(27, -1)
        if not np.all(np.isfinite(u)):
            return None
        _, sv, vt = np.linalg.svd(u - u.mean(axis=0), full_matrices=False)
        if len(sv) < 3 or sv[2] <= 1e-9 * sv[0]:
            return None
        e = (u - u.mean(axis=0)) @ vt[:3].T
        e /= e.std(axis=0)
        design = _quadratic_design(e)
        w = np.exp(-(s - s.min()) / _FIT_SCALE)  # row weights: the voxels near the valley floor count
        if clipped is not None:
            w[clipped[idx]] = 0.0
        if np.count_nonzero(w) < _MIN_FIT_POINTS:
            return None
        c = np.linalg.lstsq(design * w[:, None], s * w, rcond=None)[0]
        hess = np.array([[c[4], c[7], c[8]], [c[7], c[5], c[9]], [c[8], c[9], c[6]]])
        if np.linalg.eigvalsh(hess)[0] <= 0.0:
            return None
        e_star = -np.linalg.solve(hess, c[1:4])
        cx = np.linalg.lstsq(design, x, rcond=None)[0]  # (10, 3)
        x_star = _quadratic_design(e_star[None])[0] @ cx
        step = (x_star - (grid.lower + (here + 0.5) * grid.voxel)) / grid.voxel
        if np.max(np.abs(step)) <= 1.0:
            s_star = float(c[0] + 0.5 * c[1:4] @ e_star)
            if s_star > s_min + max(1.0, 1e-6 * abs(s_min)):
                return None  # the quadratic disagrees with the samples
            dx_de = cx.T @ _design_jacobian(e_star)  # (3, 3)
            return x_star, dx_de @ (2.0 * np.linalg.inv(hess)) @ dx_de.T, min(s_star, s_min)
        here = here + np.clip(np.rint(step), -4, 4).astype(int)
    return None


def _spread(grid: VoxelGrid, excess: np.ndarray, clipped: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance of the voxel centres weighted by ``L ~ exp(-dS/2)`` (plus ``voxel^2/12``);
    clipped voxels (underestimated ``S``) are left out."""
    keep = excess < _SPREAD_CUTOFF
    if clipped is not None:
        keep &= ~clipped
        keep[np.argmin(excess)] = True
    near = np.nonzero(keep)[0]
    w = np.exp(-0.5 * excess[near])
    centres = grid.lower + (np.column_stack(np.unravel_index(near, grid.shape)) + 0.5) * grid.voxel
    mean = (w @ centres) / w.sum()
    d = centres - mean
    cov = (w[:, None] * d).T @ d / w.sum() + np.eye(3) * grid.voxel ** 2 / 12.0
    return mean, cov


def estimate_from_cost(grid: VoxelGrid, volume: CostVolume, *, tau: float = 0.01,
                       coordinates: Callable[[np.ndarray], np.ndarray] | None = None) -> TrackEstimate:
    """ML point, box (eq. 24/33), covariance and status from a cost volume ``S`` (N,).

    Args:
        grid: the voxel grid of ``volume``.
        volume: accumulated ``S`` (``-2 log L``) and its bookkeeping.
        tau: likelihood-ratio threshold of ``Psi`` (eq. 24), in (0, 1).
        coordinates: maps flat voxel indices (K,) to coordinates (K, D >= 3)
            in which ``S`` is nearly quadratic, normally the whitened flat
            pixels of every view (K, V, 2); None fits in metric coordinates.

    * point: the arg-min voxel (eq. 31), refined below the voxel by a local
      quadratic fit (:func:`_refine`), else the likelihood-weighted mean of the
      voxel centres;
    * box: from the centres of the voxels with ``S - S_min < 2 log(1/tau)``
      (eq. 33) out to the next centres (Psi's edge lies in between);
      along axes where ``Psi`` spans fewer than 3 voxels it is united with the
      extremes of the ellipsoid ``d^T cov^-1 d < 2 log(1/tau)`` around the
      point: when the likelihood is thinner than a voxel (many frames, near
      objects) few voxel centres fall inside ``Psi`` and the cells alone miss
      most of it;
    * covariance: from the fit (inverse of half the Hessian of ``S``), else the
      ``exp(-dS/2)``-weighted spread of the voxel centres plus ``voxel^2/12``;
    * status: NO_FRAMES (no finite pixel yet), TOO_FEW_VIEWS (< 2 views with a
      finite pixel), NOT_VISIBLE (no voxel seen by every measuring view),
      NAN_INPUT, OUTSIDE_GRID (the minimum or ``Psi`` reaches the grid's outer
      layer: point and box are kept, truncated by the grid, and flagged unusable).
    """
    thr = uncertainty_threshold(tau)
    values = np.asarray(volume.values, dtype=np.float64)
    if values.shape != (grid.size,):
        raise ValueError(f'volume.values must have shape ({grid.size},) for this grid, got {values.shape}')
    status = EstimateStatus.NAN_INPUT if volume.nan_input else EstimateStatus.OK
    seen = np.asarray(volume.view_frames) > 0
    if not seen.any():
        return TrackEstimate.failed(status | EstimateStatus.NO_FRAMES, volume.n_frames)
    if seen.sum() < 2:
        return TrackEstimate.failed(status | EstimateStatus.TOO_FEW_VIEWS, volume.n_frames)
    finite = np.isfinite(values)
    if not finite.any():
        return TrackEstimate.failed(status | EstimateStatus.NOT_VISIBLE, volume.n_frames)
    excess = np.where(finite, values, np.inf)
    i_min = int(np.argmin(excess))
    s_min = float(values[i_min])
    excess -= s_min
    cube = values.reshape(grid.shape)
    ijk = tuple(int(v) for v in np.unravel_index(i_min, grid.shape))
    psi = np.nonzero((excess < thr).reshape(grid.shape))
    first = np.array([idx.min() for idx in psi])
    last = np.array([idx.max() for idx in psi])
    # Psi's true edge lies between its last voxel centre and the next one out:
    # reach the next centre, so the box contains Psi and exceeds it by < 1 voxel
    box_min = grid.lower + (first - 0.5) * grid.voxel
    box_max = grid.lower + (last + 1.5) * grid.voxel
    fit = _refine(grid, cube, ijk, s_min, coordinates, volume.clipped)  # type: ignore[arg-type]
    point, cov, cost = fit if fit is not None else (*_spread(grid, excess, volume.clipped), s_min)
    half = np.sqrt(thr * np.maximum(np.diag(cov), 0.0))  # extremes of the ellipsoid dS < thr
    # the ellipsoid only where Psi is not resolved by the grid (< 3 voxels across):
    # elsewhere the cells are within half a voxel of the true extent, the local
    # quadratic is not (Psi is asymmetric in depth)
    thin = (last - first + 1) < 3
    box_min = np.where(thin, np.minimum(box_min, point - half), box_min)
    box_max = np.where(thin, np.maximum(box_max, point + half), box_max)
    shape = np.asarray(grid.shape)
    if (np.any(first == 0) or np.any(last == shape - 1) or np.any(box_min < grid.lower)
            or np.any(box_max > grid.extent_upper)):
        status |= EstimateStatus.OUTSIDE_GRID
    return TrackEstimate(point, box_min, box_max, 0.5 * (cov + cov.T), volume.n_frames, EstimateStatus(status),
                         cost)


class FrameAccumulation:
    """The frame loop shared by Algorithms 1 and 2.

    Subclasses provide ``n_views``, ``accumulate(volume, pixels (V, 2), models)``
    and ``estimate_from(volume, *, tau)``.
    """

    n_views: int

    def accumulate(self, volume: CostVolume | None, pixels: np.ndarray,
                   models: Sequence[DistortionModel]) -> CostVolume:  # pragma: no cover - abstract
        raise NotImplementedError

    def estimate_from(self, volume: CostVolume, *, tau: float = 0.01) -> TrackEstimate:  # pragma: no cover
        raise NotImplementedError

    def _prepare_frame(self, volume: CostVolume | None, pixels: np.ndarray, models: Sequence[DistortionModel]
                       ) -> tuple[np.ndarray, list[DistortionModel], CostVolume, np.ndarray]:
        """Validated pixels (V, 2), models, the volume to update (new if None) and the finite-view mask."""
        px = check_frames(np.asarray(pixels, dtype=np.float64)[None], self.n_views)[0]
        mods = check_models(models, self.n_views)
        vol = self.new_volume() if volume is None else volume  # type: ignore[attr-defined]
        size = self.grid.size  # type: ignore[attr-defined]
        if vol.values.shape != (size,) or vol.view_frames.shape != (self.n_views,):
            raise ValueError(f'volume must be a CostVolume of {size} voxels and {self.n_views} views')
        return px, mods, vol, np.all(np.isfinite(px), axis=-1)

    def accumulate_frames(self, volume: CostVolume | None, pixels: np.ndarray,
                          models: Sequence[DistortionModel]) -> CostVolume:
        """Add frames (F, V, 2) to ``volume`` (a new one if None)."""
        px = check_frames(pixels, self.n_views)
        check_models(models, self.n_views)
        vol = self.new_volume() if volume is None else volume  # type: ignore[attr-defined]
        for frame in px:
            vol = self.accumulate(vol, frame, models)
        return vol

    def estimate(self, pixels: np.ndarray, models: Sequence[DistortionModel], *,
                 tau: float = 0.01) -> TrackEstimate:
        """The algorithm on one track's pixels (F, V, 2)."""
        return self.estimate_from(self.accumulate_frames(None, pixels, models), tau=tau)

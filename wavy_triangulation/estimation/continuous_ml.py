"""The continuous ML estimator: minimise S(X) over X in R^3 (no voxel grid).

Alterman eq. (31)-(33) solved by Levenberg-Marquardt (``gauss_newton``) from
the closed-form start of ``initial_points``; the long-tail mixture (eq. 40) by
iteratively reweighted least squares (each IRLS round re-weights every
measurement by its posterior core/tail responsibility and re-solves).

Uncertainty box of ``Psi = {X : S(X) - S(A_hat) < 2 log(1/tau)}`` (eq. 33):
* ``'quadratic'`` (default, O(1)): ``S(A_hat + d) - S(A_hat) = d^T H d`` gives
  per-axis extremes ``+- sqrt(thr (H^-1)_kk)``;
* ``'profile'`` (exact): the extreme of ``X_k`` over ``Psi`` is where the
  profile ``min_{X : X_k = v} S(X)`` reaches ``S(A_hat) + thr``; found per axis
  and side by Newton steps on ``v`` with an inner constrained LM.

Temporal correlation (§5; ``autocorrelation``): with ``correct_correlation``
the information is divided by the variance inflation factor of each track's
frame count, using the autocorrelation of the whitened residuals pooled over
the tracks themselves, so the box keeps its nominal coverage on correlated data.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..geometry import RefractiveCamera
from .autocorrelation import pooled_autocorrelation, variance_inflation
from .distortion_model import DistortionKind, DistortionModel, uncertainty_threshold
from .gauss_newton import QuadraticStats, Solution, initial_points, levenberg_marquardt, project_views
from .track_estimate import EstimateStatus, TrackEstimate


@dataclass(frozen=True)
class ContinuousConfig:
    """Parameters of the continuous estimator (validated on construction)."""

    tau: float = 0.01
    box: str = 'quadratic'  # or 'profile'
    correct_correlation: bool = True
    max_lag: int = 30
    max_iterations: int = 30
    irls_rounds: int = 8
    step_tolerance_m: float = 1e-7

    def __post_init__(self) -> None:
        uncertainty_threshold(self.tau)
        if self.box not in ('quadratic', 'profile'):
            raise ValueError(f"ContinuousConfig.box must be 'quadratic' or 'profile', got {self.box!r}")
        for name in ('max_lag', 'max_iterations', 'irls_rounds'):
            if int(getattr(self, name)) < 1:
                raise ValueError(f'ContinuousConfig.{name} must be >= 1, got {getattr(self, name)}')
        if not self.step_tolerance_m > 0:
            raise ValueError(f'ContinuousConfig.step_tolerance_m must be > 0, got {self.step_tolerance_m}')


def _precisions(models: Sequence[DistortionModel]) -> np.ndarray:
    return np.stack([m.precision for m in models])


def _robust_centre(pixels: np.ndarray) -> np.ndarray:
    """Per-track, per-view start pixel (T, V, 2): the median over frames (NaN-aware)."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)  # all-NaN views stay NaN
        return np.nanmedian(pixels, axis=1)


def solve(cameras: Sequence[RefractiveCamera], models: Sequence[DistortionModel], pixels: np.ndarray,
          config: ContinuousConfig, x0: np.ndarray | None = None) -> tuple[Solution, QuadraticStats]:
    """ML points of T tracks from pixels (T, F, V, 2): LM, plus IRLS for mixture models."""
    if x0 is None:
        x0 = initial_points(cameras, _robust_centre(pixels))
    precision = _precisions(models)
    stats = QuadraticStats.from_pixels(pixels, precision)
    sol = levenberg_marquardt(cameras, stats, x0, max_iterations=config.max_iterations,
                              step_tolerance=config.step_tolerance_m)
    if not any(m.kind is DistortionKind.MIXTURE and m.alpha < 1.0 for m in models):
        return sol, stats
    for _ in range(config.irls_rounds):
        flat, _, _ = project_views(cameras, sol.points, jacobian=False)
        resid = flat[:, None] - pixels  # (T, F, V, 2)
        weights = np.stack([models[i].irls_precision(np.nan_to_num(resid[:, :, i])) for i in range(len(models))],
                           axis=2)
        stats = QuadraticStats.from_pixels(pixels, weights)
        previous = sol.points
        sol = levenberg_marquardt(cameras, stats, previous, max_iterations=config.max_iterations,
                                  step_tolerance=config.step_tolerance_m)
        if np.nanmax(np.linalg.norm(sol.points - previous, axis=-1), initial=0.0) < config.step_tolerance_m:
            break
    return sol, stats


def whitened_residuals(cameras: Sequence[RefractiveCamera], models: Sequence[DistortionModel],
                       pixels: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``L_i^-1 (x(t) - x_flat(A_hat))`` per view (T, F, V, 2): unit-variance residuals."""
    flat, _, _ = project_views(cameras, points, jacobian=False)
    resid = pixels - flat[:, None]
    inv_chol = np.stack([np.linalg.inv(np.linalg.cholesky(m.covariance)) for m in models])
    return np.einsum('vij,tfvj->tfvi', inv_chol, resid)


def correlation_inflation(cameras: Sequence[RefractiveCamera], models: Sequence[DistortionModel],
                          pixels: np.ndarray, points: np.ndarray, frames: np.ndarray, *, max_lag: int,
                          ) -> np.ndarray:
    """Per-track variance inflation factor (T,) from the pooled residual autocorrelation."""
    white = whitened_residuals(cameras, models, pixels, points)
    t_count, n_frames, n_views, _ = white.shape
    # tracks x views are independent sequences of the same process
    seq = white.transpose(0, 2, 1, 3).reshape(t_count * n_views, n_frames, 2)
    seq = np.where(np.isfinite(points).all(axis=1).repeat(n_views)[:, None, None], seq, np.nan)
    core = np.abs(seq) < 5.0  # keep gross outliers out of the correlation estimate
    seq = np.where(core.all(axis=-1)[..., None], seq, np.nan)
    rho, _ = pooled_autocorrelation(seq, max_lag=max_lag, variance=1.0)
    return variance_inflation(rho, frames)


def quadratic_box(points: np.ndarray, information: np.ndarray, threshold: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Box of ``d^T H d < thr`` (T, 3) each side and the covariance ``H^-1`` (T, 3, 3)."""
    cov = np.linalg.inv(information)
    half = np.sqrt(threshold * np.maximum(np.einsum('tii->ti', cov), 0.0))
    return points - half, points + half, cov


def profile_box(cameras: Sequence[RefractiveCamera], stats: QuadraticStats, sol: Solution, cov: np.ndarray,
                threshold: float, *, iterations: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Exact per-axis extremes of ``Psi`` by the profile likelihood (module docstring)."""
    t_count = len(sol.points)
    axes = np.tile(np.repeat(np.arange(3), 2), t_count)  # (6T,)
    sides = np.tile([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0], t_count)
    owner = np.repeat(np.arange(t_count), 6)
    sub = stats.take(owner)
    var = cov[owner, axes, axes]
    # start: the extreme point of the quadratic ellipsoid
    shift = sides * np.sqrt(threshold / np.maximum(var, 1e-300))
    x = sol.points[owner] + shift[:, None] * cov[owner, :, axes]
    s_hat = sol.cost[owner]
    centre = sol.points[owner, axes]
    for _ in range(iterations):
        prof = levenberg_marquardt(cameras, sub, x, max_iterations=6, fixed_axis=axes)
        x = prof.points
        excess = prof.cost - s_hat - threshold
        v = x[np.arange(len(x)), axes]
        # d S_prof / d v ~ 2 (v - centre) / var  (the quadratic model's slope)
        slope = 2.0 * (v - centre) / np.maximum(var, 1e-300)
        dv = -excess / np.where(np.abs(slope) > 0, slope, np.inf)
        x[np.arange(len(x)), axes] = v + dv
        if np.nanmax(np.abs(dv), initial=0.0) < 1e-6:
            break
    ends = x[np.arange(len(x)), axes].reshape(t_count, 3, 2)
    return ends[:, :, 0], ends[:, :, 1]


def estimate_tracks(cameras: Sequence[RefractiveCamera], models: Sequence[DistortionModel], pixels: np.ndarray,
                    config: ContinuousConfig = ContinuousConfig()) -> list[TrackEstimate]:
    """ML point, box, covariance and status for each of T tracks.

    Args:
        cameras: the N_views refractive cameras.
        models: one distortion model per view.
        pixels: (T, F, V, 2) distorted measurements; NaN where a view missed a frame.
    """
    px = np.asarray(pixels, dtype=np.float64)
    if px.ndim != 4 or px.shape[2] != len(cameras) or px.shape[3] != 2 or len(models) != len(cameras):
        raise ValueError(f'pixels must have shape (T, F, {len(cameras)}, 2) with one model per view, '
                         f'got {px.shape} and {len(models)} models')
    finite = np.isfinite(px).all(axis=-1)  # (T, F, V)
    status = [EstimateStatus.NAN_INPUT if bad else EstimateStatus.OK for bad in (~finite).any(axis=(1, 2))]
    views_seen = finite.any(axis=1).sum(axis=1)
    frames = finite.all(axis=2).sum(axis=1)
    px = np.where(finite[..., None], px, np.nan)
    enough = views_seen >= 2
    out: list[TrackEstimate | None] = [None] * len(px)
    for t in np.nonzero(~enough)[0]:
        flag = EstimateStatus.NO_FRAMES if not finite[t].any() else EstimateStatus.TOO_FEW_VIEWS
        out[t] = TrackEstimate.failed(flag | status[t], int(frames[t]))
    idx = np.nonzero(enough)[0]
    if idx.size:
        sol, stats = solve(cameras, models, px[idx], config)
        info = sol.information.copy()
        if config.correct_correlation:
            vif = correlation_inflation(cameras, models, px[idx], sol.points, frames[idx], max_lag=config.max_lag)
            info /= vif[:, None, None]
        thr = uncertainty_threshold(config.tau)
        with np.errstate(all='ignore'):
            lo, hi, cov = quadratic_box(sol.points, info, thr)
        if config.box == 'profile':
            scaled = QuadraticStats(stats.A, stats.b, stats.c, stats.n)
            if config.correct_correlation:
                scale = (1.0 / vif)[:, None, None, None]
                scaled = QuadraticStats(stats.A * scale, stats.b * scale[..., 0], stats.c / vif[:, None], stats.n)
                sol = Solution(sol.points, info, sol.cost / vif, sol.converged, sol.visible, sol.iterations)
            lo, hi = profile_box(cameras, scaled, sol, cov, thr)
        surface = np.array([cam.interface.offset for cam in cameras])
        for k, t in enumerate(idx):
            flag = status[t]
            if not sol.converged[k]:
                flag |= EstimateStatus.NOT_CONVERGED
            if not np.isfinite(sol.points[k]).all() or sol.points[k, 2] <= surface.max():
                flag |= EstimateStatus.BELOW_SURFACE
            if not sol.visible[k].all():
                flag |= EstimateStatus.NOT_VISIBLE
            if not np.isfinite(cov[k]).all():
                flag |= EstimateStatus.NOT_CONVERGED
            out[t] = TrackEstimate(sol.points[k], lo[k], hi[k], cov[k], int(frames[t]), EstimateStatus(flag),
                                   float(sol.cost[k]))
    return out  # type: ignore[return-value]

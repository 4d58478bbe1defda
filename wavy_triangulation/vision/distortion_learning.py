"""Learn Sigma_x from static points tracked under the waves (Alterman et al. 2017 §3.1, §7.1).

The rig and the scene hold still for a few seconds; the front end tracks points
in every view; each track's pixels scatter about its flat pixel ``x_flat`` by the
distortion alone, so :func:`~wavy_triangulation.estimation.covariance_fit.fit_distortion`
(robust trimmed covariance, AR(1) de-biasing of the frame-to-frame correlation)
gives each view's ``Sigma_x``, and ``cross_view_correlation`` the dependence
between views (§3.3). Tracks shorter than ``min_frames`` are left out.

The temporal correlation (§5) is summarised by one AR(1) lag-1, the prior of the
boxes' correlation correction (``distortion.lag1``): each view's and axis's lag-1 of
``fit_distortion`` with ``temporal='ar1'`` (consecutive residual pairs trimmed
jointly, then de-biased for the removal of each track's mean: the ``rho`` whose
expected mean-removed lag-1 over the tracks' own lengths equals the observed one,
which matters for short tracks), pooled as their mean over views and axes, each
weighted by its consecutive pairs.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..estimation.autocorrelation import ar1_autocorrelation, variance_inflation
from ..estimation.covariance_fit import FitResult, fit_distortion
from ..estimation.online_distortion import DistortionStatistics, OnlineDistortion, OnlineDistortionParams
from ..estimation.distortion_field import cross_view_correlation
from .front_end import FrontEndFrame


@dataclass(frozen=True)
class LearnedDistortion:
    """Per-view fits, the cross-view correlation of views 0 and 1 (2,), the pooled AR(1) ``lag1``
    (NaN when no view had enough consecutive pairs), and the sample size."""

    fits: tuple[FitResult, ...]
    cross_view: np.ndarray
    n_tracks: int
    n_frames: int
    lag1: float = float('nan')


def track_table(frames: Iterable[FrontEndFrame], n_views: int) -> tuple[np.ndarray, np.ndarray]:
    """Stack front-end output into ``(ids (P,), pixels (P, F, V, 2))``, NaN where a track was not alive."""
    rows: dict[int, dict[int, np.ndarray]] = {}
    n_frames = 0
    for f, fr in enumerate(frames):
        n_frames = f + 1
        for k, track_id in enumerate(fr.ids):
            rows.setdefault(int(track_id), {})[f] = fr.pixels[k]
    ids = np.array(sorted(rows), dtype=np.int64)
    table = np.full((len(ids), n_frames, n_views, 2), np.nan)
    for i, track_id in enumerate(ids):
        for f, px in rows[int(track_id)].items():
            table[i, f] = px
    return ids, table


def learn_distortion(pixels: np.ndarray, *, min_frames: int = 8, kind: str = 'mixture',
                     temporal: str = 'ar1') -> LearnedDistortion:
    """Fit every view of static tracks ``pixels`` (P, F, V, 2) (see the module docstring)."""
    if pixels.ndim != 4 or pixels.shape[-1] != 2:
        raise ValueError(f'pixels must be (P, F, V, 2), got {pixels.shape}')
    alive = np.isfinite(pixels).all(axis=(2, 3)).sum(axis=1)
    use = pixels[alive >= min_frames]
    if len(use) < 3:
        raise InputError(f'only {len(use)} tracks lasted {min_frames} frames or more; a static scene must be '
                         'tracked for longer (or lower min_frames)')
    fits = tuple(fit_distortion(use[:, :, v], kind=kind, temporal=temporal) for v in range(use.shape[2]))
    try:
        cross = cross_view_correlation(use[:, :, 0], use[:, :, 1]) if use.shape[2] >= 2 else np.full(2, np.nan)
    except InputError:  # too few samples common to both views
        cross = np.full(2, np.nan)
    return LearnedDistortion(fits, np.asarray(cross), len(use), use.shape[1], pooled_lag1(fits))


def learn_online(pixels: np.ndarray, prior: np.ndarray, prior_lag1: float, *, min_frames: int = 8,
                 frame_period_s: float = 1.0 / 30.0, image_sizes: np.ndarray | None = None) -> DistortionStatistics:
    """Sigma_x and the lag-1 of static tracks ``pixels`` (P, F, V, 2) by the pipeline's own online estimator
    (``estimation.online_distortion``) run over their frames with no forgetting: the special case of a scene
    that holds still, whose flat pixel is each track's mean (§3.1). That mean absorbs ``Sigma VIF(n) / n`` of
    each frame's distortion (``autocorrelation.variance_inflation`` of the AR(1) at the current lag-1), given
    as the absorbed part. ``prior`` (V, 2, 2) and ``prior_lag1``: where it starts (a parameter file's), worth
    one residual. With ``image_sizes`` (V, 2) px also the shape over the image (``distortion_shape``), each
    residual at its track's mean pixel."""
    if pixels.ndim != 4 or pixels.shape[-1] != 2:
        raise ValueError(f'pixels must be (P, F, V, 2), got {pixels.shape}')
    seen = np.isfinite(pixels).all(axis=3)  # (P, F, V)
    use = pixels[seen.all(axis=2).sum(axis=1) >= min_frames]
    if len(use) < 3:
        raise InputError(f'only {len(use)} tracks lasted {min_frames} frames or more; a static scene must be '
                         'tracked for longer (or lower min_frames)')
    n = np.isfinite(use).all(axis=3).sum(axis=1).astype(np.float64)  # (P, V) frames per track and view
    with np.errstate(invalid='ignore'):
        resid = use - np.nanmean(use, axis=1, keepdims=True)  # (P, F, V, 2)
    online = OnlineDistortion(prior, float(np.clip(prior_lag1, 0.0, 0.95)), OnlineDistortionParams(
        forgetting_s=1e9, prior_samples=1.0, min_residuals=3, shape_forgetting_s=1e9), image_sizes=image_sizes)
    with np.errstate(invalid='ignore'):
        flat = np.nanmean(use, axis=1)  # (P, V, 2)
    previous = np.full(resid[:, 0].shape, np.nan)
    for f in range(resid.shape[1]):
        stats = online.current
        share = np.stack([variance_inflation(ar1_autocorrelation(float(stats.lag1[v]), resid.shape[1]), n[:, v])
                          / np.maximum(n[:, v], 1.0) for v in range(resid.shape[2])], axis=1)  # (P, V)
        online.update(resid[:, f], share[..., None, None] * stats.covariance[None], previous, frame_period_s,
                      flat=flat)
        previous = resid[:, f]
    return online.current


def pooled_lag1(fits: Sequence[FitResult]) -> float:
    """The mean of the views' and axes' lag-1 (their ``lag1_autocorrelation``), each weighted by the
    consecutive pairs its view had (finite ones only; NaN if none)."""
    values, weights = [], []
    for fit in fits:
        pairs = float((fit.inliers[:, :-1] & fit.inliers[:, 1:]).sum())
        for v in np.asarray(fit.lag1_autocorrelation, dtype=np.float64):
            if np.isfinite(v) and pairs > 0:
                values.append(float(v))
                weights.append(pairs)
    return float(np.average(values, weights=weights)) if values else float('nan')


def describe(learned: LearnedDistortion, names: Sequence[str]) -> str:
    rows = [f'{learned.n_tracks} static tracks over {learned.n_frames} frames']
    for name, fit in zip(names, learned.fits):
        s = fit.sigma
        c = fit.covariance
        rows.append(f'  {name}: sigma = {s[0]:.2f} px (x), {s[1]:.2f} px (y), correlation '
                    f'{c[0, 1] / (s[0] * s[1]):+.2f}; lag-1 {fit.lag1_autocorrelation[0]:.2f} / '
                    f'{fit.lag1_autocorrelation[1]:.2f}; outliers {100 * fit.outlier_fraction:.1f}%')
    rows.append(f'  cross-view correlation: {learned.cross_view[0]:.3f} (x), {learned.cross_view[1]:.3f} (y)')
    rows.append(f'  temporal correlation: AR(1) lag-1 {learned.lag1:.3f} (pooled over the views and axes)')
    return '\n'.join(rows)


def describe_online(learned: DistortionStatistics, batch: LearnedDistortion, names: Sequence[str]) -> str:
    """What ``learn-distortion`` found: the online estimator's Sigma_x and lag-1 per camera (what is written),
    the batch fit's cross-view correlation, and the batch fit's sigma beside them for comparison."""
    rows = [f'{batch.n_tracks} static tracks over {batch.n_frames} frames']
    sigma, xy = learned.sigma, learned.xy_correlation
    for v, name in enumerate(names):
        rows.append(f'  {name}: sigma = {sigma[v, 0]:.2f} px (x), {sigma[v, 1]:.2f} px (y), correlation '
                    f'{xy[v]:+.2f}; lag-1 {learned.lag1[v]:.2f} (batch fit: sigma {batch.fits[v].sigma[0]:.2f} / '
                    f'{batch.fits[v].sigma[1]:.2f} px, outliers {100 * batch.fits[v].outlier_fraction:.1f}%)')
    if learned.shape is not None:
        for v, name in enumerate(names):
            rows.append(f'  {name}: sigma over the image {np.sqrt(learned.shape.ratios[v].min()):.2f}x to '
                        f'{np.sqrt(learned.shape.ratios[v].max()):.2f}x its mean')
    rows.append(f'  cross-view correlation: {batch.cross_view[0]:.3f} (x), {batch.cross_view[1]:.3f} (y)')
    rows.append(f'  temporal correlation: AR(1) lag-1 {float(np.mean(learned.lag1)):.3f} (pooled over the views)')
    return '\n'.join(rows)

"""Empirical Sigma_x fit (Alterman 2017 §3.1, §5, §7) against synthetic tracks with known truth.

Tolerances follow the sampling error: a variance estimated from N independent
2-D samples has a relative standard deviation of about sqrt(2/N) (2.9 % for
40 x 60), a bit more after trimming, and AR(1) frames at rho = 0.6 carry
about half the information, so the data sizes below put every tolerance at
>= 3 standard deviations.
"""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation.covariance_fit import FitResult, fit_distortion, trim_consistency_factor
from wavy_triangulation.estimation.distortion_field import (
    DistortionField,
    cross_view_correlation,
    fit_distortion_field,
)
from wavy_triangulation.estimation.distortion_model import (
    DistortionKind,
    DistortionModel,
)
from wavy_triangulation.estimation.synthetic_tracks import (
    make_tracks,
    pool_rig,
    random_points,
)
from wavy_triangulation.errors import InputError, ParameterError

SX, SY, CORR = 6.0, 4.0, 0.3
TRUE_COV = np.array([[SX * SX, CORR * SX * SY], [CORR * SX * SY, SY * SY]])
CAMS = pool_rig()
IMAGE = (CAMS[0].lens.width, CAMS[0].lens.height)


def tracks(seed: int, n_points: int, n_frames: int, cov: np.ndarray = TRUE_COV, **kwargs: float):
    rng = np.random.default_rng(seed)
    pts = random_points(rng, CAMS, n_points)
    model = DistortionModel(cov)
    return make_tracks(rng, CAMS, pts, n_frames, [model, model], **kwargs)


def entry_errors(est: np.ndarray, truth: np.ndarray = TRUE_COV) -> np.ndarray:
    """(2, 2) errors relative to sqrt(S_ii S_jj) (so the off-diagonal is on the variance scale)."""
    d = np.sqrt(np.diag(truth))
    return (est - truth) / np.outer(d, d)


def plain_residual_covariance(px: np.ndarray) -> np.ndarray:
    """The naive estimate: pooled residuals about each point's mean, divided by the sample count."""
    r = (px - np.nanmean(px, axis=1, keepdims=True)).reshape(-1, 2)
    return r.T @ r / len(r)


# ------------------------------------------------------------------ single view, independent frames
def test_recovers_anisotropic_covariance() -> None:
    syn = tracks(0, 200, 60)
    fit = fit_distortion(syn.pixels[:, :, 0])
    assert isinstance(fit, FitResult)
    assert fit.model.kind is DistortionKind.GAUSSIAN
    assert np.all(np.abs(entry_errors(fit.covariance)) < 0.05), fit.covariance
    assert fit.n_points == 200 and fit.n_samples == 200 * 60
    assert 0.0 < fit.outlier_fraction < 0.025          # the nominal 1 % of a 99 % cut-off
    # x_flat: the (trimmed) mean of 60 samples, its error on the scale of sigma / sqrt(60)
    z = (fit.flat - syn.flat[:, 0]) / (np.sqrt(np.diag(TRUE_COV)) / np.sqrt(60))
    assert np.all(np.sqrt(np.mean(z * z, axis=0)) < 1.2) and np.all(np.abs(z) < 6.0)
    assert np.all(np.abs(fit.lag1_autocorrelation) < 0.06)
    assert fit.inliers.shape == (200, 60) and not fit.flat.flags.writeable


def test_forty_points_sixty_frames() -> None:
    """The paper-sized data set (40 points, 2 s at 30 fps): sampling error ~4 % per entry, so 12 %."""
    fit = fit_distortion(tracks(1, 40, 60).pixels[:, :, 1])
    assert np.all(np.abs(entry_errors(fit.covariance)) < 0.12), fit.covariance
    assert np.allclose(fit.sigma, np.sqrt(np.diag(fit.covariance)))


def test_unbiased_for_few_frames() -> None:
    """F = 8: residuals about each point's own mean have (F-1)/F of Sigma; the fit corrects it."""
    px = tracks(2, 3000, 8).pixels[:, :, 0]
    fit = fit_distortion(px)
    assert np.all(np.abs(entry_errors(fit.covariance)) < 0.05), fit.covariance
    ratio_fit = np.trace(fit.covariance) / np.trace(TRUE_COV)
    ratio_plain = np.trace(plain_residual_covariance(px)) / np.trace(TRUE_COV)
    assert abs(ratio_fit - 1.0) < 0.04
    assert abs(ratio_plain - 7.0 / 8.0) < 0.03        # 12.5 % low without the correction


def test_robust_to_gross_outliers() -> None:
    syn = tracks(3, 100, 60, outlier_fraction=0.08)
    px = syn.pixels[:, :, 0]
    fit = fit_distortion(px, kind='mixture')
    assert np.all(np.abs(entry_errors(fit.covariance)) < 0.10), fit.covariance
    plain = plain_residual_covariance(px) * 60 / 59
    assert np.trace(plain) / np.trace(TRUE_COV) > 5.0  # the plain sample covariance is far off
    assert not np.any(fit.inliers & syn.outliers[:, :, 0])   # every gross outlier rejected
    assert 0.07 < fit.outlier_fraction < 0.11         # 8 % outliers + ~1 % Gaussian tail
    assert fit.model.kind is DistortionKind.MIXTURE and fit.model.alpha == 0.98
    assert fit.model.tail_scale == 7.0


def test_missing_frames_and_points() -> None:
    syn = tracks(4, 120, 60)
    px = syn.pixels[:, :, 0].copy()
    rng = np.random.default_rng(40)
    drop = rng.random(px.shape[:2]) < 0.2
    px[drop] = np.nan
    px[rng.random(px.shape[:2]) < 0.05, 1] = np.nan  # one coordinate missing: the frame is missing
    px[0] = np.nan                                     # never seen
    px[1, 1:] = np.nan                                 # seen once
    fit = fit_distortion(px)
    assert np.all(np.abs(entry_errors(fit.covariance)) < 0.08), fit.covariance
    assert fit.n_points == 118
    assert fit.n_samples == int((~np.isnan(px).any(axis=2))[2:].sum())
    assert np.all(np.isnan(fit.flat[0]))
    np.testing.assert_array_equal(fit.flat[1], px[1, 0])
    assert not fit.inliers[0].any() and not fit.inliers[1].any()


def test_consistency_factor() -> None:
    """k(c) for 2 dof at the 99 % quantile, against a Monte Carlo trimmed Gaussian."""
    c = -2.0 * np.log(0.01)
    z = np.random.default_rng(5).standard_normal((400_000, 2))
    kept = z[(z * z).sum(axis=1) <= c]
    assert trim_consistency_factor(c) == pytest.approx(1.0 / kept.var(axis=0).mean(), rel=0.01)
    assert trim_consistency_factor(c) == pytest.approx(1.0488, abs=1e-3)


# ------------------------------------------------------------------ temporal correlation
def test_ar1_lag1_and_sigma_independent_model() -> None:
    """rho = 0.6 (paper §5): the lag-1 estimate is ~0.6 (mean removal biases it low by
    ~1.8/F, 0.03 at F = 60) and Sigma is still within ~10 % for long tracks
    (low by ~2 rho/((1 - rho) F), 2.5 % at F = 120)."""
    fit = fit_distortion(tracks(6, 40, 60, rho=0.6).pixels[:, :, 0])
    assert np.all(np.abs(fit.lag1_autocorrelation - 0.6) < 0.1), fit.lag1_autocorrelation
    long = fit_distortion(tracks(7, 150, 120, rho=0.6).pixels[:, :, 0])
    assert np.all(np.abs(entry_errors(long.covariance)) < 0.10), long.covariance
    assert np.all(np.abs(long.lag1_autocorrelation - 0.6) < 0.06)


def test_ar1_model_debiases_short_tracks() -> None:
    """F = 15, rho = 0.6: the independent model is ~19 % low and its lag-1 ~0.45;
    temporal='ar1' corrects both."""
    px = tracks(8, 400, 15, rho=0.6).pixels[:, :, 0]
    plain = fit_distortion(px)
    ar1 = fit_distortion(px, temporal='ar1')
    assert ar1.temporal == 'ar1'
    assert np.trace(plain.covariance) / np.trace(TRUE_COV) < 0.88
    assert np.all(plain.lag1_autocorrelation < 0.5)
    assert abs(np.trace(ar1.covariance) / np.trace(TRUE_COV) - 1.0) < 0.07
    assert np.all(np.abs(entry_errors(ar1.covariance)) < 0.10), ar1.covariance
    assert np.all(np.abs(ar1.lag1_autocorrelation - 0.6) < 0.05), ar1.lag1_autocorrelation


def test_ar1_model_on_independent_frames() -> None:
    fit = fit_distortion(tracks(9, 100, 30).pixels[:, :, 0], temporal='ar1')
    assert np.all(np.abs(fit.lag1_autocorrelation) < 0.05)
    assert np.all(np.abs(entry_errors(fit.covariance)) < 0.08)


# ------------------------------------------------------------------ coarse grid over the image
def varying_tracks(seed: int, n_points: int, n_frames: int):
    """Isotropic distortion whose sigma grows linearly from 3 px (left edge) to 7 px (right edge)."""
    syn = tracks(seed, n_points, n_frames, cov=np.eye(2), outlier_fraction=0.03)
    flat = syn.flat[:, 0]
    sigma = 3.0 + 4.0 * flat[:, 0] / IMAGE[0]
    px = flat[:, None] + (syn.pixels[:, :, 0] - flat[:, None]) * sigma[:, None, None]
    return px, flat, sigma


def test_field_recovers_varying_sigma() -> None:
    px, flat, sigma = varying_tracks(10, 200, 40)
    field = fit_distortion_field(px, image_size=IMAGE, cells=(4, 3))
    glob = fit_distortion(px)
    est = field.models_at(flat)
    assert est.shape == (200, 2, 2)
    err_field = np.abs(est[:, [0, 1], [0, 1]] / sigma[:, None] ** 2 - 1.0)
    err_glob = np.abs(np.diag(glob.covariance)[None] / sigma[:, None] ** 2 - 1.0)
    assert err_field.mean() < 0.12
    assert err_field.mean() < 0.35 * err_glob.mean()
    # per-cell sigma_x grows from left to right in every row that was fitted
    sig_cells = np.sqrt(field.covariances[..., 0, 0])
    for row, fb in zip(sig_cells, field.fallback, strict=True):
        assert np.all(np.diff(row[~fb]) > 0)
    assert field.cells == (4, 3) and field.covariances.shape == (3, 4, 2, 2)
    np.testing.assert_allclose(field.covariances[field.fallback], np.broadcast_to(
        glob.covariance, (int(field.fallback.sum()), 2, 2)))
    assert np.all(field.counts[~field.fallback] >= 100)


def test_field_interpolation() -> None:
    px, _flat, _sigma = varying_tracks(11, 200, 40)
    field = fit_distortion_field(px, image_size=IMAGE, cells=(4, 3), kind='mixture', alpha=0.95)
    xc, yc = field.centres
    c = field.covariances
    np.testing.assert_allclose(field.models_at(np.array([[xc[1], yc[1]]]))[0], c[1, 1])
    mid = field.models_at(np.array([[0.5 * (xc[1] + xc[2]), yc[1]]]))[0]
    np.testing.assert_allclose(mid, 0.5 * (c[1, 1] + c[1, 2]))
    quarter = field.models_at(np.array([[xc[2], 0.75 * yc[0] + 0.25 * yc[1]]]))[0]
    np.testing.assert_allclose(quarter, 0.75 * c[0, 2] + 0.25 * c[1, 2])
    np.testing.assert_allclose(field.models_at(np.array([[-50.0, -50.0]]))[0], c[0, 0])  # clamped
    np.testing.assert_allclose(field.models_at(np.array([[1e4, 1e4]]))[0], c[-1, -1])
    grid = np.stack(np.meshgrid(np.linspace(0, IMAGE[0], 33), np.linspace(0, IMAGE[1], 25)), -1).reshape(-1, 2)
    assert np.all(np.linalg.eigvalsh(field.models_at(grid))[:, 0] > 0.0)
    model = field.model_at(np.array([300.0, 200.0]))
    assert isinstance(model, DistortionModel)
    assert model.kind is DistortionKind.MIXTURE and model.alpha == 0.95
    np.testing.assert_allclose(model.covariance, field.models_at(np.array([[300.0, 200.0]]))[0])


def test_single_cell_field_is_the_global_fit() -> None:
    px = tracks(12, 60, 30).pixels[:, :, 0]
    field = fit_distortion_field(px, image_size=IMAGE, cells=(1, 1))
    assert isinstance(field, DistortionField)
    np.testing.assert_allclose(field.covariances[0, 0], fit_distortion(px).covariance)
    np.testing.assert_allclose(field.model_at(np.array([10.0, 470.0])).covariance, field.covariances[0, 0])


def test_field_sparse_cells_fall_back() -> None:
    px = tracks(13, 30, 20).pixels[:, :, 0]
    field = fit_distortion_field(px, image_size=IMAGE, cells=(4, 3), min_cell_samples=1000)
    assert field.fallback.all()
    np.testing.assert_allclose(field.covariances, np.broadcast_to(field.global_model.covariance, (3, 4, 2, 2)))
    assert field.counts.sum() == 30 * 20


# ------------------------------------------------------------------ cross-view
@pytest.mark.parametrize('corr', [0.0, 0.15, 0.6])
def test_cross_view_correlation(corr: float) -> None:
    syn = tracks(14, 150, 60, cross_view_correlation=corr, outlier_fraction=0.05)
    est = cross_view_correlation(syn.pixels[:, :, 0], syn.pixels[:, :, 1])
    assert est.shape == (2,)
    np.testing.assert_allclose(est, corr, atol=0.04)


def test_cross_view_correlation_of_identical_views() -> None:
    px = tracks(15, 30, 30).pixels[:, :, 0]
    np.testing.assert_allclose(cross_view_correlation(px, px), 1.0, atol=1e-9)


# ------------------------------------------------------------------ bad input
GOOD = tracks(16, 5, 10).pixels[:, :, 0]


@pytest.mark.parametrize('value, pattern', [
    (GOOD[..., :1], r'tracks must have shape \(P, F, 2\)'),
    (GOOD[:, :, None, :], r'tracks must have shape \(P, F, 2\)'),
    (GOOD[:, 0], r'tracks must have shape \(P, F, 2\)'),
    (GOOD[:, :1], r'tracks needs at least 1 point and 2 frames'),
    ('not numbers', r'tracks must be a numeric'),
    (np.where(np.arange(10)[None, :, None] == 3, np.inf, GOOD), r'tracks must be finite or NaN'),
    (np.full((5, 10, 2), np.nan), r'tracks contains no finite samples \(all NaN\)'),
    (GOOD[:1, :4], r'tracks has 4 usable samples .* fewer than min_samples=10'),
    (np.where(np.arange(10)[None, :, None] == 0, GOOD, np.nan), r'tracks has 0 usable samples'),
    (np.broadcast_to(GOOD[:, :1], GOOD.shape), r'tracks: the tracks do not move along x'),
])
def test_bad_tracks(value: object, pattern: str) -> None:
    with pytest.raises((ValueError, InputError), match=pattern):
        fit_distortion(value)  # type: ignore[arg-type]


def test_collinear_distortion_is_singular() -> None:
    line = GOOD.copy()
    line[..., 1] = 2.0 * line[..., 0]
    with pytest.raises(InputError, match=r'tracks: the residual covariance is singular'):
        fit_distortion(line)


@pytest.mark.parametrize('kwargs, pattern', [
    ({'kind': 'student'}, r'DistortionModel\.kind'),
    ({'alpha': 0.0}, r'DistortionModel\.alpha'),
    ({'tail_scale': 0.5}, r'DistortionModel\.tail_scale'),
    ({'min_samples': 2}, r'min_samples must be an integer >= 3'),
    ({'inlier_probability': 1.0}, r'inlier_probability must be in \(0.5, 1\)'),
    ({'temporal': 'ar2'}, r"temporal must be 'independent' or 'ar1'"),
    ({'max_iter': 0}, r'max_iter must be a positive integer'),
])
def test_bad_options(kwargs: dict, pattern: str) -> None:
    with pytest.raises((ValueError, InputError, ParameterError), match=pattern):
        fit_distortion(GOOD, **kwargs)


def test_bad_field_and_cross_view_input() -> None:
    with pytest.raises((ValueError, InputError), match=r'image_size must be positive'):
        fit_distortion_field(GOOD, image_size=(640, -480))
    with pytest.raises((ValueError, InputError), match=r'image_size must have shape'):
        fit_distortion_field(GOOD, image_size=(640,))
    with pytest.raises((ValueError, InputError), match=r'cells must be two integers'):
        fit_distortion_field(GOOD, image_size=IMAGE, cells=(0, 3))
    with pytest.raises((ValueError, InputError), match=r'cells must be two integers'):
        fit_distortion_field(GOOD, image_size=IMAGE, cells=(2.5, 3))
    with pytest.raises((ValueError, InputError), match=r'min_cell_samples'):
        fit_distortion_field(GOOD, image_size=IMAGE, min_cell_samples=1)
    field = fit_distortion_field(GOOD, image_size=IMAGE, cells=(2, 2))
    with pytest.raises((ValueError, InputError), match=r'pixels must have shape'):
        field.models_at(np.zeros((3, 3)))
    with pytest.raises((ValueError, InputError), match=r'pixel must be finite'):
        field.model_at(np.array([np.nan, 1.0]))
    with pytest.raises((ValueError, InputError), match=r'tracks_left and tracks_right must have the same shape'):
        cross_view_correlation(GOOD, GOOD[:, :8])
    with pytest.raises((ValueError, InputError), match=r'tracks_right contains no finite samples'):
        cross_view_correlation(GOOD, np.full_like(GOOD, np.nan))
    with pytest.raises((ValueError, InputError), match=r'DistortionField.covariances must all be positive definite'):
        DistortionField(covariances=-np.ones((1, 1, 2, 2)) * np.eye(2), image_size=IMAGE,
                        global_model=DistortionModel(), counts=np.zeros((1, 1)), fallback=np.ones((1, 1)))

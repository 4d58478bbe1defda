"""Autocorrelation, its AR(1) prior and its shrinkage, and variance inflation against AR(1) closed forms."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation.autocorrelation import (ar1_autocorrelation, pooled_autocorrelation,
                                                             shrunk_autocorrelation, variance_inflation)


def _ar1(rng: np.random.Generator, tracks: int, frames: int, rho: float) -> np.ndarray:
    e = rng.standard_normal((tracks, frames, 2))
    x = np.empty_like(e)
    x[:, 0] = e[:, 0]
    for f in range(1, frames):
        x[:, f] = rho * x[:, f - 1] + np.sqrt(1 - rho * rho) * e[:, f]
    return x


def test_variance_inflation_of_ar1_matches_the_closed_form() -> None:
    rho, n = 0.6, 16
    closed = (1 + rho) / (1 - rho) - 2 * rho * (1 - rho ** n) / (n * (1 - rho) ** 2)
    assert variance_inflation(rho ** np.arange(n), n) == pytest.approx(closed, rel=1e-12)
    assert variance_inflation(np.array([1.0, 0.0, 0.0]), np.array([1, 5, 50])) == pytest.approx([1, 1, 1])


@pytest.mark.parametrize('rho', [0.0, 0.6])
def test_pooled_estimate_recovers_ar1_after_mean_removal(rho: float) -> None:
    x = _ar1(np.random.default_rng(1), 800, 40, rho)
    resid = x - x.mean(axis=1, keepdims=True)  # what an estimator sees: its own fitted mean removed
    est, _ = pooled_autocorrelation(resid, max_lag=20, variance=1.0)
    assert est[1] == pytest.approx(rho, abs=0.04)
    # and the variance of a track's mean is predicted by the inflation factor
    empirical = x.mean(axis=1).var() * 40
    assert variance_inflation(est, 40) == pytest.approx(empirical, rel=0.15)


def test_missing_frames_and_bad_shapes() -> None:
    x = _ar1(np.random.default_rng(2), 200, 20, 0.5)
    x[:, ::3] = np.nan
    est, _ = pooled_autocorrelation(x, max_lag=5, variance=1.0, mean_length=1e9)
    assert np.isfinite(est).all() and est[0] == 1.0 and 0.3 < est[1] < 0.7
    with pytest.raises(ValueError, match='shape'):
        pooled_autocorrelation(np.zeros((5, 2)), max_lag=3)


def _windows(x: np.ndarray, window: int = 32) -> np.ndarray:
    """Mean-removed tracks (T, n, 2) as the accumulator's windows: the last ``window`` frames, oldest first."""
    n = x.shape[1]
    w = min(n, window)
    out = np.full((len(x), window, 2), np.nan)
    out[:, window - w:] = (x - x.mean(axis=1, keepdims=True))[:, n - w:]
    return out


def test_ar1_prior_is_the_closed_form() -> None:
    assert ar1_autocorrelation(0.7, 4) == pytest.approx([1.0, 0.7, 0.49, 0.343, 0.2401])
    with pytest.raises(ValueError, match='lag1'):
        ar1_autocorrelation(1.0, 4)


def test_without_data_the_prior_is_used() -> None:
    prior = ar1_autocorrelation(0.7, 31)
    est = shrunk_autocorrelation(np.full((10, 32, 2), np.nan), np.full(10, 5), prior=prior, prior_sd=0.1)
    np.testing.assert_allclose(est.rho, prior)
    assert (est.data_weight == 0).all() and (est.pairs == 0).all()


def test_young_windows_move_from_the_prior_to_the_truth_as_they_grow_in_number() -> None:
    """Windows of 3 frames (a track's first publication) of an AR(1) 0.9, prior 0.5: the VIF(3) used goes
    from near the prior's to the true one as the number of such tracks grows."""
    rng = np.random.default_rng(3)
    true_vif = variance_inflation(0.9 ** np.arange(32), 3)
    prior = ar1_autocorrelation(0.5, 31)
    got = []
    for tracks in (30, 1000, 30000):
        est = shrunk_autocorrelation(_windows(_ar1(rng, tracks, 3, 0.9)), np.full(tracks, 3), prior=prior,
                                     prior_sd=0.1)
        got.append(float(variance_inflation(est.rho, 3)))
    assert variance_inflation(prior, 3) < got[0] < got[1] < got[2]
    assert got[0] < 0.5 * (variance_inflation(prior, 3) + true_vif) < got[1]
    assert got[2] == pytest.approx(true_vif, rel=0.03)


@pytest.mark.parametrize('rho', [0.3, 0.6, 0.9])
def test_long_tracks_override_a_wrong_prior(rho: float) -> None:
    x = _ar1(np.random.default_rng(4), 1000, 200, rho)
    est = shrunk_autocorrelation(_windows(x), np.full(1000, 200), prior=ar1_autocorrelation(0.7, 31), prior_sd=0.1)
    assert est.rho[1] == pytest.approx(rho, abs=0.04) and est.data_weight[1] > 0.9
    # the window sees lags up to 31 only: the truth's VIF over those lags
    for n in (5, 200):
        assert variance_inflation(est.rho, n) == pytest.approx(variance_inflation(rho ** np.arange(32), n), rel=0.1)


def test_a_mix_of_track_lengths_is_debiased_exactly() -> None:
    """Tracks of 3 to 60 frames pooled: each length's mean removal is accounted for on its own; the VIF
    of every length comes out right, from a wrong prior."""
    rng = np.random.default_rng(5)
    lengths = rng.integers(3, 61, 1600)
    windows = np.concatenate([_windows(_ar1(rng, 1, int(n), 0.6)) for n in lengths])
    est = shrunk_autocorrelation(windows, lengths, prior=ar1_autocorrelation(0.3, 31), prior_sd=0.1)
    for n in (3, 5, 10, 40):
        truth = variance_inflation(0.6 ** np.arange(32), n)
        assert variance_inflation(est.rho, n) == pytest.approx(truth, rel=0.1)


def test_the_mean_removed_by_a_fitted_point_is_accounted_for() -> None:
    """A 3-D point fitted to two views removes the projection of the 4 pixel means onto its 3-D column
    space (rank 3), so a share 3/4 in expectation: the residuals of such a fit, with ``mean_removed``."""
    rng = np.random.default_rng(6)
    tracks, n = 3000, 6
    d = _ar1(rng, 2 * tracks, n, 0.6).reshape(tracks, 2, n, 2).transpose(0, 2, 1, 3).reshape(tracks, n, 4)
    basis, _ = np.linalg.qr(rng.standard_normal((tracks, 4, 3)))  # a random 3-D column space per track
    proj = basis @ basis.transpose(0, 2, 1)
    resid = d - np.einsum('tij,tj->ti', proj, d.mean(axis=1))[:, None]
    windows = np.full((2 * tracks, 32, 2), np.nan)
    windows[:, -n:] = resid.reshape(tracks, n, 2, 2).transpose(0, 2, 1, 3).reshape(2 * tracks, n, 2)
    prior = ar1_autocorrelation(0.3, 31)
    right = shrunk_autocorrelation(windows, np.full(2 * tracks, n), prior=prior, prior_sd=0.1, mean_removed=0.75)
    wrong = shrunk_autocorrelation(windows, np.full(2 * tracks, n), prior=prior, prior_sd=0.1, mean_removed=1.0)
    true_vif = variance_inflation(0.6 ** np.arange(32), n)
    assert variance_inflation(right.rho, n) == pytest.approx(true_vif, rel=0.06)
    assert variance_inflation(wrong.rho, n) > 1.1 * true_vif

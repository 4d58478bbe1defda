"""Autocorrelation and variance inflation against AR(1) closed forms."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation.autocorrelation import pooled_autocorrelation, variance_inflation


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

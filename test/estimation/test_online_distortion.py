"""The online distortion statistics against residuals drawn from a known Sigma_x and AR(1) lag-1."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation.online_distortion import (DistortionStatistics, OnlineDistortion,
                                                             OnlineDistortionParams)

TRUE = np.array([[[49.0, 10.0], [10.0, 36.0]], [[64.0, 0.0], [0.0, 25.0]]])
CHOL = np.linalg.cholesky(TRUE)
DT = 1.0 / 30.0


def _ar1(rng: np.random.Generator, n: int, frames: int, rho: float, scale=lambda t: 1.0):
    """``frames`` frames of n landmarks' residuals (n, V, 2): AR(1) in time with lag-1 ``rho`` and
    covariance ``scale(t)^2 TRUE``."""
    e = np.einsum('vij,nvj->nvi', CHOL, rng.standard_normal((n, 2, 2)))
    for t in range(frames):
        e = rho * e + np.sqrt(1 - rho ** 2) * np.einsum('vij,nvj->nvi', CHOL, rng.standard_normal((n, 2, 2)))
        yield t, e * scale(t)


def _run(prior_factor: float, *, frames: int = 90, outliers: float = 0.0, rho: float = 0.6, seed: int = 1,
         scale=lambda t: 1.0, params: OnlineDistortionParams = OnlineDistortionParams()):
    rng = np.random.default_rng(seed)
    od = OnlineDistortion(TRUE * prior_factor, 0.3, params)
    prev = None
    history, said = [], []
    for t, e in _ar1(rng, 200, frames, rho, scale):
        r = e.copy()
        bad = rng.random(len(r)) < outliers
        r[bad] += rng.normal(0.0, 60.0, (int(bad.sum()), 2, 2))  # mis-tracked points
        stats, lines = od.update(r, np.zeros(r.shape + (2,)), np.full_like(r, np.nan) if prev is None else prev, DT)
        prev = r
        history.append(stats)
        said += [(t, line) for line in lines]
    return history, said


def _sigma_error(stats: DistortionStatistics, scale: float = 1.0) -> float:
    return float(np.abs(stats.sigma / (scale * np.sqrt(np.einsum('vii->vi', TRUE))) - 1.0).max())


@pytest.mark.parametrize('prior_factor', [0.25, 4.0])
def test_from_a_prior_4x_off_the_estimate_reaches_the_truth_in_a_second(prior_factor: float) -> None:
    history, said = _run(prior_factor, frames=30, outliers=0.05)
    assert _sigma_error(history[0]) > 0.15  # the first frame still half the prior
    assert _sigma_error(history[-1]) < 0.05
    xy = TRUE[:, 0, 1] / np.sqrt(TRUE[:, 0, 0] * TRUE[:, 1, 1])
    assert np.abs(history[-1].xy_correlation - xy).max() < 0.05
    assert not said  # a wrong prior is not a change of the sea


def test_mis_tracked_points_do_not_inflate_it() -> None:
    clean, _ = _run(1.0, outliers=0.0)
    dirty, _ = _run(1.0, outliers=0.1)
    assert _sigma_error(clean[-1]) < 0.03
    assert _sigma_error(dirty[-1]) < 0.05
    # a plain covariance of the same residuals would be ~3x too large: the outliers have sigma 60 px
    assert np.abs(dirty[-1].sigma / clean[-1].sigma - 1.0).max() < 0.05


def test_the_lag1_follows_the_residuals() -> None:
    for rho in (0.3, 0.7):
        history, _ = _run(1.0, rho=rho, frames=150)
        assert np.abs(history[-1].lag1 - rho).max() < 0.04


def test_what_the_fit_absorbed_is_added_back() -> None:
    """Residuals short of the distortion by J C J^T (here a fixed 20 % of Sigma_x): with that given as
    ``absorbed`` the estimate is the distortion's, without it 20 % low in variance."""
    rng = np.random.default_rng(3)
    absorbed = 0.2 * TRUE
    short = np.linalg.cholesky(TRUE - absorbed)
    given = OnlineDistortion(TRUE, 0.0)
    ignored = OnlineDistortion(TRUE, 0.0)
    for _ in range(60):
        r = np.einsum('vij,nvj->nvi', short, rng.standard_normal((300, 2, 2)))
        none = np.full_like(r, np.nan)
        a, _ = given.update(r, np.broadcast_to(absorbed, (300, 2, 2, 2)), none, DT)
        b, _ = ignored.update(r, np.zeros((300, 2, 2, 2)), none, DT)
    assert _sigma_error(a) < 0.03
    assert np.allclose(b.sigma / a.sigma, np.sqrt(0.8), atol=0.03)


def test_a_ramped_sea_is_followed_within_the_forgetting_lag() -> None:
    """sigma growing 4x over 20 s: the estimate lags by about the forgetting time, never more."""
    grow = (lambda t: 1.0 + 3.0 * min(t * DT / 20.0, 1.0))
    forgetting = OnlineDistortionParams().forgetting_s
    history, said = _run(1.0, frames=600 + int(4 * forgetting / DT), scale=grow)
    for t in (150, 300, 450, 599):
        lagged = grow(t - forgetting / DT)  # the scale one forgetting time ago
        err = history[t].sigma / np.sqrt(np.einsum('vii->vi', TRUE))
        assert (err > 0.95 * lagged).all() and (err < 1.02 * grow(t)).all()
    assert _sigma_error(history[-1], 4.0) < 0.05  # caught up once the ramp ends
    assert not said  # gradual: no sudden-change warning


def test_a_sudden_change_is_said_once_and_followed_fast() -> None:
    """After the first forgetting time (before it, the memory is still growing and a departure is a
    wrong prior being left, not a change of the sea)."""
    at = int(OnlineDistortionParams().forgetting_s / DT) + 60
    jump = (lambda t: 1.0 if t < at else 2.0)
    history, said = _run(1.0, frames=at + 60, scale=jump)
    assert len(said) == 2 and all(at < t <= at + 15 for t, _ in said)  # once per view, within half a second
    assert 'suddenly' in said[0][1]
    assert _sigma_error(history[at + 30], 2.0) < 0.06  # within a second, not the forgetting time
    assert _sigma_error(history[at + 45], 2.0) < 0.05
    assert not history[-1].sudden.any()


def test_a_frame_without_enough_residuals_changes_nothing() -> None:
    od = OnlineDistortion(TRUE, 0.5)
    before = od.current
    r = np.full((5, 2, 2), 3.0)
    stats, _ = od.update(r, np.zeros((5, 2, 2, 2)), r, DT)
    assert np.array_equal(stats.covariance, before.covariance) and np.array_equal(stats.lag1, before.lag1)


def test_bad_input_is_refused_with_its_name() -> None:
    with pytest.raises(ValueError, match='prior'):
        OnlineDistortion(np.zeros((2, 2, 2)), 0.5)
    with pytest.raises(ValueError, match='forgetting_s'):
        OnlineDistortionParams(forgetting_s=0.0)
    od = OnlineDistortion(TRUE, 0.5)
    with pytest.raises(ValueError, match='residuals'):
        od.update(np.zeros((3, 3, 2)), np.zeros((3, 3, 2, 2)), np.zeros((3, 3, 2)), DT)
    with pytest.raises(ValueError, match='dt_s'):
        od.update(np.zeros((3, 2, 2)), np.zeros((3, 2, 2, 2)), np.zeros((3, 2, 2)), float('nan'))


def test_differs_by_the_tolerance() -> None:
    a = DistortionStatistics(covariance=TRUE.copy(), lag1=np.array([0.5, 0.5]))
    b = DistortionStatistics(covariance=TRUE * 1.04 ** 2, lag1=np.array([0.5, 0.5]))
    assert b.differs(a, 0.03) and not b.differs(a, 0.05)
    c = DistortionStatistics(covariance=TRUE.copy(), lag1=np.array([0.5, 0.55]))
    assert c.differs(a, 0.03)


def test_the_gates_allow_for_the_prior_until_the_data_decide() -> None:
    """``prior_share`` is 1 before any data and decays with them; the gate covariance is the estimate times
    ``spread^share``."""
    od = OnlineDistortion(TRUE * 0.25, 0.5)
    assert np.allclose(od.current.prior_share, 1.0)
    np.testing.assert_allclose(od.current.gate_covariance(4.0), TRUE)  # the prior widened back to the truth
    history, _ = _run(0.25, frames=90)
    shares = np.array([h.prior_share for h in history])
    assert (np.diff(shares, axis=0) <= 1e-12).all() and shares[-1].max() < 0.01
    np.testing.assert_allclose(history[-1].gate_covariance(4.0), history[-1].covariance, rtol=0.02)


def test_a_burst_shorter_than_the_short_memory_is_no_sudden_change() -> None:
    """A wave group: sigma x3 for 3 frames (0.1 s), then back; not a wake (the short-term variance leaves
    the band, for less than the short memory)."""
    burst = (lambda t: 3.0 if 80 <= t < 83 else 1.0)
    _, said = _run(1.0, frames=140, scale=burst)
    assert not said

"""Distortion statistics against sequences whose statistics are known in closed form."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.cli import main
from wavy_triangulation.sim.distortion_statistics import distortion_statistics, measure
from wavy_triangulation.sim.scenario import load_scenario
from wavy_triangulation.errors import ParameterError

TINY = Path(__file__).with_name('tiny_scenario.yaml')


def _ar1(rng: np.random.Generator, frames: int, shape: tuple[int, ...], rho: float) -> np.ndarray:
    out = np.empty((frames,) + shape)
    out[0] = rng.standard_normal(shape)
    for f in range(1, frames):
        out[f] = rho * out[f - 1] + np.sqrt(1 - rho ** 2) * rng.standard_normal(shape)
    return out


def test_ar1_views_with_known_lag1_cross_correlation_and_sigma() -> None:
    rng = np.random.default_rng(0)
    frames, points, rho, c = 400, 300, 0.6, 0.15
    a = _ar1(rng, frames, (points, 2), rho)
    b = c * a + np.sqrt(1 - c ** 2) * _ar1(rng, frames, (points, 2), rho)  # corr(a, b) = c, lag-1 of b = rho
    flat = rng.uniform(0, 600, (2, points, 2))
    scale = np.array([3.0, 2.0])  # px along x and y
    st = distortion_statistics(flat, flat[None] + 5.0 + np.stack([a, b], axis=1) * scale)
    assert st.sigma_px == pytest.approx(np.tile(scale, (2, 1)), rel=0.02)
    assert st.lag1 == pytest.approx([rho, rho], abs=0.01)
    assert st.cross_view == pytest.approx([c, c], abs=0.01)
    assert st.correlation_time_frames == 2  # 0.6^2 = 0.36 < 1/e < 0.6
    assert st.frames == frames and st.points == points


def test_oscillating_distortion_correlation_times() -> None:
    # d = cos(2 pi f / T + phase): autocorrelation cos(2 pi k / T) -> 1/e at k > 7.22, zero at T / 4 = 9.5
    rng = np.random.default_rng(1)
    period, frames, points = 38.0, 760, 200
    phase = rng.uniform(0, 2 * np.pi, (1, 2, points, 2))
    d = np.cos(2 * np.pi * np.arange(frames)[:, None, None, None] / period + phase)
    st = distortion_statistics(np.zeros((2, points, 2)), d)
    assert st.correlation_time_frames == 8
    assert st.decorrelation_frames == 10
    assert st.lag1 == pytest.approx(np.cos(2 * np.pi / period) * np.ones(2), abs=0.01)
    assert st.autocorrelation[19] == pytest.approx(-1.0, abs=0.03)


def test_points_never_seen_are_ignored_not_poisoning() -> None:
    rng = np.random.default_rng(2)
    d = rng.standard_normal((50, 2, 40, 2))
    clean = distortion_statistics(np.zeros((2, 40, 2)), d)
    d_holes = d.copy()
    d_holes[:, 1, :5] = np.nan  # five points never seen by the second view
    d_holes[10:20, 0, 7] = np.nan  # one point lost for a while
    st = distortion_statistics(np.zeros((2, 40, 2)), d_holes)
    assert np.isfinite(st.sigma_px).all() and np.isfinite(st.cross_view).all() and np.isfinite(st.lag1).all()
    assert st.sigma_px == pytest.approx(clean.sigma_px, rel=0.1)


def test_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match='distorted must be'):
        distortion_statistics(np.zeros((2, 3, 2)), np.zeros((5, 2, 4, 2)))


def test_measure_is_zero_under_flat_water_and_nonzero_under_ripples() -> None:
    tiny = load_scenario(TINY)
    st = measure(tiny, frames=6, points_per_side=2)
    assert st.frames == 6 and st.points == 4 and (st.sigma_px > 0.05).all()
    calm = load_scenario('calm')
    assert np.nanmax(measure(calm, frames=3, points_per_side=2).sigma_px) < 1e-6
    with pytest.raises(ParameterError, match='at least 3 frames'):
        measure(tiny, frames=2)


def test_simulate_stats_prints_every_statistic(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['simulate', str(TINY), '--output', str(tmp_path / 'b'), '--frames', '1', '--supersample', '1',
                 '--stats', '--stats-frames', '5']) == 0
    out = capsys.readouterr().out
    for what in ('sigma =', 'cross-view correlation', 'lag-1 autocorrelation', 'correlation time'):
        assert what in out

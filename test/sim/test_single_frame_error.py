"""The single-frame ML error against its closed forms: zero without waves, the linearised
Cramér–Rao spread for independent Gaussian pixel noise."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.sim.scenario import load_scenario, sample_points
from wavy_triangulation.sim.single_frame_error import single_frame_error


def _flat(sc, pts: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.stack([cam.project(pts).pixels for cam in sc.cameras])  # (V, P, 2)


def test_flat_water_has_no_single_frame_error() -> None:
    sc = load_scenario('pool')
    pts = sample_points(sc, 3)
    err = single_frame_error(sc.cameras, pts, np.repeat(_flat(sc, pts)[None], 4, axis=0), np.full((2, 2), 3.0))
    assert err.mean_m < 1e-6 and err.samples == 4 * len(pts)
    assert err.range_m == pytest.approx((np.linalg.norm(pts, axis=1).min(), np.linalg.norm(pts, axis=1).max()))


def test_gaussian_pixel_noise_gives_the_cramer_rao_mean_error() -> None:
    """For x = x_flat(A) + n, n ~ N(0, s^2 I), the ML error is ~N(0, (sum_v J^T J / s^2)^-1) (small s)."""
    sc = load_scenario('pool')
    pts = sample_points(sc, 3)
    s, frames = 2.0, 400
    rng = np.random.default_rng(0)
    noisy = _flat(sc, pts)[None] + rng.normal(0.0, s, (frames, 2, len(pts), 2))
    err = single_frame_error(sc.cameras, pts, noisy, np.full((2, 2), s))
    info = sum(np.einsum('pji,pjk->pik', j, j) for j in (c.project(pts, jacobian=True).jacobian for c in sc.cameras))
    cov = np.linalg.inv(info) * s ** 2
    z = rng.standard_normal((len(pts), 20000, 3))
    expected = np.linalg.norm(np.einsum('pij,psj->psi', np.linalg.cholesky(cov), z), axis=-1).mean()
    assert err.mean_m == pytest.approx(expected, rel=0.08)
    assert err.samples == frames * len(pts)


def test_unseen_pixels_are_left_out_and_shapes_are_checked() -> None:
    sc = load_scenario('pool')
    pts = sample_points(sc, 2)
    px = np.repeat(_flat(sc, pts)[None], 3, axis=0)
    px[1, 0, 2] = np.nan
    assert single_frame_error(sc.cameras, pts, px, np.ones((2, 2))).samples == 3 * len(pts) - 1
    with pytest.raises(ValueError, match='sigma_px'):
        single_frame_error(sc.cameras, pts, px, np.ones(2))

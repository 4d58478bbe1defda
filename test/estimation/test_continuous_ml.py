"""The continuous ML estimator against known truth on synthetic tracks."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation import DistortionModel, EstimateStatus, uncertainty_threshold
from wavy_triangulation.estimation.continuous_ml import ContinuousConfig, estimate_tracks
from wavy_triangulation.estimation.gauss_newton import QuadraticStats, project_views
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points

CAMS = pool_rig()
GAUSS = [DistortionModel.isotropic(5.0)] * 2
INDEPENDENT = ContinuousConfig(correct_correlation=False)


def _points(seed: int, n: int) -> np.ndarray:
    return random_points(np.random.default_rng(seed), CAMS, n)


def _errors(est: list, pts: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.array([e.point for e in est]) - pts, axis=1)


def _coverage(est: list, pts: np.ndarray) -> float:
    return float(np.mean([e.box_contains(p) for e, p in zip(est, pts)]))


def _nominal_box_coverage(est: list, rng: np.random.Generator, tau: float = 0.01) -> float:
    """P(a Gaussian draw with the reported covariance falls in the reported box), averaged."""
    thr = uncertainty_threshold(tau)
    hits = []
    for e in est[:50]:
        d = rng.multivariate_normal(np.zeros(3), e.covariance, size=4000)
        half = np.sqrt(thr * np.diag(e.covariance))
        hits.append(np.mean(np.all(np.abs(d) <= half, axis=1)))
    return float(np.mean(hits))


def test_undistorted_pixels_give_the_point_exactly() -> None:
    pts = _points(0, 40)
    tracks = make_tracks(np.random.default_rng(0), CAMS, pts, 1, GAUSS)
    est = estimate_tracks(CAMS, GAUSS, tracks.flat[:, None], INDEPENDENT)
    assert all(e.usable for e in est)
    assert _errors(est, pts).max() < 1e-6


def test_error_falls_as_one_over_sqrt_n() -> None:
    pts = _points(1, 250)
    rng = np.random.default_rng(1)
    rmse = {}
    for n in (2, 32):
        est = estimate_tracks(CAMS, GAUSS, make_tracks(rng, CAMS, pts, n, GAUSS).pixels, INDEPENDENT)
        rmse[n] = np.sqrt(np.mean(_errors(est, pts) ** 2))
    assert rmse[2] / rmse[32] == pytest.approx(4.0, rel=0.25)


def test_box_covers_the_truth_at_its_nominal_rate_for_independent_frames() -> None:
    pts = _points(2, 400)
    rng = np.random.default_rng(2)
    est = estimate_tracks(CAMS, GAUSS, make_tracks(rng, CAMS, pts, 8, GAUSS).pixels, INDEPENDENT)
    nominal = _nominal_box_coverage(est, rng)
    assert 0.98 < nominal < 1.0
    got = _coverage(est, pts)
    assert abs(got - nominal) < 3 * np.sqrt(nominal * (1 - nominal) / len(pts)) + 0.005


def test_correlated_frames_need_the_correction() -> None:
    pts = _points(3, 400)
    tracks = make_tracks(np.random.default_rng(3), CAMS, pts, 16, GAUSS, rho=0.6)
    off = _coverage(estimate_tracks(CAMS, GAUSS, tracks.pixels, INDEPENDENT), pts)
    on_est = estimate_tracks(CAMS, GAUSS, tracks.pixels, ContinuousConfig(correct_correlation=True))
    on = _coverage(on_est, pts)
    assert off < 0.9  # multiplying correlated likelihoods as if independent: the box lies
    assert on >= 0.96
    # and the correction leaves independent data (nearly) alone
    indep = make_tracks(np.random.default_rng(4), CAMS, pts, 16, GAUSS)
    a = estimate_tracks(CAMS, GAUSS, indep.pixels, INDEPENDENT)
    b = estimate_tracks(CAMS, GAUSS, indep.pixels, ContinuousConfig(correct_correlation=True))
    widths = [(y.box_max - y.box_min) / (x.box_max - x.box_min) for x, y in zip(a, b)]
    assert np.median(widths) == pytest.approx(1.0, abs=0.1)


def test_mixture_survives_gross_outliers_where_the_gaussian_breaks() -> None:
    pts = _points(5, 200)
    tracks = make_tracks(np.random.default_rng(5), CAMS, pts, 16, GAUSS, outlier_fraction=0.05)
    mixture = [DistortionModel.isotropic(5.0, kind='mixture')] * 2
    e_gauss = np.median(_errors(estimate_tracks(CAMS, GAUSS, tracks.pixels, INDEPENDENT), pts))
    e_mix = np.median(_errors(estimate_tracks(CAMS, mixture, tracks.pixels, INDEPENDENT), pts))
    clean = make_tracks(np.random.default_rng(5), CAMS, pts, 16, GAUSS)
    e_clean = np.median(_errors(estimate_tracks(CAMS, GAUSS, clean.pixels, INDEPENDENT), pts))
    assert e_mix < 0.6 * e_gauss
    assert e_mix < 1.3 * e_clean


def test_profile_box_is_the_true_extent_of_psi() -> None:
    """Brute force: S on a fine grid around one estimate; the profile box must bound its sub-level set."""
    pts = _points(6, 1)
    pixels = make_tracks(np.random.default_rng(6), CAMS, pts, 1, GAUSS).pixels
    (est,) = estimate_tracks(CAMS, GAUSS, pixels, ContinuousConfig(correct_correlation=False, box='profile'))
    (quad,) = estimate_tracks(CAMS, GAUSS, pixels, INDEPENDENT)
    lo, hi = quad.box_min - 0.3 * (quad.box_max - quad.box_min), quad.box_max + 0.3 * (quad.box_max - quad.box_min)
    axes = [np.linspace(lo[k], hi[k], 61) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing='ij'), axis=-1).reshape(-1, 3)
    stats = QuadraticStats.from_pixels(np.repeat(pixels, len(grid), axis=0), np.stack([m.precision for m in GAUSS]))
    flat, _, vis = project_views(CAMS, grid, jacobian=False)
    s = stats.cost(np.where(vis[..., None], flat, 0.0))
    inside = grid[vis.all(axis=1) & (s - s.min() < uncertainty_threshold(0.01))]
    step = (hi - lo) / 60
    np.testing.assert_array_less(est.box_min, inside.min(axis=0) + step)
    np.testing.assert_array_less(inside.max(axis=0) - step, est.box_max)
    np.testing.assert_array_less(inside.min(axis=0) - 2 * step, est.box_min)
    np.testing.assert_array_less(est.box_max, inside.max(axis=0) + 2 * step)


def test_profile_and_quadratic_boxes_agree_for_long_tracks() -> None:
    pts = _points(7, 20)
    pixels = make_tracks(np.random.default_rng(7), CAMS, pts, 64, GAUSS).pixels
    a = estimate_tracks(CAMS, GAUSS, pixels, INDEPENDENT)
    b = estimate_tracks(CAMS, GAUSS, pixels, ContinuousConfig(correct_correlation=False, box='profile'))
    diff = max(np.abs(x.box_min - y.box_min).max() + np.abs(x.box_max - y.box_max).max() for x, y in zip(a, b))
    assert diff < 0.004


def test_degenerate_input_is_flagged_not_crashed() -> None:
    pts = _points(8, 4)
    pixels = make_tracks(np.random.default_rng(8), CAMS, pts, 3, GAUSS).pixels.copy()
    pixels[0, :, 1] = np.nan            # one view only
    pixels[1] = np.nan                  # no frames at all
    pixels[2, 1, 0] = np.nan            # a missing measurement: fine, but flagged
    pixels[3, :, 0, 0] += 400.0         # left and right rays that meet nowhere above the water
    est = estimate_tracks(CAMS, GAUSS, pixels, INDEPENDENT)
    assert est[0].status & EstimateStatus.TOO_FEW_VIEWS and not est[0].usable and np.isnan(est[0].point).all()
    assert est[1].status & EstimateStatus.NO_FRAMES and not est[1].usable
    assert est[2].status == EstimateStatus.NAN_INPUT and est[2].usable and est[2].n_frames == 2
    assert not est[3].usable or est[3].point[2] > CAMS[0].interface.offset


def test_shapes_and_config_are_validated() -> None:
    with pytest.raises(ValueError, match='shape'):
        estimate_tracks(CAMS, GAUSS, np.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match='box'):
        ContinuousConfig(box='sphere')
    with pytest.raises(ValueError, match='tau'):
        ContinuousConfig(tau=0.0)


def test_pixels_outside_snells_window_are_flagged() -> None:
    """A camera tilted 35 degrees sees the water's underside (total internal reflection) in part of its
    image: no airborne point projects there, so a track measured there cannot give a usable point."""
    tilted = [pool_rig(tilt_deg=35.0)[0], CAMS[1]]
    grid = np.stack(np.meshgrid(np.linspace(0, 639, 33), np.linspace(0, 479, 25)), axis=-1).reshape(-1, 2)
    dark = grid[~tilted[0].backproject(grid).valid]
    assert len(dark) > 0
    good = random_points(np.random.default_rng(9), tilted, 1, heights=(0.5, 1.0))
    pixels = make_tracks(np.random.default_rng(9), tilted, good, 3, GAUSS).pixels.copy()
    pixels[0, :, 0] = dark[0]  # the left view 'tracks' a pixel no light from the air reaches
    (est,) = estimate_tracks(tilted, GAUSS, pixels, INDEPENDENT)
    assert not est.usable and est.status & (EstimateStatus.NOT_VISIBLE | EstimateStatus.TOO_FEW_VIEWS
                                            | EstimateStatus.NOT_CONVERGED)


def test_mixture_statistics_equal_the_weighted_quadratic_form() -> None:
    # from_mixture sums through the scalar core weight; from_pixels takes the full IRLS precisions
    rng = np.random.default_rng(5)
    models = [DistortionModel(covariance=np.array([[9.0, 2.0], [2.0, 5.0]]), kind='mixture'),
              DistortionModel.isotropic(3.0, kind='mixture', alpha=0.9)]
    px = rng.normal(300.0, 40.0, (7, 11, 2, 2))
    px[0, 3, 1] = np.nan
    px[2, :, 0] = np.nan
    flat = rng.normal(300.0, 40.0, (7, 1, 2, 2))
    resid = np.nan_to_num(flat - px)
    g = np.stack([m.core_responsibility(resid[:, :, i]) for i, m in enumerate(models)], axis=2)
    w = np.stack([m.irls_precision(resid[:, :, i]) for i, m in enumerate(models)], axis=2)
    want = QuadraticStats.from_pixels(px, w)
    got = QuadraticStats.from_mixture(px, g, np.stack([m.precision for m in models]),
                                      np.stack([m.tail_precision for m in models]))
    for name in ('A', 'b', 'c', 'n'):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-12, atol=1e-9)

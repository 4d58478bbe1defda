"""The refractive epipolar gate against synthetic truth on the pool rig (flat projections + Gaussian Sigma_x)."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation.synthetic_tracks import pool_rig, random_points
from wavy_triangulation.vision.refractive_gate import GateParams, GateReason, refractive_gate

CAMS = pool_rig()
COV = np.array([np.diag([2.8 ** 2, 2.1 ** 2]), np.diag([2.5 ** 2, 2.3 ** 2])])


def _flat(points: np.ndarray) -> np.ndarray:
    return np.stack([cam.project(points).pixels for cam in CAMS], axis=1)  # (M, V, 2)


def _distort(rng: np.random.Generator, px: np.ndarray) -> np.ndarray:
    chol = np.linalg.cholesky(COV)
    return px + np.einsum('vij,mvj->mvi', chol, rng.standard_normal(px.shape))


def test_correct_pairs_pass_at_the_nominal_rate() -> None:
    rng = np.random.default_rng(1)
    pts = random_points(rng, CAMS, 2000, heights=(0.8, 2.0))
    params = GateParams(COV, quantile=0.999, min_height=0.5, max_height=3.0)
    assert params.dof == 1 and params.threshold == pytest.approx(10.83, abs=0.01)
    res = refractive_gate(CAMS, _distort(rng, _flat(pts)), params)
    assert res.accepted.mean() >= 0.99, f'pass rate {res.accepted.mean():.4f}'
    ok = res.accepted
    assert np.median(np.linalg.norm(res.points[ok] - pts[ok], axis=1)) < 0.1
    # S at the ML point of a stereo pair is chi-square with one degree of freedom
    assert np.mean(res.chi2) == pytest.approx(1.0, abs=0.15)


def test_pairs_of_different_points_fail() -> None:
    rng = np.random.default_rng(2)
    pts = random_points(rng, CAMS, 500, heights=(1.0, 1.8), margin_px=120.0)
    # the second point is 10-30 cm away across the epipolar plane (a shift along the
    # baseline or in depth alone would be a different but consistent point)
    other = pts + np.column_stack([rng.uniform(-0.1, 0.1, len(pts)),
                                   rng.choice([-1.0, 1.0], len(pts)) * rng.uniform(0.1, 0.3, len(pts)),
                                   rng.uniform(-0.1, 0.1, len(pts))])
    px = np.stack([CAMS[0].project(pts).pixels, CAMS[1].project(other).pixels], axis=1)
    res = refractive_gate(CAMS, _distort(rng, px), GateParams(COV, min_height=0.5, max_height=3.0))
    assert res.accepted.mean() < 0.01, f'{res.accepted.mean():.3f} of wrong pairs accepted'
    assert res.count(GateReason.CHI2) > 0.95 * len(pts)


def test_points_outside_the_height_range_fail() -> None:
    rng = np.random.default_rng(3)
    pts = random_points(rng, CAMS, 300, heights=(2.5, 4.0))
    res = refractive_gate(CAMS, _flat(pts), GateParams(COV, min_height=0.5, max_height=2.0))
    assert not res.accepted.any()
    assert res.count(GateReason.OUT_OF_RANGE) == len(pts)
    near = np.column_stack([rng.uniform(-0.05, 0.05, 300), rng.uniform(-0.05, 0.05, 300), rng.uniform(0.3, 0.45, 300)])
    assert np.isfinite(_flat(near)).all()
    res = refractive_gate(CAMS, _flat(near), GateParams(COV, min_height=0.5, max_height=2.0))
    assert not res.accepted.any() and res.count(GateReason.OUT_OF_RANGE) == len(near)


def test_nan_divergent_and_below_surface_are_rejected_not_raised() -> None:
    pts = random_points(np.random.default_rng(4), CAMS, 4, heights=(1.0, 1.5))
    px = _flat(pts)
    px[0, 0, 0] = np.nan
    px[1, 1] = px[1, 0] + [200.0, 0.0]  # right pixel far to the right: rays diverge (behind the rig)
    px[2, 1, 1] = np.inf
    res = refractive_gate(CAMS, px, GateParams(COV))
    assert res.accepted.tolist() == [False, False, False, True]
    assert res.reason[0] & GateReason.NAN_INPUT and res.reason[2] & GateReason.NAN_INPUT
    assert res.reason[1] != 0 and np.isinf(res.chi2[0]) and np.isnan(res.points[0]).all()
    empty = refractive_gate(CAMS, np.zeros((0, 2, 2)), GateParams(COV))
    assert empty.points.shape == (0, 3) and empty.accepted.shape == (0,)
    with pytest.raises(ValueError, match='pixels'):
        refractive_gate(CAMS, np.zeros((3, 2)), GateParams(COV))


def test_shortcuts_decide_as_the_full_maximum_likelihood_solve() -> None:
    # the closed-form pass, the Gauss-Newton hopeless test and the diverging-ray test against
    # a full LM solve of every match (the definition of the gate)
    from wavy_triangulation.estimation import DistortionModel
    from wavy_triangulation.estimation.continuous_ml import ContinuousConfig, solve

    rng = np.random.default_rng(7)
    pts = random_points(rng, CAMS, 600, heights=(0.8, 2.5), margin_px=120.0)
    other = pts + rng.normal(0.0, 1.0, (len(pts), 3)) * rng.choice([0.0, 0.01, 0.03, 0.1, 0.3], (len(pts), 1))
    px = _distort(rng, np.stack([CAMS[0].project(pts).pixels, CAMS[1].project(other).pixels], axis=1))
    px[:40, 1] = px[:40, 0] + rng.uniform(100.0, 300.0, (40, 1)) * [1.0, 0.0]  # diverging rays
    params = GateParams(COV, min_height=0.5, max_height=3.0)
    res = refractive_gate(CAMS, px, params)
    with np.errstate(all='ignore'):
        sol, _ = solve(CAMS, [DistortionModel(covariance=c) for c in COV], px[:, None],
                       ContinuousConfig(max_iterations=60, correct_correlation=False))
    z = sol.points[:, 2]
    full = sol.converged & sol.visible.all(axis=1) & (sol.cost <= params.threshold) & (z >= 0.5) & (z <= 3.0)
    assert 0.2 < full.mean() < 0.9  # a real mix of passing and failing matches
    assert (res.accepted == full).mean() >= 0.995, np.flatnonzero(res.accepted != full)
    assert not res.accepted[:40].any() and res.count(GateReason.BELOW_SURFACE) >= 40
    ok = res.accepted & full
    np.testing.assert_allclose(res.chi2[ok], sol.cost[ok], atol=0.05)


@pytest.mark.parametrize('kwargs, field', [
    ({'covariances': np.eye(2)}, 'covariances'),
    ({'covariances': np.array([np.eye(2), -np.eye(2)])}, 'covariances'),
    ({'quantile': 1.0}, 'quantile'), ({'chi2_threshold': -1.0}, 'chi2_threshold'),
    ({'min_height': np.nan}, 'min_height'), ({'min_height': 3.0, 'max_height': 2.0}, 'max_height'),
    ({'max_iterations': 0}, 'max_iterations'), ({'hopeless_factor': 0.5}, 'hopeless_factor'),
])
def test_bad_params_name_the_field(kwargs: dict, field: str) -> None:
    args = {'covariances': COV, **kwargs}
    with pytest.raises(ValueError, match=field):
        GateParams(**args)

"""Standard errors of refined calibration parameters against independent truths: the closed-form
covariance of linear least squares, and the spread of the §5 refinement over repeated noise."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.calibration.errors import CalibrationError
from wavy_triangulation.calibration.refine import BoardPose, refine_housing
from wavy_triangulation.calibration.uncertainty import parameter_covariance, port_uncertainty

from .test_layers import LENS, housing_of, simulate_view


def test_linear_least_squares_covariance_is_the_closed_form():
    rng = np.random.default_rng(0)
    x = np.column_stack([np.ones(200), rng.uniform(-1, 1, 200), rng.normal(size=200) * 5.0])
    y = x @ [1.0, -2.0, 0.5] + rng.normal(0.0, 0.3, 200)
    beta = np.linalg.lstsq(x, y, rcond=None)[0]
    r = x @ beta - y
    s2 = r @ r / (200 - 3)
    np.testing.assert_allclose(parameter_covariance(x, r), s2 * np.linalg.inv(x.T @ x), rtol=1e-10)
    np.testing.assert_allclose(parameter_covariance(x, r, sigma_px=2.0), 4.0 * np.linalg.inv(x.T @ x), rtol=1e-10)


def test_an_unobserved_direction_has_infinite_variance_not_zero():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(50, 1))
    x = np.column_stack([a, 2.0 * a, rng.normal(size=50), np.zeros(50)])  # col 1 = 2 col 0; col 3 idle
    cov = parameter_covariance(x, rng.normal(size=50))
    d = np.diag(cov)
    assert np.isinf(d[[0, 1, 3]]).all() and np.isfinite(d[2]) and d[2] > 0


def test_guards():
    with pytest.raises(ValueError, match='residuals'):
        parameter_covariance(np.ones((5, 2)), np.ones(4))
    with pytest.raises(CalibrationError, match='not estimable'):
        parameter_covariance(np.ones((2, 2)), np.ones(2))


def test_port_uncertainty_maps_log_thickness_and_index():
    cov = np.diag([1e-6, 4e-6, 0.01, 0.04])  # axis (2), log d_0, log(mu - 1)
    u = port_uncertainty(cov, distances=np.array([0.005, 0.008]), free=np.array([True, False]), axis=True,
                         outer_index=1.333)
    assert u.axis_deg == pytest.approx(np.degrees(np.sqrt(5e-6)))
    assert u.distances_rel[0] == pytest.approx(0.1) and np.isnan(u.distances_rel[1])
    assert u.distances_m[0] == pytest.approx(0.0005)
    assert u.outer_index == pytest.approx(0.333 * 0.2)
    assert u.undetermined_layers(0.05) == [0] and u.undetermined_layers(0.2) == []


def test_refinement_standard_errors_match_the_spread_over_repeated_noise():
    # Case 1 (air | water, d_0 = 3 cm); 40 noise draws at 0.5 px: the predicted standard
    # error of d_0 and of the axis is the observed spread of the estimates
    h = housing_of(1)
    sims = [simulate_view(h, r, t, n=50, seed=i) for i, (r, t) in
            enumerate([([0.2, -0.3, 0.1], [0.05, -0.03, 0.45]), ([-0.3, 0.1, -0.2], [-0.04, 0.02, 0.35])])]
    rng = np.random.default_rng(7)
    d0, axes, predicted = [], [], []
    for _ in range(40):
        pixels = [v.pixels + rng.normal(0.0, 0.5, v.pixels.shape) for v in sims]
        res = refine_housing(pixels, [v.points for v in sims], lens=LENS, housing=h,
                             poses=[BoardPose(v.rotation, v.translation) for v in sims])
        d0.append(res.housing.distances[0])
        axes.append(res.housing.normal)
        predicted.append((res.uncertainty.distances_m[0], res.uncertainty.axis_deg))
    pred_d, pred_axis = np.median(predicted, axis=0)
    spread_d = np.std(d0)
    dev = np.degrees(np.arccos(np.clip(np.array(axes) @ np.mean(axes, axis=0) / np.linalg.norm(np.mean(axes, 0)),
                                       -1, 1)))
    spread_axis = np.sqrt(np.mean(dev ** 2))
    # 40 draws: the sample spread is within about +-25 % of the truth at 2 sigma
    assert 0.7 < spread_d / pred_d < 1.4, (spread_d, pred_d)
    assert 0.7 < spread_axis / pred_axis < 1.4, (spread_axis, pred_axis)


def _views(housing, lens, poses, noise, seed):
    sims = [simulate_view(housing, r, t, n=60, seed=i, lens=lens) for i, (r, t) in enumerate(poses)]
    rng = np.random.default_rng(seed)
    return sims, [v.pixels + rng.normal(0.0, noise, v.pixels.shape) for v in sims]


def test_a_thickness_the_views_do_not_determine_stays_near_its_nominal_and_says_so():
    # a 5 mm air gap + 8 mm glass seen through a narrow (+-9 deg) lens from ~0.9 m: only a
    # combination of air gap and board distance is seen (Agrawal §7). Started and centred at a
    # nominal 4 mm, the estimate stays in the physical range, flagged as undetermined.
    from wavy_triangulation.geometry import FlatPortHousing, LensModel

    narrow = LensModel.pinhole(fx=2000.0, fy=2000.0, cx=320.0, cy=240.0, width=640, height=480)
    truth = FlatPortHousing(normal=np.array([0.0, 0.0, 1.0]), distances=(0.005, 0.008), indices=(1.0, 1.49, 1.333))
    poses = [([0.2, -0.1, 0.0], [0.0, 0.0, 0.9]), ([-0.2, 0.15, 0.3], [0.02, -0.01, 0.85])]
    start = FlatPortHousing(normal=truth.normal, distances=(0.004, 0.008), indices=truth.indices)
    for seed in range(4):
        sims, pixels = _views(truth, narrow, poses, 0.05, seed)
        kw = dict(lens=narrow, housing=start, poses=[BoardPose(v.rotation, v.translation) for v in sims],
                  fixed_layers=(1,))
        held = refine_housing(pixels, [v.points for v in sims], prior_distances=(0.004, 0.008), **kw)
        free = refine_housing(pixels, [v.points for v in sims], **kw)
        assert held.uncertainty.undetermined_layers() == [0] and held.uncertainty.distances_rel[0] > 0.5
        assert free.uncertainty.undetermined_layers() == [0]
        # the unregularised one wanders along the valley (measured 0.3-15 mm), the prior holds it
        # within its own spread (a factor e) of the nominal; both fit the corners to the noise
        off_held, off_free = (abs(np.log(r.housing.distances[0] / 0.004)) for r in (held, free))
        assert off_held < 1.0 and off_held <= off_free, (seed, held.housing.distances, free.housing.distances)
        assert np.all(held.rms_px < 0.1) and np.all(free.rms_px < 0.1)


def test_the_prior_leaves_a_determined_thickness_where_the_views_put_it():
    # Case 1, 3 cm air gap, close views over a wide field: the data determine d_0 to ~1 %; a
    # prior 20 % off moves it by well under a tenth of its standard error
    h = housing_of(1)
    poses = [([0.2, -0.3, 0.1], [0.05, -0.03, 0.45]), ([-0.3, 0.1, -0.2], [-0.04, 0.02, 0.35])]
    sims, pixels = _views(h, LENS, poses, 0.3, 4)
    kw = dict(lens=LENS, housing=h, poses=[BoardPose(v.rotation, v.translation) for v in sims])
    free = refine_housing(pixels, [v.points for v in sims], **kw)
    held = refine_housing(pixels, [v.points for v in sims], prior_distances=(0.8 * h.distances[0],), **kw)
    sd = free.uncertainty.distances_m[0]
    assert sd < 0.05 * h.distances[0]
    assert abs(held.housing.distances[0] - free.housing.distances[0]) < 0.1 * sd

"""§4 layer thicknesses and axial translation (Agrawal et al. 2012) on simulated boards.

Truth is independent of the solver: camera rays of random pixels are traced out
through the housing (``FlatPortHousing.backproject``) to a board plane of known pose.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wavy_triangulation.calibration.layers import LayerError, choose_rotation, solve_layers
from wavy_triangulation.geometry import FlatPortHousing, LensModel
from wavy_triangulation.errors import InputError

LENS = LensModel.pinhole(fx=500.0, fy=500.0, cx=640.0, cy=480.0, width=1280, height=960)
AXIS = np.array([0.06, -0.04, 1.0]) / np.linalg.norm([0.06, -0.04, 1.0])
CASES = {
    1: ((0.05,), (1.0, 1.333)),
    2: ((0.05, 0.03), (1.0, 1.49, 1.0)),
    3: ((0.05, 0.03), (1.0, 1.49, 1.333)),
}


@dataclass
class View:
    pixels: np.ndarray   # (K, 2)
    rays: np.ndarray     # (K, 3)
    points: np.ndarray   # (K, 3) board frame, z = 0
    rotation: np.ndarray  # (3, 3) board -> camera
    translation: np.ndarray  # (3,)


def housing_of(case: int, axis: np.ndarray = AXIS) -> FlatPortHousing:
    dists, mu = CASES[case]
    return FlatPortHousing(normal=axis, distances=dists, indices=mu)


def simulate_view(housing: FlatPortHousing, rotvec, translation, *, n: int = 80, seed: int = 0,
                  lens: LensModel = LENS) -> View:
    """Random pixels -> camera rays -> through the port -> board plane of the given pose."""
    rng = np.random.default_rng(seed)
    R = Rotation.from_rotvec(rotvec).as_matrix()
    t = np.asarray(translation, float)
    pix = rng.uniform([40.0, 40.0], [lens.width - 40.0, lens.height - 40.0], size=(n, 2))
    rays = lens.pixel_to_ray(pix)
    o, d, valid = housing.backproject(rays)
    assert valid.all()
    nb = R[:, 2]
    lam = ((t - o) @ nb) / (d @ nb)
    X = o + lam[:, None] * d
    P = (X - t) @ R  # R^T (X - t)
    assert np.allclose(P[:, 2], 0.0, atol=1e-12)
    return View(pix, rays, P, R, t)


def split(t: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, float]:
    alpha = float(t @ axis)
    return t - alpha * axis, alpha


def flip_about_axis(axis: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.pi * axis).as_matrix()


VIEW_POSE = ([0.2, -0.3, 0.1], [0.05, -0.03, 0.45])


@pytest.mark.parametrize('case', [1, 2, 3])
def test_exact_data_recovers_thicknesses_and_alpha(case):
    h = housing_of(case)
    view = simulate_view(h, *VIEW_POSE, seed=case)
    t_perp, alpha = split(view.translation, AXIS)
    sol = solve_layers(view.rays, view.points, axis=AXIS, rotation=view.rotation, t_perp=t_perp,
                       indices=h.indices)
    truth = np.array(h.distances)
    if case == 2:  # mu_2 = mu_0: d_0 is unobservable (eq. 11)
        assert sol.observable.tolist() == [False, True]
        assert np.isnan(sol.distances[0])
        assert abs(sol.distances[1] - truth[1]) < 1e-8
    else:
        assert sol.observable.all()
        np.testing.assert_allclose(sol.distances, truth, atol=1e-8)
    assert abs(sol.alpha - alpha) < 1e-8
    np.testing.assert_allclose(sol.translation, view.translation, atol=1e-8)
    assert sol.rms_residual < 1e-10 and sol.feasible


def test_several_views_share_the_thicknesses():
    h = housing_of(3)
    views = [simulate_view(h, [0.2, -0.3, 0.1], [0.05, -0.03, 0.45], seed=1),
             simulate_view(h, [-0.3, 0.1, -0.2], [-0.04, 0.02, 0.35], seed=2)]
    splits = [split(v.translation, AXIS) for v in views]
    sol = solve_layers([v.rays for v in views], [v.points for v in views], axis=AXIS,
                       rotation=[v.rotation for v in views], t_perp=[s[0] for s in splits], indices=h.indices)
    np.testing.assert_allclose(sol.distances, h.distances, atol=1e-8)
    np.testing.assert_allclose(sol.alphas, [s[1] for s in splits], atol=1e-8)


@pytest.mark.parametrize('case', [1, 3])
def test_wrong_rotation_candidate_is_infeasible_and_choose_rotation_finds_the_true_one(case):
    h = housing_of(case)
    view = simulate_view(h, *VIEW_POSE, seed=7)
    t_perp, _ = split(view.translation, AXIS)
    flip = flip_about_axis(AXIS)
    # The E = [A]x R sign ambiguity: (R, t_perp) and (R_A(pi) R, -t_perp) satisfy the same
    # coplanarity constraints (eq. 6); a reflection (det -1) is the planar-board ambiguity.
    mirror = view.rotation @ np.diag([1.0, 1.0, -1.0])
    candidates = [(flip @ view.rotation, -t_perp), (mirror, t_perp), (view.rotation, t_perp)]
    wrong = solve_layers(view.rays, view.points, axis=AXIS, rotation=flip @ view.rotation, t_perp=-t_perp,
                         indices=h.indices, check=False)
    assert not wrong.feasible and wrong.rms_residual > 1e-3
    # Case 1: the board lands behind the camera (alpha < 0); Case 3: metres-thick layers beyond the board.
    with pytest.raises(LayerError, match='wrong rotation candidate'):
        solve_layers(view.rays, view.points, axis=AXIS, rotation=flip @ view.rotation, t_perp=-t_perp,
                     indices=h.indices)
    choice = choose_rotation(candidates, view.rays, view.points, axis=AXIS, indices=h.indices)
    assert choice.index == 2
    assert choice.solutions[1] is None
    np.testing.assert_allclose(choice.solution.distances, h.distances, atol=1e-8)


def test_noisy_rays_give_close_thicknesses():
    h = housing_of(3)
    view = simulate_view(h, *VIEW_POSE, n=200, seed=3)
    rng = np.random.default_rng(11)
    rays = LENS.pixel_to_ray(view.pixels + rng.normal(0.0, 0.3, view.pixels.shape))
    t_perp, alpha = split(view.translation, AXIS)
    sol = solve_layers(rays, view.points, axis=AXIS, rotation=view.rotation, t_perp=t_perp, indices=h.indices)
    assert abs(sol.alpha - alpha) < 0.02
    np.testing.assert_allclose(sol.distances, h.distances, rtol=0.5)


def test_input_guards():
    h = housing_of(1)
    view = simulate_view(h, *VIEW_POSE, n=10)
    t_perp, _ = split(view.translation, AXIS)
    kw = dict(axis=AXIS, rotation=view.rotation, t_perp=t_perp, indices=h.indices)
    bad = view.rays.copy()
    bad[3, 0] = np.nan
    with pytest.raises(LayerError, match='NaN'):
        solve_layers(bad, view.points, **kw)
    with pytest.raises(LayerError, match='too few points'):
        solve_layers(view.rays[:2], view.points[:2], **kw)
    with pytest.raises(LayerError, match='shape'):
        solve_layers(view.rays, view.points[:5], **kw)
    with pytest.raises(LayerError, match='point away'):
        solve_layers(view.rays, view.points, **{**kw, 'axis': -AXIS})
    with pytest.raises(LayerError, match='proper rotation'):
        solve_layers(view.rays, view.points, **{**kw, 'rotation': -view.rotation})
    assert issubclass(LayerError, InputError)


@pytest.mark.parametrize('case', [1, 2, 3])
def test_choose_rotation_among_the_axis_step_candidates(case):
    """axis_planar's four candidates (two mirror poses, each with its twisted pair) and
    decompose's four (both axis signs): only the true pose has positive thicknesses."""
    from wavy_triangulation.calibration import axis_planar, decompose
    h = housing_of(case)
    view = simulate_view(h, *VIEW_POSE, seed=20 + case)
    est = axis_planar(view.rays, view.points[:, :2])
    assert len(est.candidates) == 4
    choice = choose_rotation(est.candidates, view.rays, view.points, indices=h.indices)
    np.testing.assert_allclose(choice.rotation, view.rotation, atol=1e-6)
    np.testing.assert_allclose(choice.solution.translation, view.translation, atol=1e-6)
    assert sum(s is not None and s.feasible for s in choice.solutions) == 1
    both_signs = decompose(est.essential, np.cross(est.axis, est.t_perp))
    choice = choose_rotation(both_signs, view.rays, view.points, indices=h.indices)
    assert sum(s is None for s in choice.solutions) == 2  # the axis pointing back at the camera
    np.testing.assert_allclose(choice.rotation, view.rotation, atol=1e-6)

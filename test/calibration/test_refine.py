"""§5 non-linear refinement (Agrawal et al. 2012) of housing and board poses on simulated boards.

Pixels come from ``FlatPortHousing.backproject`` (see ``test_layers.simulate_view``); the
refinement projects with the analytical forward projection, so the two are independent.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wavy_triangulation.calibration.refine import BoardPose, RefineError, project_board, refine_housing
from wavy_triangulation.geometry import FlatPortHousing
from wavy_triangulation.errors import InputError

from .test_layers import AXIS, LENS, housing_of, simulate_view

POSES = [([0.2, -0.3, 0.1], [0.05, -0.03, 0.45]), ([-0.3, 0.1, -0.2], [-0.04, 0.02, 0.35]),
         ([0.1, 0.35, 0.0], [0.0, 0.05, 0.55])]
NOISE_PX = 0.3


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


def _setup(case: int, *, n: int, views: int, noise: float, seed: int = 5):
    h = housing_of(case)
    sims = [simulate_view(h, r, t, n=n, seed=i) for i, (r, t) in enumerate(POSES[:views])]
    rng = np.random.default_rng(seed)
    pixels = [v.pixels + rng.normal(0.0, noise, v.pixels.shape) for v in sims]
    tilt = Rotation.from_rotvec(np.radians(2.0) * np.array([1.0, 0.0, 0.0])).apply(AXIS)  # 2 deg off
    dists = np.array(h.distances) * np.array([1.2, 0.8])[:h.num_layers]  # 20 % off
    start = FlatPortHousing(normal=tilt, distances=tuple(dists), indices=h.indices)
    poses = [BoardPose(Rotation.from_rotvec(np.radians(1.0) * rng.normal(size=3)).as_matrix() @ v.rotation,
                       v.translation + rng.normal(0.0, 0.01, 3)) for v in sims]
    assert _angle_deg(start.normal, AXIS) > 1.9
    return h, sims, pixels, start, poses


def _cost(housing, poses, pixels, sims) -> float:
    return sum(0.5 * float(np.sum((project_board(housing, LENS, p, v.points)[0] - u) ** 2))
               for p, u, v in zip(poses, pixels, sims))


def test_case1_converges_from_a_perturbed_start_to_the_noise_level():
    h, sims, pixels, start, poses = _setup(1, n=60, views=3, noise=NOISE_PX)
    res = refine_housing(pixels, [v.points for v in sims], lens=LENS, housing=start, poses=poses)
    assert res.success and res.n_invalid == 0
    assert _angle_deg(res.housing.normal, AXIS) < 0.5        # measured 0.09 deg
    assert abs(res.housing.distances[0] / h.distances[0] - 1.0) < 0.05  # measured 0.55 %
    # J is the RMS of the 2-D pixel error: sqrt(2) * sigma for isotropic noise (minus the fitted dof)
    expected = NOISE_PX * np.sqrt(2.0)
    assert np.all((res.rms_px > 0.75 * expected) & (res.rms_px < 1.25 * expected)), res.rms_px
    for p, v in zip(res.poses, sims):
        assert np.linalg.norm(p.translation - v.translation) < 0.003
        assert np.degrees(Rotation.from_matrix(p.rotation @ v.rotation.T).magnitude()) < 0.3


def test_case3_exact_data_converges_to_the_truth():
    h, sims, pixels, start, poses = _setup(3, n=40, views=2, noise=0.0)
    res = refine_housing(pixels, [v.points for v in sims], lens=LENS, housing=start, poses=poses)
    assert _angle_deg(res.housing.normal, AXIS) < 1e-6
    np.testing.assert_allclose(res.housing.distances, h.distances, rtol=1e-6)
    assert np.all(res.rms_px < 1e-6) and res.cost < 1e-10
    for p, v in zip(res.poses, sims):
        np.testing.assert_allclose(p.translation, v.translation, atol=1e-8)


def test_case3_noisy_glass_thickness_is_weakly_observable_but_the_fit_is_optimal():
    h, sims, pixels, start, poses = _setup(3, n=60, views=3, noise=NOISE_PX)
    res = refine_housing(pixels, [v.points for v in sims], lens=LENS, housing=start, poses=poses)
    assert _angle_deg(res.housing.normal, AXIS) < 0.5        # measured 0.10 deg
    assert abs(res.housing.distances[0] / h.distances[0] - 1.0) < 0.05  # d_0: measured 1.2 %
    # The glass (mu 1.49 next to water 1.333) is nearly a Case-1 port (§7): at 0.3 px its
    # thickness drifts (measured 0.040 m for 0.030) while the cost is below the truth's.
    true_poses = [BoardPose(v.rotation, v.translation) for v in sims]
    assert res.cost <= _cost(h, true_poses, pixels, sims)
    assert np.all(res.rms_px < 1.25 * NOISE_PX * np.sqrt(2.0))


def test_case2_keeps_the_unobservable_distance_and_refines_the_slab():
    h, sims, pixels, start, poses = _setup(2, n=100, views=3, noise=NOISE_PX)
    res = refine_housing(pixels, [v.points for v in sims], lens=LENS, housing=start, poses=poses)
    assert res.refined_layers.tolist() == [False, True]
    assert res.housing.distances[0] == start.distances[0]
    assert abs(res.housing.distances[1] / h.distances[1] - 1.0) < 0.05   # measured 1.8 %
    assert _angle_deg(res.housing.normal, AXIS) < 0.5                     # measured 0.29 deg


def test_central_approximation_puts_the_board_too_close():
    """A pinhole pose fitted to refracted pixels ignores the port: large t_z error (§5.1, Fig. 3)."""
    h, sims, pixels, start, poses = _setup(1, n=60, views=1, noise=NOISE_PX)
    view = sims[0]
    ok, rvec, tvec = cv2.solvePnP(view.points, pixels[0], LENS.K, np.zeros(5), flags=cv2.SOLVEPNP_ITERATIVE)
    assert ok
    central_t = tvec.ravel()
    proj, _ = cv2.projectPoints(view.points, rvec, tvec, LENS.K, np.zeros(5))
    central_rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - pixels[0]) ** 2, axis=1))))
    res = refine_housing(pixels[0], view.points, lens=LENS, housing=start, poses=poses[0])
    refr_err = float(np.linalg.norm(res.poses[0].translation - view.translation))
    tz_err = central_t[2] - view.translation[2]
    # measured: central t_z 0.304 m for a true 0.45 m (-0.146 m: objects look closer through
    # water), RMS 28.8 px; the refractive model: 0.2 mm and RMS 0.37 px
    assert tz_err < -0.1
    assert refr_err < 0.002 and refr_err < abs(tz_err) / 50
    assert central_rms > 10.0 and central_rms > 20 * res.rms_px[0]


def test_guards():
    h, sims, pixels, start, poses = _setup(1, n=10, views=2, noise=0.0)
    pts = [v.points for v in sims]
    with pytest.raises(RefineError, match='same'):
        refine_housing(pixels, pts[:1], lens=LENS, housing=start, poses=poses)
    bad = [pixels[0].copy(), pixels[1]]
    bad[0][2, 0] = np.nan
    with pytest.raises(RefineError, match='NaN'):
        refine_housing(bad, pts, lens=LENS, housing=start, poses=poses)
    with pytest.raises(RefineError, match='too few points'):
        refine_housing(pixels[0][:3], pts[0][:3], lens=LENS, housing=start, poses=poses[0])
    three = FlatPortHousing(normal=AXIS, distances=(0.05, 0.01, 0.01), indices=(1.0, 1.49, 1.2, 1.333))
    with pytest.raises(RefineError, match='Case 1'):
        refine_housing(pixels, pts, lens=LENS, housing=three, poses=poses)
    behind = BoardPose(poses[0].rotation, poses[0].translation * np.array([1.0, 1.0, -1.0]))
    with pytest.raises(RefineError, match='no board point'):
        refine_housing(pixels[0], pts[0], lens=LENS, housing=start, poses=behind)
    assert issubclass(RefineError, InputError)


@pytest.mark.parametrize('case', [1, 3])
def test_end_to_end_axis_step_layers_and_refinement(case):
    """axis_planar (§6.1) per view -> choose_rotation (§4) -> shared solve_layers -> refine_housing (§5)."""
    from wavy_triangulation.calibration import axis_planar
    from wavy_triangulation.calibration.layers import choose_rotation, solve_layers
    h = housing_of(case)
    sims = [simulate_view(h, r, t, n=60, seed=10 + i) for i, (r, t) in enumerate(POSES)]
    rng = np.random.default_rng(3)
    pixels = [v.pixels + rng.normal(0.0, NOISE_PX, v.pixels.shape) for v in sims]
    rays = [LENS.pixel_to_ray(u) for u in pixels]
    choices = [choose_rotation(axis_planar(r, v.points[:, :2]).candidates, r, v.points, indices=h.indices)
               for r, v in zip(rays, sims)]
    axis = np.mean([c.axis for c in choices], axis=0)
    axis /= np.linalg.norm(axis)
    # t_perp of each view relative to the common axis
    t_perps = [c.t_perp - (c.t_perp @ axis) * axis for c in choices]
    layers = solve_layers(rays, [v.points for v in sims], axis=axis, rotation=[c.rotation for c in choices],
                          t_perp=t_perps, indices=h.indices)
    start = layers.housing(normal=axis, indices=h.indices)
    poses = [BoardPose(c.rotation, t) for c, t in zip(choices, layers.translations)]
    res = refine_housing(pixels, [v.points for v in sims], lens=LENS, housing=start, poses=poses)
    assert _angle_deg(res.housing.normal, AXIS) < 0.5
    assert abs(res.housing.distances[0] / h.distances[0] - 1.0) < 0.05
    assert np.all(res.rms_px < 1.25 * NOISE_PX * np.sqrt(2.0))
    for p, v in zip(res.poses, sims):
        assert np.linalg.norm(p.translation - v.translation) < 0.003


def test_unknown_outer_index_is_refined_with_the_housing():
    h, sims, pixels, start, poses = _setup(1, n=60, views=3, noise=NOISE_PX)
    wrong_mu = FlatPortHousing(normal=start.normal, distances=start.distances, indices=(1.0, 1.25))
    res = refine_housing(pixels, [v.points for v in sims], lens=LENS, housing=wrong_mu, poses=poses,
                         refine_outer_index=True)
    assert abs(res.housing.outer_index / 1.333 - 1.0) < 0.01
    assert abs(res.housing.distances[0] / h.distances[0] - 1.0) < 0.05
    assert np.all(res.rms_px < 1.25 * NOISE_PX * np.sqrt(2.0))
    fixed = refine_housing(pixels, [v.points for v in sims], lens=LENS, housing=wrong_mu, poses=poses)
    assert fixed.housing.outer_index == 1.25 and np.mean(fixed.rms_px) > np.mean(res.rms_px)
    with pytest.raises(RefineError, match='Case 2'):
        refine_housing(pixels, [v.points for v in sims], lens=LENS, housing=housing_of(2), poses=poses,
                       refine_outer_index=True)

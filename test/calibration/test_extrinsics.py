"""Rig extrinsics of two flat-port cameras: §5 linear 16-point method and refractive refinement.

Truth: two housings, a known pose of camera 2 in camera 1 (``X_1 = R X_2 + T``,
0.276 m baseline, ~4.7 deg rotation), points in water 0.5-2 m away, imaged in
both cameras with ``housing_newton.newton_project`` (Gauss-Newton on the
back-projection, independent of the varifocal forward projection the
refinement uses) and a pinhole lens; every pixel's back-projected water ray is
checked to pass through its point.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wavy_triangulation.calibration.errors import CalibrationError
from wavy_triangulation.calibration.extrinsics import (
    DegenerateConfigurationError,
    ExtrinsicsInputError,
    camera_to_virtual_pose,
    ev_matrix,
    ev_unknowns,
    initial_extrinsics,
    linear_extrinsics_16pt,
    linear_extrinsics_plucker,
    pinhole_extrinsics,
    translation_given_rotation,
    varifocal_rays,
    virtual_to_camera_pose,
)
from wavy_triangulation.calibration.extrinsics_refine import calibrate_extrinsics, refine_extrinsics
from wavy_triangulation.geometry.flat_port import FlatPortHousing
from wavy_triangulation.geometry.housing_newton import newton_project
from wavy_triangulation.geometry.lens import LensModel
from wavy_triangulation.errors import InputError

H1 = FlatPortHousing(normal=np.array([0.02, -0.01, 1.0]), distances=(0.005, 0.008), indices=(1.0, 1.49, 1.333))
H2 = FlatPortHousing(normal=np.array([-0.015, 0.02, 1.0]), distances=(0.006, 0.010), indices=(1.0, 1.49, 1.333))
R_TRUE = Rotation.from_rotvec([0.02, -0.08, 0.01]).as_matrix()
T_TRUE = np.array([0.275, 0.01, -0.005])
LENS = LensModel.pinhole(fx=800.0, fy=800.0, cx=640.0, cy=480.0, width=1280, height=960)


def rot_err_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(a.T @ b).magnitude()))


def dir_err_deg(t: np.ndarray, ref: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(t @ ref / np.linalg.norm(t) / np.linalg.norm(ref), -1.0, 1.0))))


def make_scene(n: int, *, R: np.ndarray = R_TRUE, T: np.ndarray = T_TRUE, seed: int = 0,
               half_fov: tuple[float, float] = (0.55, 0.42)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(points in camera 1 (n, 3), pixels_1 (n, 2), pixels_2 (n, 2))``, points seen by both."""
    rng = np.random.default_rng(seed)
    pts: list[np.ndarray] = []
    while len(pts) < n:
        z = rng.uniform(0.5, 2.0)
        p = np.array([rng.uniform(-1, 1) * half_fov[0] * z, rng.uniform(-1, 1) * half_fov[1] * z, z])
        p2 = R.T @ (p - T)
        if abs(p2[0] / p2[2]) < half_fov[0] and abs(p2[1] / p2[2]) < half_fov[1]:
            pts.append(p)
    X1 = np.array(pts)
    rays_1, ok1 = newton_project(H1, X1)
    rays_2, ok2 = newton_project(H2, (X1 - T) @ R)
    assert ok1.all() and ok2.all()
    px1 = LENS.normalized_to_pixel(rays_1[:, :2] / rays_1[:, 2:])
    px2 = LENS.normalized_to_pixel(rays_2[:, :2] / rays_2[:, 2:])
    return X1, px1, px2


@pytest.fixture(scope='module')
def scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return make_scene(80)


def rays(px: np.ndarray) -> np.ndarray:
    return LENS.pixel_to_ray(px)


def board_pairs(X: np.ndarray, step: int = 2) -> list[tuple[int, int, float]]:
    """Known distances between point pairs (what a checkerboard's geometry gives)."""
    return [(i, i + 1, float(np.linalg.norm(X[i] - X[i + 1]))) for i in range(0, len(X) - 1, step)]


# ------------------------------------------------------------------- truth
def test_truth_pixels_backproject_through_their_points(scene):
    X1, px1, px2 = scene
    for housing, px, X in ((H1, px1, X1), (H2, px2, (X1 - T_TRUE) @ R_TRUE)):
        o, d, ok = housing.backproject(rays(px))
        assert ok.all()
        miss = np.linalg.norm(np.cross(X - o, d), axis=1)
        assert miss.max() < 1e-9


def test_ev_of_the_true_pose_annihilates_every_pair(scene):
    """Eq. 21 with the 5x5 E_v: l^T E_v l' = 0; the 3x3 block is [T]x R, r33 never appears."""
    _, px1, px2 = scene
    vr1, vr2 = varifocal_rays(rays(px1), H1), varifocal_rays(rays(px2), H2)
    R_v, T_v = camera_to_virtual_pose(R_TRUE, T_TRUE, H1, H2)
    E_v = ev_matrix(ev_unknowns(R_v, T_v))
    resid = np.einsum('ni,ij,nj->n', vr1.lines, E_v, vr2.lines)
    assert np.abs(resid).max() < 1e-14
    assert np.all(E_v[3:, 3:] == 0.0)
    np.testing.assert_allclose(E_v[4, :3], R_v[0])
    np.testing.assert_allclose(E_v[:3, 4], R_v[:, 0])
    wrong = ev_matrix(ev_unknowns(R_v, T_v * 1.01))
    assert np.abs(np.einsum('ni,ij,nj->n', vr1.lines, wrong, vr2.lines)).max() > 1e-6
    # T from eq. 20 given R is linear and, on exact data, exact (the virtual centres fix its scale)
    np.testing.assert_allclose(translation_given_rotation(vr1, vr2, R_v), T_v, atol=1e-10)
    # and the virtual <-> camera pose maps are inverse
    R_c, T_c = virtual_to_camera_pose(R_v, T_v, H1, H2)
    np.testing.assert_allclose(R_c, R_TRUE, atol=1e-15)
    np.testing.assert_allclose(T_c, T_TRUE, atol=1e-15)


# -------------------------------------------------------------- exact data
@pytest.mark.parametrize('n', [16, 80])
@pytest.mark.parametrize('rotation', ['paper', 'essential'])
def test_linear_16pt_exact_data(scene, n, rotation):
    _, px1, px2 = scene
    R, T = linear_extrinsics_16pt(rays(px1[:n]), rays(px2[:n]), H1, H2, rotation=rotation)
    assert rot_err_deg(R, R_TRUE) < 1e-8 * 180 / np.pi
    assert np.abs(T - T_TRUE).max() < 1e-8


def test_plucker_cross_check_exact_data(scene):
    _, px1, px2 = scene
    R, T = linear_extrinsics_plucker(rays(px1), rays(px2), H1, H2)
    assert rot_err_deg(R, R_TRUE) < 1e-8 * 180 / np.pi
    assert np.abs(T - T_TRUE).max() < 1e-8


def test_pinhole_estimate_is_clearly_worse(scene):
    """The paper's motivation: ignoring the ports biases R and the direction of T even on exact data."""
    _, px1, px2 = scene
    R_p, t_p = pinhole_extrinsics(rays(px1), rays(px2))
    R_r, T_r = linear_extrinsics_16pt(rays(px1), rays(px2), H1, H2)
    assert rot_err_deg(R_p, R_TRUE) > 1.0          # measured 4.8 deg
    assert dir_err_deg(t_p, T_TRUE) > 1.0          # measured 2.5 deg
    assert rot_err_deg(R_r, R_TRUE) < 1e-6
    # and at 0.5 px noise the refractive start is still far better
    rng = np.random.default_rng(5)
    n1, n2 = px1 + rng.normal(0, 0.5, px1.shape), px2 + rng.normal(0, 0.5, px2.shape)
    R_p, t_p = pinhole_extrinsics(rays(n1), rays(n2))
    R_i, T_i = initial_extrinsics(rays(n1), rays(n2), H1, H2)
    assert rot_err_deg(R_i, R_TRUE) < rot_err_deg(R_p, R_TRUE) / 5
    assert dir_err_deg(T_i, T_TRUE) < dir_err_deg(t_p, T_TRUE) / 2


# ------------------------------------------------------------------- noise
def _linear_errors(px1, px2, sigma, rotation, trials=8):
    """Median (rotation, T direction) errors in degrees; the same noise patterns scaled by sigma."""
    rng = np.random.default_rng(7)
    out = []
    for _ in range(trials):
        noise = rng.normal(0, 1.0, (2,) + px1.shape)
        n1, n2 = px1 + sigma * noise[0], px2 + sigma * noise[1]
        R, T = linear_extrinsics_16pt(rays(n1), rays(n2), H1, H2, rotation=rotation)
        out.append((rot_err_deg(R, R_TRUE), dir_err_deg(T, T_TRUE)))
    return np.median(np.array(out), axis=0)


def test_linear_error_grows_smoothly_with_noise(scene):
    """§5 as printed (R from its E_v entries) is very noise-sensitive with a 13 mm port: its
    rotation error grows about linearly from 1e-4 px; taking R from the [T]x R block
    is ~500x better and stays well below a degree up to 1 px (80 points)."""
    _, px1, px2 = scene
    paper = [_linear_errors(px1, px2, s, 'paper')[0] for s in (1e-4, 1e-3, 1e-2)]
    assert paper[0] < paper[1] < paper[2]
    for a, b in zip(paper, paper[1:]):
        assert 3.0 < b / a < 30.0  # ~linear in sigma (a decade per decade)
    assert paper[0] < 0.05
    ess = [_linear_errors(px1, px2, s, 'essential') for s in (0.1, 0.5, 1.0)]
    rot = [e[0] for e in ess]
    assert rot[0] < rot[1] < rot[2]
    assert rot[1] < 0.5 and rot[2] < 1.0
    assert ess[1][1] < 1.0  # direction of T at 0.5 px


def test_refined_at_half_pixel_within_half_degree_and_one_percent(scene):
    X1, px1, px2 = scene
    rng = np.random.default_rng(11)
    n1, n2 = px1 + rng.normal(0, 0.5, px1.shape), px2 + rng.normal(0, 0.5, px2.shape)
    res = calibrate_extrinsics(n1, n2, LENS, LENS, H1, H2, known_distances=board_pairs(X1, step=4))
    assert res.success and res.num_inliers == len(X1)
    assert rot_err_deg(res.R, R_TRUE) < 0.5
    assert abs(res.baseline / np.linalg.norm(T_TRUE) - 1.0) < 0.01
    assert np.linalg.norm(res.T - T_TRUE) / np.linalg.norm(T_TRUE) < 0.01
    assert 0.3 < res.rms_px[0] < 0.6 and 0.3 < res.rms_px[1] < 0.6
    np.testing.assert_allclose(res.points, X1, atol=0.02)


def test_without_known_distances_rotation_and_direction_hold(scene):
    """No board geometry: R and the direction of T are still right; |T| is not claimed."""
    _, px1, px2 = scene
    rng = np.random.default_rng(11)
    n1, n2 = px1 + rng.normal(0, 0.5, px1.shape), px2 + rng.normal(0, 0.5, px2.shape)
    res = calibrate_extrinsics(n1, n2, LENS, LENS, H1, H2)
    assert rot_err_deg(res.R, R_TRUE) < 0.5
    assert dir_err_deg(res.T, T_TRUE) < 1.0
    assert res.rms_px.max() < 0.6


def test_refined_error_grows_with_noise(scene):
    X1, px1, px2 = scene
    kd = board_pairs(X1, step=4)
    errs = []
    for sigma in (0.1, 0.5, 1.0):
        rng = np.random.default_rng(3)
        noise = rng.normal(0, 1.0, (2,) + px1.shape)  # the same pattern, scaled
        res = calibrate_extrinsics(px1 + sigma * noise[0], px2 + sigma * noise[1], LENS, LENS, H1, H2,
                                   known_distances=kd)
        errs.append((rot_err_deg(res.R, R_TRUE), np.linalg.norm(res.T - T_TRUE)))
    rot, trans = zip(*errs)
    assert rot[0] < rot[1] < rot[2] and trans[0] < trans[1] < trans[2]
    assert 2.0 < rot[1] / rot[0] < 10.0  # ~proportional to sigma


def test_refine_from_truth_with_exact_pixels_stays_put(scene):
    _, px1, px2 = scene
    R, T, X, sol = refine_extrinsics(px1, px2, LENS, LENS, H1, H2, R_TRUE, T_TRUE)
    assert rot_err_deg(R, R_TRUE) < 1e-7 and np.abs(T - T_TRUE).max() < 1e-7
    assert np.sqrt(np.mean(sol.fun ** 2)) < 1e-6  # newton_project truth vs varifocal model


def test_baseline_scale_is_weak_without_known_distances(scene):
    """Measured, not wished: the Cramer-Rao sigma of |T| from correspondences alone at
    0.5 px is 130 % (80 points, 13 mm ports), far from 1 %: hence known_distances."""
    X1, px1, px2 = scene
    _, _, _, sol = refine_extrinsics(px1, px2, LENS, LENS, H1, H2, R_TRUE, T_TRUE)
    cov = np.linalg.inv(sol.jac.T @ sol.jac) * 0.5 ** 2
    t_dir = T_TRUE / np.linalg.norm(T_TRUE)
    sigma_scale = float(np.sqrt(t_dir @ cov[3:6, 3:6] @ t_dir)) / np.linalg.norm(T_TRUE)
    assert sigma_scale > 0.1
    _, _, _, sol = refine_extrinsics(px1, px2, LENS, LENS, H1, H2, R_TRUE, T_TRUE,
                                     known_distances=board_pairs(X1, step=4))
    cov = np.linalg.inv(sol.jac.T @ sol.jac) * 0.5 ** 2
    assert float(np.sqrt(t_dir @ cov[3:6, 3:6] @ t_dir)) / np.linalg.norm(T_TRUE) < 0.004  # measured 0.20 % (20 pairs)


def test_ransac_rejects_gross_outliers(scene):
    X1, px1, px2 = scene
    rng = np.random.default_rng(2)
    n1, n2 = px1 + rng.normal(0, 0.3, px1.shape), px2 + rng.normal(0, 0.3, px2.shape)
    bad = np.arange(0, len(X1), 10)
    n2[bad] += rng.choice([-1.0, 1.0], size=(len(bad), 2)) * rng.uniform(20, 40, (len(bad), 2))
    res = calibrate_extrinsics(n1, n2, LENS, LENS, H1, H2, known_distances=board_pairs(X1, step=4),
                               ransac_iterations=20, seed=1)
    assert not res.inliers[bad].any()
    assert res.num_inliers >= len(X1) - len(bad) - 2
    assert rot_err_deg(res.R, R_TRUE) < 0.5
    assert abs(res.baseline / np.linalg.norm(T_TRUE) - 1.0) < 0.01


def test_robust_loss_refinement_shrugs_off_an_outlier():
    """Huber by reweighted LM solves: one 25 px outlier among 30 points."""
    X1, px1, px2 = make_scene(30, seed=12)
    rng = np.random.default_rng(8)
    n1, n2 = px1 + rng.normal(0, 0.3, px1.shape), px2 + rng.normal(0, 0.3, px2.shape)
    n2[4] += (25.0, -20.0)
    kd = board_pairs(X1, step=2)
    R0, T0 = initial_extrinsics(rays(n1), rays(n2), H1, H2, known_distances=kd)
    args = (n1, n2, LENS, LENS, H1, H2, R0, T0)
    R_h, T_h, _, sol = refine_extrinsics(*args, known_distances=kd, loss='huber', f_scale_px=1.0)
    R_l, T_l, _, _ = refine_extrinsics(*args, known_distances=kd)
    assert sol.success
    assert np.linalg.norm(T_h - T_TRUE) < np.linalg.norm(T_l - T_TRUE)
    assert rot_err_deg(R_h, R_TRUE) < 0.2 and np.linalg.norm(T_h - T_TRUE) / np.linalg.norm(T_TRUE) < 0.01


# ------------------------------------------------------------------ guards
def test_too_few_correspondences(scene):
    _, px1, px2 = scene
    with pytest.raises(ExtrinsicsInputError, match='too few correspondences: 15 < 16'):
        linear_extrinsics_16pt(rays(px1[:15]), rays(px2[:15]), H1, H2)
    with pytest.raises(ExtrinsicsInputError, match='too few'):
        calibrate_extrinsics(px1[:10], px2[:10], LENS, LENS, H1, H2)


def test_unpaired_and_nan(scene):
    _, px1, px2 = scene
    with pytest.raises(ExtrinsicsInputError, match='pair up'):
        linear_extrinsics_16pt(rays(px1[:20]), rays(px2[:21]), H1, H2)
    r2 = rays(px2).copy()
    r2[7, 1] = np.nan
    with pytest.raises(ExtrinsicsInputError, match='not finite'):
        linear_extrinsics_16pt(rays(px1), r2, H1, H2)
    bad = px1.copy()
    bad[3, 0] = np.inf
    with pytest.raises(ExtrinsicsInputError, match='not finite'):
        calibrate_extrinsics(bad, px2, LENS, LENS, H1, H2)


def test_refine_input_guards(scene):
    X1, px1, px2 = scene
    with pytest.raises(ExtrinsicsInputError, match='proper rotation'):
        refine_extrinsics(px1, px2, LENS, LENS, H1, H2, -np.eye(3), T_TRUE)
    with pytest.raises(ExtrinsicsInputError, match='T0'):
        refine_extrinsics(px1, px2, LENS, LENS, H1, H2, R_TRUE, [0.1, np.nan, 0.0])
    with pytest.raises(ExtrinsicsInputError, match='points0'):
        refine_extrinsics(px1, px2, LENS, LENS, H1, H2, R_TRUE, T_TRUE, points0=X1[:-1])
    with pytest.raises(ExtrinsicsInputError, match=r'known_distances\[0\]'):
        refine_extrinsics(px1, px2, LENS, LENS, H1, H2, R_TRUE, T_TRUE, known_distances=[(0, 0, 0.1)])
    with pytest.raises(ExtrinsicsInputError, match='two different point indices'):
        refine_extrinsics(px1, px2, LENS, LENS, H1, H2, R_TRUE, T_TRUE, known_distances=[(0, 80, 0.1)])


def test_points_near_the_axis_are_degenerate():
    """Rays within ~2 deg of the port axis: one virtual centre, a central camera."""
    _, px1, px2 = make_scene(30, half_fov=(0.03, 0.03), R=np.eye(3), T=np.array([0.01, 0.0, 0.0]), seed=4)
    with pytest.raises(DegenerateConfigurationError, match='port axis'):
        linear_extrinsics_16pt(rays(px1), rays(px2), H1, H2)


def test_pure_rotation_is_degenerate():
    _, px1, px2 = make_scene(40, T=np.zeros(3), seed=6)
    with pytest.raises(DegenerateConfigurationError, match='pure rotation'):
        linear_extrinsics_16pt(rays(px1), rays(px2), H1, H2)
    with pytest.raises(DegenerateConfigurationError, match='pure rotation'):
        calibrate_extrinsics(px1, px2, LENS, LENS, H1, H2)


def _board(rvec, centre):
    """A 9 x 6 checkerboard of 4 cm squares (54 corners), camera-1 frame."""
    g = np.stack(np.meshgrid(np.arange(9), np.arange(6)), -1).reshape(-1, 2) * 0.04
    P = np.c_[g - g.mean(0), np.zeros(len(g))]
    return P @ Rotation.from_rotvec(rvec).as_matrix().T + np.asarray(centre)


def _image(X1, h1=H1, h2=H2, lens=LENS):
    r1, ok1 = newton_project(h1, X1)
    r2, ok2 = newton_project(h2, (X1 - T_TRUE) @ R_TRUE)
    assert ok1.all() and ok2.all()
    return lens.normalized_to_pixel(r1[:, :2] / r1[:, 2:]), lens.normalized_to_pixel(r2[:, :2] / r2[:, 2:])


def test_one_board_is_degenerate_two_boards_are_not():
    plane = _board([0.2, 0.3, 0.0], [0.1, 0.0, 1.0])
    px1, px2 = _image(plane)
    with pytest.raises(DegenerateConfigurationError, match='one plane'):
        linear_extrinsics_16pt(rays(px1), rays(px2), H1, H2)
    both = np.r_[plane, _board([-0.3, 0.1, 0.1], [-0.1, 0.05, 1.5])]
    px1, px2 = _image(both)
    R, T = linear_extrinsics_16pt(rays(px1), rays(px2), H1, H2)
    assert rot_err_deg(R, R_TRUE) < 1e-6 and np.abs(T - T_TRUE).max() < 1e-8


def test_exact_with_lens_distortion_and_strongly_tilted_ports():
    lens = LensModel(np.array([[790.0, 0.0, 650.0], [0.0, 805.0, 470.0], [0.0, 0.0, 1.0]]),
                     np.array([-0.12, 0.05, 0.001, -0.0005, 0.0]), 'plumb_bob', 1280, 960)
    h1 = FlatPortHousing(normal=np.array([0.15, -0.1, 1.0]), distances=(0.005, 0.008), indices=(1.0, 1.49, 1.333))
    h2 = FlatPortHousing(normal=np.array([-0.12, 0.2, 1.0]), distances=(0.004, 0.012), indices=(1.0, 1.52, 1.34))
    X1, _, _ = make_scene(40, seed=9)
    px1, px2 = _image(X1, h1, h2, lens)
    r1, r2 = lens.pixel_to_ray(px1), lens.pixel_to_ray(px2)
    for rotation in ('paper', 'essential'):
        R, T = linear_extrinsics_16pt(r1, r2, h1, h2, rotation=rotation)
        assert rot_err_deg(R, R_TRUE) < 1e-6 and np.abs(T - T_TRUE).max() < 1e-8
    R, T = linear_extrinsics_plucker(r1, r2, h1, h2)
    assert rot_err_deg(R, R_TRUE) < 1e-6 and np.abs(T - T_TRUE).max() < 1e-8
    R, T, _, sol = refine_extrinsics(px1, px2, lens, lens, h1, h2, R_TRUE, T_TRUE)
    assert np.sqrt(np.mean(sol.fun ** 2)) < 1e-6 and np.abs(T - T_TRUE).max() < 1e-7


def test_errors_are_calibration_value_errors():
    assert issubclass(DegenerateConfigurationError, ExtrinsicsInputError)
    assert issubclass(ExtrinsicsInputError, CalibrationError)
    assert issubclass(ExtrinsicsInputError, InputError)


def test_initial_extrinsics_of_board_views_compares_the_candidates_at_the_board_scale():
    # the simulator's 12 far board poses (nearly one depth, 0.8-1.05 m): the §5 |T| comes out
    # near zero there, which made the central candidate's triangulation gaps meaningless and
    # picked a 20-deg-off one; at the board's scale the right one wins
    from wavy_triangulation.calibration.board import Board
    from wavy_triangulation.calibration.rig_calibration import board_distances
    from wavy_triangulation.sim.scenario import load_scenario

    from .test_rig_calibration import _scenario_corners

    sc = load_scenario('checkerboard')
    board = Board.parse('10x8', 0.03)
    rng = np.random.default_rng(2)
    pix = [[], []]
    for view in _scenario_corners(range(12), board)[0]:
        for c, exact in enumerate(view):
            pix[c].append(exact + rng.normal(0.0, 0.05, exact.shape))
    c0, c1 = sc.cameras
    rays = [cam.lens.pixel_to_ray(np.concatenate(p)) for cam, p in zip(sc.cameras, pix)]
    R, T = initial_extrinsics(rays[0], rays[1], c0.housing, c1.housing, known_distances=board_distances(board, 12))
    r_true = c0.R_rig_cam.T @ c1.R_rig_cam
    t_true = c0.R_rig_cam.T @ (c1.t_rig_cam - c0.t_rig_cam)
    assert np.degrees(np.arccos(np.clip((np.trace(R.T @ r_true) - 1) / 2, -1, 1))) < 0.5
    assert np.linalg.norm(T - t_true) / np.linalg.norm(t_true) < 0.05  # measured 3.9 %: a start for the refinement

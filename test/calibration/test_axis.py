"""Axis of a flat-port camera from 2D-3D correspondences (Agrawal et al. 2012 §3, §6.1).

Independent truth: correspondences simulated with the package's forward model.
Pixels through a pinhole lens give camera rays, ``FlatPortHousing.backproject``
traces them through a tilted two-layer port into the water, and the target
points are taken on those water rays (3D) or where they meet a board plane
(planar), then expressed in a target frame with a known pose. Every
correspondence therefore satisfies the flat refraction constraint exactly.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wavy_triangulation.calibration import (AxisEstimate, CalibrationError, axis_8_point, axis_11_point, axis_planar,
                                            coplanarity_residual, decompose, ransac_axis)
from wavy_triangulation.calibration.five_point import essential_in_span
from wavy_triangulation.errors import InputError
from wavy_triangulation.geometry import FlatPortHousing, LensModel

F_PX = 1207.0  # 45 deg field of view over 1000 px, as in the paper's simulations (§3.2)
LENS = LensModel.pinhole(fx=F_PX, fy=F_PX, cx=500.0, cy=500.0, width=1000, height=1000)


def _direction_in_cone(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    theta = np.radians(max_deg) * np.sqrt(rng.uniform())
    phi = rng.uniform(0.0, 2.0 * np.pi)
    return np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])


def _frame_with_z(z: np.ndarray, spin: float) -> np.ndarray:
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    base = np.column_stack([x, np.cross(z, x), z])
    return Rotation.from_rotvec(spin * z).as_matrix() @ base


def scene(seed: int, *, n: int = 100, planar: bool = False, noise_px: float = 0.0,
          axis: np.ndarray | None = None, pixel_box: tuple[float, float] = (20.0, 980.0)) -> dict:
    """Correspondences (rays, points) and the truth (axis, rotation, t_perp)."""
    rng = np.random.default_rng(seed)
    axis = _direction_in_cone(rng, 30.0) if axis is None else np.asarray(axis, float)
    housing = FlatPortHousing(normal=axis, distances=(0.03, 0.012), indices=(1.0, 1.49, 1.333))
    px = rng.uniform(pixel_box[0], pixel_box[1], size=(n, 2))
    origin, direction, valid = housing.backproject(LENS.pixel_to_ray(px))
    assert valid.all()
    if planar:
        normal = _direction_in_cone(rng, 35.0)
        height = rng.uniform(0.8, 1.5)
        lam = (height - origin @ normal) / (direction @ normal)
        x_cam = origin + lam[:, None] * direction
        rotation = _frame_with_z(normal, rng.uniform(-np.pi, np.pi))
        t = height * normal + np.cross(normal, rng.normal(scale=0.2, size=3))
        points = (x_cam - t) @ rotation
        assert np.abs(points[:, 2]).max() < 1e-12
        points = points[:, :2]
    else:
        lam = rng.uniform(0.5, 1.5, size=n)
        x_cam = origin + lam[:, None] * direction
        rotation = Rotation.random(random_state=rng).as_matrix()
        t = rng.normal(scale=0.3, size=3) + [0.0, 0.0, 1.0]
        points = (x_cam - t) @ rotation
    noisy = px + rng.normal(scale=noise_px, size=px.shape) if noise_px else px
    return dict(rays=LENS.pixel_to_ray(noisy), points=points, axis=axis, rotation=rotation,
                t_perp=t - (t @ axis) * axis, rng=rng)


def axis_error_deg(est: AxisEstimate, truth: dict) -> float:
    a, b = est.axis, truth['axis']
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def assert_exact(est: AxisEstimate, truth: dict, tol: float = 1e-9) -> None:
    assert np.linalg.norm(est.axis - truth['axis']) < tol
    assert np.abs(est.rotation - truth['rotation']).max() < tol
    assert np.linalg.norm(est.t_perp - truth['t_perp']) < tol
    assert abs(est.t_perp @ est.axis) < 1e-12
    assert est.residual_rms < tol


# ------------------------------------------------------------------ exact data
@pytest.mark.parametrize('seed', range(4))
@pytest.mark.parametrize('solver', [axis_11_point, axis_8_point])
def test_exact_3d_recovers_axis_rotation_t_perp(solver, seed):
    truth = scene(seed)
    est = solver(truth['rays'], truth['points'])
    assert_exact(est, truth)
    assert est.inliers.all() and est.inliers.shape == (100,)
    # two candidates with the axis towards the rays: the pose, then its twisted pair (wrong side of the axis)
    assert len(est.candidates) == 2
    assert [c.cheirality for c in est.candidates] == [1.0, 0.0]
    twisted = est.candidates[1].rotation @ truth['rotation'].T
    assert np.allclose(twisted, 2.0 * np.outer(truth['axis'], truth['axis']) - np.eye(3), atol=1e-8)


@pytest.mark.parametrize('seed', range(3))
def test_minimal_samples_are_exact(seed):
    truth = scene(10 + seed, n=11)
    assert_exact(axis_11_point(truth['rays'], truth['points']), truth, tol=1e-8)
    v, p = truth['rays'][:8], truth['points'][:8]
    assert_exact(axis_8_point(v, p), truth, tol=1e-8)


def test_five_point_system_finds_the_member_of_the_span():
    rng = np.random.default_rng(3)
    e_true = np.cross(_direction_in_cone(rng, 60.0), Rotation.random(random_state=rng).as_matrix().T).T
    basis = rng.normal(size=(4, 3, 3))
    basis[3] = e_true - (0.3 * basis[0] - 0.7 * basis[1] + 1.1 * basis[2])
    sols = essential_in_span(basis)
    assert 1 <= len(sols) <= 10
    assert min(np.abs(s[:3] - [0.3, -0.7, 1.1]).max() for s in sols) < 1e-9
    for x, y, z, w in sols:  # every real root is essential-like: singular values (s, s, 0)
        sv = np.linalg.svd(x * basis[0] + y * basis[1] + z * basis[2] + w * basis[3], compute_uv=False)
        assert sv[2] < 1e-8 * sv[0] and abs(sv[0] - sv[1]) < 1e-8 * sv[0]


def test_decompose_returns_the_four_essential_decompositions():
    truth = scene(5)
    a, r, tp = truth['axis'], truth['rotation'], truth['t_perp']
    e = np.cross(a, r.T).T  # [A]_x R
    s = np.cross(a, tp)
    cands = decompose(-2.5 * e, -2.5 * s)  # any scale and sign
    assert len(cands) == 4
    hits = [c for c in cands if np.allclose(c.axis, a) and np.allclose(c.rotation, r) and np.allclose(c.t_perp, tp)]
    assert len(hits) == 1
    for c in cands:  # all four satisfy the coplanarity constraint
        assert np.abs(coplanarity_residual(truth['rays'], truth['points'], c.axis, c.rotation, c.t_perp)).max() < 1e-9
    with pytest.raises(CalibrationError, match='rank < 2'):
        decompose(np.outer(a, [1.0, 2.0, 3.0]), s)


@pytest.mark.parametrize('seed', range(4))
def test_planar_single_board_pose(seed):
    truth = scene(20 + seed, n=60, planar=True)
    est = axis_planar(truth['rays'], truth['points'])
    assert np.linalg.norm(est.axis - truth['axis']) < 1e-9
    assert np.linalg.norm(est.t_perp - truth['t_perp']) < 1e-9
    assert est.residual_rms < 1e-9
    assert len(est.candidates) == 4
    physical = [c for c in est.candidates if c.cheirality == 1.0]
    assert len(physical) == 2  # the pose and its mirror in a plane orthogonal to the axis
    errs = [np.abs(c.rotation - truth['rotation']).max() for c in physical]
    assert min(errs) < 1e-9 and max(errs) > 1e-3
    h = np.eye(3) - 2.0 * np.outer(truth['axis'], truth['axis'])
    mirror = physical[int(np.argmax(errs))].rotation
    assert np.allclose(mirror, h @ truth['rotation'] @ np.diag([1.0, 1.0, -1.0]), atol=1e-8)
    for c in est.candidates:  # the ambiguity is exact: coplanarity cannot tell them apart
        assert np.abs(coplanarity_residual(truth['rays'], truth['points'], c.axis, c.rotation,
                                           c.t_perp)).max() < 1e-9


def test_planar_minimal_eight_points():
    truth = scene(30, n=8, planar=True)
    est = axis_planar(truth['rays'], truth['points'])
    assert np.linalg.norm(est.axis - truth['axis']) < 1e-8
    assert min(np.abs(c.rotation - truth['rotation']).max() for c in est.candidates) < 1e-8


# ---------------------------------------------------------------------- noise
def test_error_grows_smoothly_with_pixel_noise():
    levels = [0.0, 1e-4, 0.25, 0.5, 1.0, 2.0]
    means = []
    for noise in levels:
        errs = [axis_error_deg(axis_11_point(t['rays'], t['points']), t)
                for t in (scene(100 + k, noise_px=noise) for k in range(12))]
        means.append(float(np.mean(errs)))
    assert means[0] < 1e-9
    assert 1e-6 < means[1] < 1e-3  # continuous at zero noise
    ratios = np.array(means[3:]) / np.array(means[2:-1])
    # per doubling of the noise: about linear at first, the bias of the linear fit adds a square term
    assert np.all(ratios > 1.5) and np.all(ratios < 4.0), (means, ratios)


def test_8_point_beats_11_point_in_ransac():
    # Agrawal Fig. 2: with RANSAC over minimal samples, the 8-point method has the smaller mean axis error.
    for noise in (1.0, 2.0):
        e8, e11 = [], []
        for k in range(20):
            t = scene(200 + k, n=80, noise_px=noise)
            thr = 3.0 * noise / F_PX
            e8.append(axis_error_deg(ransac_axis(t['rays'], t['points'], method='8point', threshold=thr,
                                                 iterations=40, rng=k), t))
            e11.append(axis_error_deg(ransac_axis(t['rays'], t['points'], method='11point', threshold=thr,
                                                  iterations=40, rng=k), t))
        assert np.mean(e8) < 0.9 * np.mean(e11), (noise, np.mean(e8), np.mean(e11))
        assert np.mean(e8) < 3.0 * noise  # and it is sane (degrees)


# --------------------------------------------------------------------- RANSAC
@pytest.mark.parametrize('method', ['8point', '11point', 'planar'])
def test_ransac_finds_the_inliers_among_20_percent_outliers(method):
    t = scene(300, n=100, planar=method == 'planar', noise_px=0.3)
    rng = t['rng']
    bad = rng.choice(100, size=20, replace=False)
    rays = t['rays'].copy()
    rays[bad] = LENS.pixel_to_ray(rng.uniform(0.0, 1000.0, size=(20, 2)))  # gross mismatches
    truth_inl = np.ones(100, dtype=bool)
    truth_inl[bad] = False
    thr = 2.0 / F_PX  # loose: minimal 11-point samples are poor (the point of the 8-point method)
    est = ransac_axis(rays, t['points'], method=method, threshold=thr, iterations=150, rng=1)
    assert np.sum(est.inliers != truth_inl) <= 2
    assert axis_error_deg(est, t) < 3.0
    assert est.residual_rms < thr
    plain = axis_planar(rays, t['points']) if method == 'planar' else axis_11_point(rays, t['points'])
    assert axis_error_deg(plain, t) > 2.0 * axis_error_deg(est, t)  # the outliers spoil a plain fit
    again = ransac_axis(rays, t['points'], method=method, threshold=thr, iterations=150, rng=1)
    assert np.array_equal(again.axis, est.axis) and np.array_equal(again.inliers, est.inliers)


def test_ransac_without_consensus():
    rng = np.random.default_rng(4)
    rays = LENS.pixel_to_ray(rng.uniform(0, 1000, size=(40, 2)))
    points = rng.normal(size=(40, 3))
    with pytest.raises(CalibrationError, match='no consensus'):
        ransac_axis(rays, points, method='8point', threshold=1e-6, iterations=20, rng=0)


# ------------------------------------------------------------ input and degeneracy
def test_bad_input_names_the_cause():
    t = scene(400, n=20)
    v, p = t['rays'], t['points']
    with pytest.raises(CalibrationError, match='too few correspondences: 10 given, at least 11'):
        axis_11_point(v[:10], p[:10])
    with pytest.raises(CalibrationError, match='too few correspondences: 7 given, at least 8'):
        axis_8_point(v[:7], p[:7])
    bad = v.copy()
    bad[3, 1] = np.nan
    with pytest.raises(CalibrationError, match='NaN'):
        axis_8_point(bad, p)
    bad_p = p.copy()
    bad_p[2, 0] = np.inf
    with pytest.raises(CalibrationError, match='points contain NaN'):
        axis_11_point(v, bad_p)
    with pytest.raises(CalibrationError, match='unit vectors'):
        axis_11_point(v * 2.0, p)
    with pytest.raises(CalibrationError, match=r'shape \(20, 3\)'):
        axis_11_point(v, p[:19])
    with pytest.raises(CalibrationError, match='unknown method'):
        ransac_axis(v, p, method='5point')
    with pytest.raises(CalibrationError, match='threshold'):
        ransac_axis(v, p, threshold=-1.0)
    assert issubclass(CalibrationError, InputError)


def test_degenerate_configurations():
    planar = scene(401, n=30, planar=True)
    flat3d = np.concatenate([planar['points'], np.zeros((30, 1))], axis=1)
    for solver in (axis_11_point, axis_8_point):
        with pytest.raises(CalibrationError, match='coplanar; use axis_planar'):
            solver(planar['rays'], flat3d)
    line = np.outer(np.linspace(0.0, 1.0, 30), [0.3, 0.1])
    with pytest.raises(CalibrationError, match='collinear'):
        axis_planar(planar['rays'], line)
    same_ray = np.repeat(planar['rays'][:1], 30, axis=0)
    with pytest.raises(CalibrationError, match='degenerate configuration'):
        axis_planar(same_ray, planar['points'])
    # a narrow field of view straight down the axis: every ray within ~0.3 deg of it
    narrow = scene(402, n=40, axis=np.array([0.0, 0.0, 1.0]), pixel_box=(494.0, 506.0))
    with pytest.raises(CalibrationError, match='degenerate configuration.*axis'):
        axis_11_point(narrow['rays'], narrow['points'])


# ------------------------------------------------------------------ refinement
def test_refinement_keeps_exact_data_exact_and_cuts_the_noise_error():
    truth = scene(600)
    assert_exact(axis_11_point(truth['rays'], truth['points'], refine=True), truth, tol=1e-9)
    planar = scene(601, n=60, planar=True)
    est = axis_planar(planar['rays'], planar['points'], refine=True)
    assert np.linalg.norm(est.axis - planar['axis']) < 1e-9
    assert min(np.abs(c.rotation - planar['rotation']).max() for c in est.candidates) < 1e-9
    plain, polished = [], []
    for k in range(10):
        t = scene(610 + k, n=80, noise_px=1.0)
        plain.append(axis_error_deg(axis_11_point(t['rays'], t['points']), t))
        est = axis_11_point(t['rays'], t['points'], refine=True)
        polished.append(axis_error_deg(est, t))
        assert len(est.candidates) == 2 and est.candidates[0].cheirality == 1.0
        assert abs(est.t_perp @ est.axis) < 1e-12
    assert np.mean(polished) < 0.5 * np.mean(plain), (np.mean(polished), np.mean(plain))


def test_ransac_refine_with_outliers():
    t = scene(620, n=100, noise_px=0.5)
    rng = t['rng']
    bad = rng.choice(100, size=20, replace=False)
    rays = t['rays'].copy()
    rays[bad] = LENS.pixel_to_ray(rng.uniform(0.0, 1000.0, size=(20, 2)))
    thr = 2.0 / F_PX
    rough = ransac_axis(rays, t['points'], method='8point', threshold=thr, iterations=100, rng=2)
    fine = ransac_axis(rays, t['points'], method='8point', threshold=thr, iterations=100, rng=2, refine=True)
    assert not fine.inliers[bad].any() and fine.inliers.sum() >= 78
    assert axis_error_deg(fine, t) < axis_error_deg(rough, t)
    assert fine.residual_rms <= rough.residual_rms


def test_8_point_refine_polishes_every_root():
    # seed 218: the root with the smallest residual before the polish is 53 deg off (a local minimum)
    t = scene(218, n=80, noise_px=0.5)
    assert axis_error_deg(axis_8_point(t['rays'], t['points']), t) > 30.0
    est = axis_8_point(t['rays'], t['points'], refine=True)
    assert axis_error_deg(est, t) < 1.0
    assert est.residual_rms < 2.0 * 0.5 / F_PX

"""RefractiveCamera (lens -> flat port -> water -> flat WAI -> air) against the brute-force tracer.

Rig frame: gravity-aligned, +z to the zenith, WAI ``z = HEIGHT``; cameras look
up, tilted up to 20 degrees, ports tilted up to 5 degrees from the optical
axis. The truth (``raytrace_truth.RigCamera.project``) is a 2-D root-find on
the image point with a from-scratch scalar-Snell tracer.
"""
from __future__ import annotations

import numpy as np
import pytest
from raytrace_truth import (
    PortStack,
    RigCamera,
    point_line_distance,
    refract_scalar,
    rotation,
    tilted_axis,
)

from wavy_triangulation.geometry.flat_interface import FlatInterface
from wavy_triangulation.geometry.flat_port import FlatPortHousing
from wavy_triangulation.geometry.lens import LensModel
from wavy_triangulation.geometry.refractive_camera import RefractiveCamera
from wavy_triangulation.errors import GeometryError

HEIGHT = 0.15
F_PX = 800.0
W, H = 1280, 960  # 90-degree diagonal field of view at f = 800 px
PINHOLE = LensModel.pinhole(fx=F_PX, fy=F_PX, cx=640.0, cy=480.0, width=W, height=H)
PLUMB_D = [-0.12, 0.03, 2e-4, -1.5e-4, -0.004]
PLUMB = LensModel(np.array([[F_PX, 0.0, 640.0], [0.0, F_PX, 480.0], [0.0, 0.0, 1.0]]), PLUMB_D, 'plumb_bob', W, H)
ZENITH = np.array([0.0, 0.0, 1.0])


def camera_rotation(rng: np.random.Generator, max_tilt_deg: float) -> np.ndarray:
    """R_rig_cam whose optical axis (third column) is within ``max_tilt_deg`` of the zenith, random roll."""
    roll = rotation(ZENITH, rng.uniform(0.0, 2 * np.pi))
    axis = tilted_axis(rng, max_tilt_deg)
    k = np.cross(ZENITH, axis)
    if np.linalg.norm(k) < 1e-12:
        return roll
    return rotation(k, np.arccos(np.clip(axis @ ZENITH, -1, 1))) @ roll


def random_rig(rng: np.random.Generator, lens: LensModel = PINHOLE, max_tilt_deg: float = 20.0,
               port_tilt_deg: float = 5.0) -> tuple[RefractiveCamera, RigCamera]:
    port = tilted_axis(rng, port_tilt_deg)
    dist = (rng.uniform(0.01, 0.03), rng.uniform(0.004, 0.015))
    idx = (1.0, rng.uniform(1.45, 1.55), 1.333)
    rot = camera_rotation(rng, max_tilt_deg)
    centre = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), HEIGHT - rng.uniform(0.1, 0.5)])
    cam = RefractiveCamera(lens, FlatPortHousing(normal=port, distances=dist, indices=idx), rot, centre,
                           FlatInterface.water_surface(height=HEIGHT))
    truth = RigCamera(PortStack(port, dist, idx), rot, centre, HEIGHT, f=F_PX, c=(640.0, 480.0))
    return cam, truth


def points_seen(rng: np.random.Generator, truth: RigCamera, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Airborne points 0.5-3 m above the WAI on the traced rays of random pixels; (points, pixels)."""
    u = np.stack([rng.uniform(0, W - 1, n), rng.uniform(0, H - 1, n)], axis=-1)
    s, d = truth.trace(truth.to_normalized(u))
    assert np.all(np.isfinite(s))
    z = HEIGHT + rng.uniform(0.5, 3.0, n)
    return s + ((z - s[:, 2]) / d[:, 2])[:, None] * d, u


def brown_conrady_pixels(m: np.ndarray, d: list[float]) -> np.ndarray:
    k1, k2, p1, p2, k3 = d
    x, y = m[..., 0], m[..., 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([F_PX * xd + 640.0, F_PX * yd + 480.0], axis=-1)


# ------------------------------------------------------------------ forward vs truth
def test_project_matches_raytrace_truth() -> None:
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(8):
        cam, truth = random_rig(rng)
        pts, u_built = points_seen(rng, truth, 40)
        m_truth = truth.project(pts)
        assert np.all(np.isfinite(m_truth))
        u_truth = truth.to_pixels(m_truth)
        assert np.abs(u_truth - u_built).max() < 1e-6  # the root-find recovers the construction
        proj = cam.project(pts)
        assert proj.valid.all() and proj.in_image.all()
        worst = max(worst, float(np.abs(proj.pixels - u_truth).max()))
    assert worst < 1e-6, worst


def test_truth_root_finders_agree() -> None:
    """The reference's vectorised Newton and its scipy least_squares fallback find the same pixels."""
    rng = np.random.default_rng(12)
    _, truth = random_rig(rng)
    pts, u = points_seen(rng, truth, 12)
    by_scipy = truth.to_pixels(truth.project(pts, scipy_only=True))
    assert np.abs(by_scipy - u).max() < 1e-6
    assert np.abs(by_scipy - truth.to_pixels(truth.project(pts))).max() < 1e-6
    # below the surface: no solution from either
    assert np.all(np.isnan(truth.project(np.array([[0.0, 0.0, HEIGHT - 0.01]]), scipy_only=True)))


def test_project_with_distortion_matches_truth() -> None:
    rng = np.random.default_rng(2)
    for _ in range(3):
        cam, truth = random_rig(rng, lens=PLUMB)
        pts, _ = points_seen(rng, truth, 40)
        m_truth = truth.project(pts)
        proj = cam.project(pts)
        assert proj.valid.all()
        assert np.abs(proj.pixels - brown_conrady_pixels(m_truth, PLUMB_D)).max() < 1e-6


def test_random_points_in_a_box() -> None:
    """Points not built from pixels: wherever the truth finds a path the camera must agree.

    Restricted to camera rays within 70 degrees of the optical axis (the
    wide-angle tests below go beyond).
    """
    rng = np.random.default_rng(3)
    for _ in range(2):
        cam, truth = random_rig(rng)
        pts = np.concatenate([rng.uniform(-3, 3, (150, 2)), HEIGHT + rng.uniform(0.5, 3.0, (150, 1))], axis=-1)
        pts += cam.t_rig_cam * [1, 1, 0]
        m_truth = truth.project(pts)
        found = np.all(np.isfinite(m_truth), axis=-1)
        found[found] &= np.linalg.norm(m_truth[found], axis=-1) < np.tan(np.deg2rad(70.0))
        assert found.sum() > 50
        proj = cam.project(pts)
        assert proj.valid[found].all()
        assert np.abs(proj.pixels[found] - truth.to_pixels(m_truth[found])).max() < 1e-6
        # nothing in the cone is called valid that is not on its back-projected ray
        m = truth.to_normalized(proj.pixels)
        cone = proj.valid & (np.linalg.norm(np.where(proj.valid[:, None], m, 0.0), axis=-1) < np.tan(np.deg2rad(70.0)))
        rays = cam.backproject(proj.pixels[cone])
        assert rays.valid.all()
        assert point_line_distance(pts[cone], rays.origins, rays.directions).max() < 1e-9
        # and the camera finds no path where the truth finds none
        assert not (proj.valid & ~np.all(np.isfinite(m_truth), axis=-1)).any()


def _wide_angle_case(azimuth_deg: float, off_axis_deg: float = 80.0) -> tuple[RefractiveCamera, np.ndarray, np.ndarray]:
    """Camera tilted 20 degrees about x, untilted port, point 1 m above the WAI on the traced air ray of
    the camera ray ``off_axis_deg`` off the optical axis at the given image azimuth (a fisheye would image it)."""
    dist, idx = (0.02, 0.01), (1.0, 1.49, 1.333)
    rot = rotation(np.array([1.0, 0.0, 0.0]), np.deg2rad(20.0))
    centre = np.array([0.0, 0.0, -0.2])
    cam = RefractiveCamera(PINHOLE, FlatPortHousing(distances=dist, indices=idx), rot, centre,
                           FlatInterface.water_surface(height=HEIGHT))
    truth = RigCamera(PortStack(np.array([0.0, 0.0, 1.0]), dist, idx), rot, centre, HEIGHT)
    az = np.deg2rad(azimuth_deg)
    m = np.tan(np.deg2rad(off_axis_deg)) * np.array([[np.cos(az), np.sin(az)]])
    s, d = truth.trace(m)
    x = s + ((HEIGHT + 1.0 - s[:, 2]) / d[:, 2])[:, None] * d
    np.testing.assert_allclose(truth.project(x), m, atol=1e-12)
    # the package's own back-projection of the true pixel passes through the point
    rays = cam.backproject(truth.to_pixels(m))
    assert rays.valid.all() and point_line_distance(x, rays.origins, rays.directions)[0] < 1e-12
    return cam, x, truth.to_pixels(m)


def test_wide_angle_reachable_point_is_valid() -> None:
    cam, x, u = _wide_angle_case(90.0)
    proj = cam.project(x)
    assert proj.valid.all()
    assert np.abs(proj.pixels - u).max() < 1e-6


def test_wide_angle_point_is_accurate() -> None:
    cam, x, u = _wide_angle_case(45.0)
    proj = cam.project(x)
    assert proj.valid.all()
    assert np.abs(proj.pixels - u).max() < 1e-6


@pytest.mark.parametrize('off_axis_deg', [85.0, 88.0])
@pytest.mark.parametrize('azimuth_deg', [15.0, 60.0, 90.0, 120.0, 165.0])
def test_grazing_rays_through_a_thick_air_gap(azimuth_deg: float, off_axis_deg: float) -> None:
    """Where the plain fixed point z_c <- z_c(p') diverges and the first trial path from the paraxial
    centre carries more invariant than the port passes: still exact, still valid."""
    cam, x, u = _wide_angle_case(azimuth_deg, off_axis_deg)
    proj = cam.project(x)
    assert proj.valid.all()
    assert np.abs(proj.pixels - u).max() < 1e-6


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize('lens', [PINHOLE, PLUMB], ids=['pinhole', 'plumb_bob'])
def test_backproject_of_project_passes_through_the_point(lens: LensModel) -> None:
    rng = np.random.default_rng(4)
    for _ in range(4):
        cam, truth = random_rig(rng, lens=lens)
        pts, _ = points_seen(rng, truth, 50)
        proj = cam.project(pts)
        assert proj.valid.all()
        rays = cam.backproject(proj.pixels)
        assert rays.valid.all()
        np.testing.assert_allclose(rays.origins[:, 2], HEIGHT, atol=1e-14)
        assert point_line_distance(pts, rays.origins, rays.directions).max() < 1e-9
        assert np.all(np.sum((pts - rays.origins) * rays.directions, axis=-1) > 0)


@pytest.mark.parametrize('lens', [PINHOLE, PLUMB], ids=['pinhole', 'plumb_bob'])
def test_project_of_backproject_returns_the_pixel(lens: LensModel) -> None:
    rng = np.random.default_rng(5)
    uu, vv = np.meshgrid(np.linspace(0, W - 1, 15), np.linspace(0, H - 1, 11))
    u = np.stack([uu, vv], axis=-1).reshape(-1, 2)
    for _ in range(4):
        cam, truth = random_rig(rng, lens=lens)
        rays = cam.backproject(u)
        # corners of a tilted camera can look outside Snell's window: exactly where the tracer says so
        m = lens.pixel_to_normalized(u)
        assert np.array_equal(rays.valid, np.all(np.isfinite(truth.trace(m)[1]), axis=-1))
        assert rays.valid.mean() > 0.8
        assert np.all(np.isnan(rays.directions[~rays.valid]))
        ok = rays.valid
        z = HEIGHT + rng.uniform(0.5, 3.0, len(u))
        pts = rays.point_at_height(z, ZENITH)
        np.testing.assert_allclose(pts[ok, 2], z[ok], atol=1e-12)
        pts, z = pts[ok], z[ok]
        np.testing.assert_allclose(pts[:, 2], z, atol=1e-12)
        proj = cam.project(pts)
        assert proj.valid.all()
        assert np.abs(proj.pixels - u[ok]).max() < 1e-6


def test_backproject_matches_truth_tracer() -> None:
    rng = np.random.default_rng(6)
    cam, truth = random_rig(rng)
    u = np.stack([rng.uniform(0, W - 1, 200), rng.uniform(0, H - 1, 200)], axis=-1)
    rays = cam.backproject(u)
    s, d = truth.trace(truth.to_normalized(u))
    assert rays.valid.all()
    np.testing.assert_allclose(rays.origins, s, atol=1e-13)
    np.testing.assert_allclose(rays.directions, d, atol=1e-13)


# ------------------------------------------------------------------ Jacobian
@pytest.mark.parametrize('lens', [PINHOLE, PLUMB], ids=['pinhole', 'plumb_bob'])
def test_jacobian_matches_central_differences(lens: LensModel) -> None:
    rng = np.random.default_rng(7)
    step = 1e-5
    for _ in range(4):
        cam, truth = random_rig(rng, lens=lens)
        pts, _ = points_seen(rng, truth, 40)
        proj = cam.project(pts, jacobian=True)
        assert proj.valid.all() and proj.jacobian.shape == (40, 2, 3)
        np.testing.assert_allclose(proj.pixels, cam.project(pts).pixels, atol=1e-12)
        fd = np.zeros((40, 2, 3))
        for k in range(3):
            dx = np.zeros(3)
            dx[k] = step
            fd[:, :, k] = (cam.project(pts + dx).pixels - cam.project(pts - dx).pixels) / (2 * step)
        rel = np.linalg.norm(proj.jacobian - fd, axis=(1, 2)) / np.linalg.norm(fd, axis=(1, 2))
        assert rel.max() < 1e-5, rel.max()


@pytest.mark.parametrize('lens', [PINHOLE, PLUMB], ids=['pinhole', 'plumb_bob'])
def test_forward_difference_jacobian_matches_the_exact_one(lens: LensModel) -> None:
    rng = np.random.default_rng(8)
    for _ in range(4):
        cam, truth = random_rig(rng, lens=lens)
        pts, _ = points_seen(rng, truth, 40)
        exact = cam.project(pts, jacobian=True)
        diff = cam.project(pts.reshape(4, 10, 3), jacobian=True, difference_step_m=1e-6)
        assert diff.jacobian.shape == (4, 10, 2, 3) and diff.valid.all()
        np.testing.assert_allclose(diff.pixels.reshape(40, 2), exact.pixels, atol=1e-9)
        rel = np.linalg.norm(diff.jacobian.reshape(40, 2, 3) - exact.jacobian, axis=(1, 2)) \
            / np.linalg.norm(exact.jacobian, axis=(1, 2))
        assert rel.max() < 1e-5, rel.max()
    with pytest.raises(ValueError, match='difference_step_m'):
        cam.project(pts, jacobian=True, difference_step_m=0.0)


# ------------------------------------------------------------------ exact pinhole limits
@pytest.mark.parametrize('housing', [FlatPortHousing.none(1.0),
                                     FlatPortHousing(normal=np.array([0.04, -0.02, 1.0]), distances=(0.02, 0.01),
                                                     indices=(1.0, 1.0, 1.0))], ids=['no_housing', 'index_one'])
def test_all_indices_one_is_an_exact_pinhole(housing: FlatPortHousing) -> None:
    rng = np.random.default_rng(8)
    rot = camera_rotation(rng, 20.0)
    centre = np.array([0.2, -0.1, HEIGHT - 0.3])
    cam = RefractiveCamera(PINHOLE, housing, rot, centre,
                           FlatInterface.water_surface(height=HEIGHT, mu_water=1.0, mu_air=1.0))
    pts = np.concatenate([rng.uniform(-2, 2, (200, 2)), HEIGHT + rng.uniform(0.5, 3.0, (200, 1))], axis=-1)
    x_cam = (pts - centre) @ rot
    front = x_cam[:, 2] > 0
    expected = F_PX * x_cam[:, :2] / x_cam[:, 2:3] + [640.0, 480.0]
    proj = cam.project(pts, jacobian=True)
    assert np.array_equal(proj.valid, front) and front.sum() > 150
    assert np.abs(proj.pixels[front] - expected[front]).max() < 1e-9
    # pinhole Jacobian: f / z [[1, 0, -x/z], [0, 1, -y/z]] R^T
    x, y, z = x_cam[front].T
    j_cam = np.zeros((front.sum(), 2, 3))
    j_cam[:, 0, 0] = j_cam[:, 1, 1] = F_PX / z
    j_cam[:, 0, 2] = -F_PX * x / z ** 2
    j_cam[:, 1, 2] = -F_PX * y / z ** 2
    np.testing.assert_allclose(proj.jacobian[front], j_cam @ rot.T, rtol=1e-8, atol=1e-8)


# ------------------------------------------------------------------ unreachable points
def steep_camera() -> RefractiveCamera:
    """Looking 70 degrees off the zenith, towards -y."""
    return RefractiveCamera(PINHOLE, FlatPortHousing(distances=(0.02, 0.01), indices=(1.0, 1.49, 1.333)),
                            rotation(np.array([1.0, 0.0, 0.0]), np.deg2rad(70.0)), np.array([0.0, 0.0, -0.2]),
                            FlatInterface.water_surface(height=HEIGHT))


def test_points_below_the_surface_are_invalid() -> None:
    rng = np.random.default_rng(9)
    cam, _ = random_rig(rng)
    pts = cam.t_rig_cam + np.array([[0.0, 0.0, 0.05], [0.3, 0.1, 0.02], [0.0, 0.0, -1.0]])
    pts = np.concatenate([pts, [[0.2, 0.2, HEIGHT - 1e-6]]])
    for jac in (False, True):
        proj = cam.project(pts, jacobian=jac)
        assert not proj.valid.any() and not proj.in_image.any()
        assert np.all(np.isnan(proj.pixels))


def test_points_behind_the_camera_are_invalid() -> None:
    cam = steep_camera()
    pts = np.array([[0.0, 5.0, 1.0], [0.0, 0.3, HEIGHT + 0.01], [1.0, 2.0, 3.0]])
    proj = cam.project(pts)
    assert not proj.valid.any() and np.all(np.isnan(proj.pixels))


def test_light_arriving_behind_the_image_plane_is_invalid() -> None:
    # Port tilted 5 degrees towards +x_cam: a camera ray 88 degrees from the port axis on the far side is
    # 93 degrees from the optical axis. With the camera tilted 15 degrees the other way its water path is
    # inside Snell's window, so the path exists, but a pinhole cannot image it.
    tilt = np.deg2rad(5.0)
    port = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    dist, idx = (0.02, 0.01), (1.0, 1.49, 1.333)
    centre = np.array([0.0, 0.0, -0.2])
    rot = rotation(np.array([0.0, 1.0, 0.0]), np.deg2rad(-15.0))
    cam = RefractiveCamera(PINHOLE, FlatPortHousing(normal=port, distances=dist, indices=idx), rot, centre,
                           FlatInterface.water_surface(height=HEIGHT))
    truth = RigCamera(PortStack(port, dist, idx), rot, centre, HEIGHT)
    theta = np.deg2rad(88.0)
    ray = np.cos(theta) * port + np.sin(theta) * np.array([np.cos(tilt), 0.0, -np.sin(tilt)])
    assert ray[2] < 0
    o, d = truth.stack.trace(ray[None])
    o, d = o @ rot.T + centre, d @ rot.T
    s = o + ((HEIGHT - o[:, 2]) / d[:, 2])[:, None] * d
    air = refract_scalar(d, ZENITH, 1.333, 1.0)
    x = s + ((HEIGHT + 1.0 - s[:, 2]) / air[:, 2])[:, None] * air
    assert np.all(np.isfinite(x))
    proj = cam.project(x)
    assert not proj.valid.any() and np.all(np.isnan(proj.pixels))


def test_light_that_cannot_enter_the_port_is_invalid() -> None:
    # Straight above the steep camera: the water ray meets the port axis at 70 degrees, so it would
    # need a Snell invariant 1.333 sin(70 deg) = 1.25 > 1: totally reflected on the way into the air gap.
    cam = steep_camera()
    pts = np.array([[0.0, 0.0, HEIGHT + 1.0], [0.0, 0.0, HEIGHT + 0.01], [0.0, -0.1, HEIGHT + 2.0]])
    proj = cam.project(pts, jacobian=True)
    assert not proj.valid.any() and np.all(np.isnan(proj.pixels))


def test_port_sticking_out_of_the_water_is_invalid() -> None:
    cam = RefractiveCamera(PINHOLE, FlatPortHousing(distances=(0.02, 0.01), indices=(1.0, 1.49, 1.333)),
                           np.eye(3), np.array([0.0, 0.0, HEIGHT - 0.01]), FlatInterface.water_surface(height=HEIGHT))
    proj = cam.project(np.array([[0.0, 0.0, 1.0], [0.3, 0.1, 1.0]]))
    assert not proj.valid.any() and np.all(np.isnan(proj.pixels))
    assert not cam.backproject(np.array([[640.0, 480.0]])).valid.any()


def test_invalid_points_do_not_disturb_valid_ones_in_a_batch() -> None:
    rng = np.random.default_rng(10)
    cam, truth = random_rig(rng)
    pts, _ = points_seen(rng, truth, 30)
    bad = np.array([cam.t_rig_cam + [0, 0, 0.05], [np.nan, 0.0, 1.0], cam.t_rig_cam + [0, 0, -1.0]])
    mixed = np.concatenate([pts[:10], bad, pts[10:]])
    alone = cam.project(pts, jacobian=True)
    together = cam.project(mixed, jacobian=True)
    keep = np.ones(len(mixed), dtype=bool)
    keep[10:13] = False
    assert together.valid.tolist() == keep.tolist()
    assert np.all(np.isnan(together.pixels[~keep]))
    assert np.abs(together.pixels[keep] - alone.pixels).max() < 1e-9
    np.testing.assert_allclose(together.jacobian[keep], alone.jacobian, rtol=1e-9, atol=1e-9)
    assert np.abs(together.pixels[keep] - truth.to_pixels(truth.project(pts))).max() < 1e-6


def test_in_image_flags_points_outside_the_sensor() -> None:
    cam = RefractiveCamera(PINHOLE, FlatPortHousing(distances=(0.02, 0.01), indices=(1.0, 1.49, 1.333)),
                           np.eye(3), np.array([0.0, 0.0, -0.2]), FlatInterface.water_surface(height=HEIGHT))
    u = np.array([[640.0, 480.0], [10.0, 10.0], [1270.0, 950.0]])
    pts = cam.backproject(u).point_at_height(1.0, ZENITH)
    pts = np.concatenate([pts, [[2.0, 0.0, 1.0], [0.0, -1.5, 1.0]]])  # outside the field of view
    proj = cam.project(pts)
    assert proj.valid.all()
    assert proj.in_image.tolist() == [True, True, True, False, False]
    assert proj.pixels[3, 0] > W and proj.pixels[4, 1] < 0


def test_batch_shapes_are_preserved() -> None:
    rng = np.random.default_rng(11)
    cam, truth = random_rig(rng)
    pts, _ = points_seen(rng, truth, 24)
    proj = cam.project(pts.reshape(2, 3, 4, 3), jacobian=True)
    assert proj.pixels.shape == (2, 3, 4, 2) and proj.valid.shape == (2, 3, 4)
    assert proj.jacobian.shape == (2, 3, 4, 2, 3)
    np.testing.assert_allclose(proj.pixels.reshape(-1, 2), cam.project(pts).pixels, atol=1e-12)
    rays = cam.backproject(proj.pixels)
    assert rays.origins.shape == (2, 3, 4, 3) and rays.valid.shape == (2, 3, 4)


def test_depth_and_axis() -> None:
    rot = rotation(np.array([0.0, 1.0, 0.0]), np.deg2rad(10.0))
    port = np.array([0.0, 0.05, 1.0])
    cam = RefractiveCamera(PINHOLE, FlatPortHousing(normal=port), rot, np.array([1.0, 2.0, -0.25]),
                           FlatInterface.water_surface(height=HEIGHT))
    assert abs(cam.depth - 0.4) < 1e-15
    np.testing.assert_allclose(cam.axis_rig, rot @ (port / np.linalg.norm(port)), atol=1e-15)


# ------------------------------------------------------------------ parameter validation
def _kwargs(**over: object) -> dict:
    kw = dict(lens=PINHOLE, housing=FlatPortHousing(), R_rig_cam=np.eye(3), t_rig_cam=np.array([0.0, 0.0, -0.2]),
              interface=FlatInterface.water_surface(height=HEIGHT))
    kw.update(over)
    return kw


@pytest.mark.parametrize('over, pattern', [
    (dict(R_rig_cam=2.0 * np.eye(3)), r'R_rig_cam'),
    (dict(R_rig_cam=np.diag([1.0, 1.0, -1.0])), r'R_rig_cam'),  # a reflection
    (dict(R_rig_cam=np.eye(3) + 1e-3), r'R_rig_cam'),
    (dict(R_rig_cam=np.eye(2)), r'R_rig_cam'),
    (dict(t_rig_cam=np.array([0.0, np.nan, 0.0])), r't_rig_cam'),
    (dict(t_rig_cam=np.array([0.0, 0.0])), r't_rig_cam'),
    (dict(interface=FlatInterface.water_surface(height=HEIGHT, mu_water=1.34)), r'housing.*interface'),
    (dict(housing=FlatPortHousing.none(1.0)), r'housing.*interface'),
])
def test_invalid_parameters_raise_naming_the_parameter(over: dict, pattern: str) -> None:
    with pytest.raises((ValueError, GeometryError), match=pattern):
        RefractiveCamera(**_kwargs(**over))


@pytest.mark.parametrize('centre', [[0.0, 0.0, 1.0], [0.0, 0.0, HEIGHT]], ids=['above', 'on_surface'])
def test_camera_not_below_the_surface_raises_naming_t_rig_cam(centre: list) -> None:
    with pytest.raises((ValueError, GeometryError), match=r't_rig_cam'):
        RefractiveCamera(**_kwargs(t_rig_cam=np.array(centre)))


def test_parameters_are_stored_read_only() -> None:
    cam = RefractiveCamera(**_kwargs())
    with pytest.raises(ValueError):
        cam.R_rig_cam[0, 0] = 2.0
    with pytest.raises(ValueError):
        cam.t_rig_cam[0] = 2.0

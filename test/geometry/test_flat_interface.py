"""The flat water-air interface (Alterman et al. 2017 §2.2 eq. 9-11) and FlatInterface.solve_path."""
from __future__ import annotations

import numpy as np
import pytest
from raytrace_truth import refraction_point, tilted_axis

from wavy_triangulation.geometry.flat_interface import FlatInterface
from wavy_triangulation.geometry.flat_port import FlatPortHousing
from wavy_triangulation.geometry.lens import LensModel
from wavy_triangulation.geometry.refractive_camera import RefractiveCamera
from wavy_triangulation.errors import GeometryError

MU_W = 1.333
HEIGHT = 0.15
CRITICAL = np.arcsin(1.0 / MU_W)


def alterman_eq9(v_w: np.ndarray, n: float = MU_W) -> np.ndarray:
    """v_a = n v_w + Z [sqrt(1 - n^2 + n^2 (v_w.Z)^2) - n v_w.Z]  (Alterman 2017 eq. 9)."""
    vz = v_w[..., 2]
    return n * v_w + np.array([0.0, 0.0, 1.0]) * (np.sqrt(1 - n * n + n * n * vz * vz) - n * vz)[..., None]


def bare_camera(f: float, centre: tuple[float, float, float] = (0.3, -0.2, -0.4)) -> RefractiveCamera:
    lens = LensModel.pinhole(fx=f, fy=f, cx=640.0, cy=480.0, width=1280, height=960)
    return RefractiveCamera(lens, FlatPortHousing.none(MU_W), np.eye(3), np.array(centre),
                            FlatInterface.water_surface(height=HEIGHT))


def pixel_grid(n: int = 33) -> np.ndarray:
    uu, vv = np.meshgrid(np.linspace(0.0, 1279.0, n), np.linspace(0.0, 959.0, n))
    return np.stack([uu, vv], axis=-1).reshape(-1, 2)


# ------------------------------------------------------------------ construction
@pytest.mark.parametrize('kwargs, pattern', [
    (dict(normal=np.zeros(3)), r'FlatInterface\.normal'),
    (dict(normal=np.array([np.nan, 0.0, 1.0])), r'FlatInterface\.normal'),
    (dict(offset=np.nan), r'FlatInterface\.offset'),
    (dict(mu_near=0.8), r'FlatInterface indices'),
    (dict(mu_far=np.inf), r'FlatInterface indices'),
])
def test_invalid_parameters_raise(kwargs: dict, pattern: str) -> None:
    with pytest.raises((ValueError, GeometryError), match=pattern):
        FlatInterface(**kwargs)


def test_water_surface() -> None:
    wai = FlatInterface.water_surface(height=0.25)
    np.testing.assert_array_equal(wai.normal, [0.0, 0.0, 1.0])
    assert (wai.offset, wai.mu_near, wai.mu_far) == (0.25, 1.333, 1.0)
    np.testing.assert_allclose(wai.signed_distance(np.array([[0, 0, 0.0], [1, 2, 0.25], [0, 0, 1.0]])),
                               [-0.25, 0.0, 0.75])


# ------------------------------------------------------------------ backward: Alterman eq. 9-11
def test_untilted_bare_camera_matches_alterman_eq9_and_eq11() -> None:
    cam = bare_camera(800.0)
    u = pixel_grid()
    rays = cam.backproject(u)
    assert rays.valid.all()  # a 90-degree diagonal field of view is inside Snell's window
    # eq. 6-8: the submerged line of sight of pixel x, R = identity
    x_cam = np.concatenate([(u - [640.0, 480.0]) / 800.0, np.ones((len(u), 1))], axis=-1)
    v_w = x_cam / np.linalg.norm(x_cam, axis=-1, keepdims=True)
    np.testing.assert_allclose(rays.directions, alterman_eq9(v_w), atol=1e-14)
    # eq. 11: h_w = Z_flat / v_wz; the airborne segment starts at the WAI
    z_flat = HEIGHT - (-0.4)
    np.testing.assert_allclose(rays.origins, np.array([0.3, -0.2, -0.4]) + (z_flat / v_w[:, 2])[:, None] * v_w,
                               atol=1e-14)
    # eq. 10: A = O + v_w h_w + v_a h_a at a height A_z
    a_z = 2.0
    h_a = (a_z - HEIGHT) / alterman_eq9(v_w)[:, 2]
    np.testing.assert_allclose(rays.point_at_height(a_z, np.array([0.0, 0.0, 1.0])),
                               rays.origins + h_a[:, None] * alterman_eq9(v_w), atol=1e-13)


def test_snells_window_edge_is_exactly_where_rays_stop_exiting() -> None:
    cam = bare_camera(300.0)  # wide: up to 69 degrees off the zenith, beyond the 48.6-degree window
    u = pixel_grid(61)
    rays = cam.backproject(u)
    m = (u - [640.0, 480.0]) / 300.0
    off_zenith = np.arctan(np.linalg.norm(m, axis=-1))
    inside = off_zenith < CRITICAL
    edge = np.abs(off_zenith - CRITICAL) < 1e-9
    assert inside.sum() > 100 and (~inside).sum() > 100
    assert np.array_equal(rays.valid[~edge], inside[~edge])
    assert np.all(np.isnan(rays.directions[~rays.valid])) and np.all(np.isnan(rays.origins[~rays.valid]))
    assert np.all(np.isfinite(rays.directions[rays.valid]))
    # inside the window, still eq. 9
    x_cam = np.concatenate([m, np.ones((len(u), 1))], axis=-1)
    v_w = x_cam / np.linalg.norm(x_cam, axis=-1, keepdims=True)
    ok = rays.valid
    np.testing.assert_allclose(rays.directions[ok], alterman_eq9(v_w[ok]), atol=1e-12)


def test_refract_rays_rejects_rays_that_never_reach_the_plane() -> None:
    wai = FlatInterface.water_surface(height=HEIGHT)
    origins = np.array([[0, 0, 0.0], [0, 0, 0.0], [0, 0, 0.3], [0, 0, 0.0]])
    dirs = np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, 1.0], [1.0, 0, 0]])
    pts, far, ok = wai.refract_rays(origins, dirs)
    assert ok.tolist() == [True, False, False, False]
    np.testing.assert_allclose(pts[0], [0, 0, HEIGHT])
    np.testing.assert_allclose(far[0], [0, 0, 1.0])
    assert np.all(np.isnan(pts[1:])) and np.all(np.isnan(far[1:]))


def test_refract_rays_tangents_match_finite_differences() -> None:
    rng = np.random.default_rng(3)
    wai = FlatInterface(normal=tilted_axis(rng, 10.0), offset=0.2, mu_near=1.333, mu_far=1.0)

    def ray(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o = np.stack([0.1 * theta[:, 0], -0.05 * theta[:, 1], np.zeros(len(theta))], axis=-1)
        d = np.stack([0.3 * theta[:, 0], 0.2 * theta[:, 1], np.ones(len(theta))], axis=-1)
        return o, d / np.linalg.norm(d, axis=-1, keepdims=True)

    theta = rng.uniform(-1, 1, (50, 2))
    h = 1e-6
    o, d = ray(theta)
    dos, dds = [], []
    for k in range(2):
        dt = np.zeros(2)
        dt[k] = h
        op, dp = ray(theta + dt)
        om, dm = ray(theta - dt)
        dos.append((op - om) / (2 * h))
        dds.append((dp - dm) / (2 * h))
    do, dd = np.stack(dos, -1), np.stack(dds, -1)
    pts, dpts, far, dfar, ok = wai.refract_rays_with_tangents(o, do, d, dd)
    assert ok.all()
    plain = wai.refract_rays(o, d)
    np.testing.assert_allclose(pts, plain[0], atol=0)
    np.testing.assert_allclose(far, plain[1], atol=0)
    fd_p, fd_f = [], []
    for k in range(2):
        dt = np.zeros(2)
        dt[k] = h
        pp, fp, _ = wai.refract_rays(*ray(theta + dt))
        pm, fm, _ = wai.refract_rays(*ray(theta - dt))
        fd_p.append((pp - pm) / (2 * h))
        fd_f.append((fp - fm) / (2 * h))
    np.testing.assert_allclose(dpts, np.stack(fd_p, -1), atol=1e-7)
    np.testing.assert_allclose(dfar, np.stack(fd_f, -1), atol=1e-7)


# ------------------------------------------------------------------ forward: solve_path
def _snell_residual(v: np.ndarray, s: np.ndarray, x: np.ndarray, n: np.ndarray, mu_near: float,
                    mu_far: float) -> np.ndarray:
    a = (s - v) / np.linalg.norm(s - v, axis=-1, keepdims=True)
    b = (x - s) / np.linalg.norm(x - s, axis=-1, keepdims=True)
    return mu_near * np.cross(a, n) - mu_far * np.cross(b, n)


@pytest.mark.parametrize('mu_near, mu_far', [(1.333, 1.0), (1.0, 1.333), (1.0, 1.49), (1.49, 1.333)])
def test_solve_path_matches_bisection_truth(mu_near: float, mu_far: float) -> None:
    rng = np.random.default_rng(int(100 * mu_near + 10 * mu_far))
    n = tilted_axis(rng, 30.0)
    offset = 0.37
    wai = FlatInterface(normal=n, offset=offset, mu_near=mu_near, mu_far=mu_far)
    k = 300
    lateral = rng.normal(size=(k, 3))
    lateral -= (lateral @ n)[:, None] * n
    v = offset * n - rng.uniform(0.01, 1.0, (k, 1)) * n + rng.uniform(-1, 1, (k, 1)) * lateral
    x = offset * n + rng.uniform(0.01, 3.0, (k, 1)) * n + rng.uniform(-3, 3, (k, 1)) * lateral[::-1]
    x[0] = offset * n + 1.5 * n + (v[0] - (v[0] @ n) * n)  # straight above: no lateral separation
    s, near_dir, _, valid = wai.solve_path(v, x)
    assert valid.all()
    truth = refraction_point(v, x, n, offset, mu_near, mu_far)
    np.testing.assert_allclose(s, truth, atol=1e-12)
    np.testing.assert_allclose(s @ n, offset, atol=1e-14)
    np.testing.assert_allclose(near_dir, (s - v) / np.linalg.norm(s - v, axis=-1, keepdims=True), atol=1e-12)
    assert np.abs(_snell_residual(v, s, x, n, mu_near, mu_far)).max() < 1e-11
    # the near ray refracted by the interface itself (refract_rays) goes through X
    pts, far, ok = wai.refract_rays(v, near_dir)
    assert ok.all()
    diff = x - pts
    along = np.sum(diff * far, axis=-1)
    assert np.all(along > 0)
    assert np.linalg.norm(diff - along[:, None] * far, axis=-1).max() < 1e-11


def test_air_camera_looking_down_into_water() -> None:
    """Alterman §8 reverse direction: camera in air above the WAI, points under water."""
    wai = FlatInterface(normal=np.array([0.0, 0.0, -1.0]), offset=-HEIGHT, mu_near=1.0, mu_far=MU_W)
    rng = np.random.default_rng(8)
    v = np.array([0.0, 0.0, HEIGHT + 1.2]) + np.concatenate([rng.uniform(-0.2, 0.2, (200, 2)),
                                                               np.zeros((200, 1))], axis=-1)
    x = np.concatenate([rng.uniform(-4.0, 4.0, (200, 2)), rng.uniform(HEIGHT - 2.0, HEIGHT - 0.01, (200, 1))],
                       axis=-1)
    s, near_dir, _, valid = wai.solve_path(v, x)
    assert valid.all()
    np.testing.assert_allclose(s, refraction_point(v, x, wai.normal, wai.offset, 1.0, MU_W), atol=1e-12)
    np.testing.assert_allclose(s[:, 2], HEIGHT, atol=1e-15)
    np.testing.assert_allclose(near_dir, (s - v) / np.linalg.norm(s - v, axis=-1, keepdims=True), atol=1e-12)
    # Snell's law by angles: sin(theta_air) = 1.333 sin(theta_water)
    sin_air = np.linalg.norm((s - v)[:, :2], axis=-1) / np.linalg.norm(s - v, axis=-1)
    sin_water = np.linalg.norm((x - s)[:, :2], axis=-1) / np.linalg.norm(x - s, axis=-1)
    np.testing.assert_allclose(sin_air, MU_W * sin_water, atol=1e-12)


def test_solve_path_grazing_and_far_points_converge() -> None:
    wai = FlatInterface.water_surface(height=0.0)
    v = np.zeros((4, 3)) + [0.0, 0.0, -0.2]
    x = np.array([[50.0, 0.0, 0.01], [0.0, 200.0, 0.001], [1.0, 1.0, 1e-6], [0.1, -0.1, 0.0]])
    s, _, _, valid = wai.solve_path(v, x)
    assert valid.all()
    np.testing.assert_allclose(s, refraction_point(v, x, wai.normal, 0.0, MU_W, 1.0), atol=1e-10)
    # all these water rays are at (nearly) the edge of Snell's window
    sin_w = np.linalg.norm(s[:, :2] - v[:, :2], axis=-1) / np.linalg.norm(s - v, axis=-1)
    assert np.all(sin_w < 1 / MU_W + 1e-12) and np.all(sin_w[:3] > 0.74)


def test_solve_path_point_on_the_plane_outside_snells_window() -> None:
    wai = FlatInterface.water_surface(height=0.0)
    v = np.array([[0.0, 0.0, -0.2]])
    x = np.array([[3.0, -4.0, 0.0]])  # on the WAI, 5 m away: far beyond h tan(48.6 deg) = 0.227 m
    s, d, _, valid = wai.solve_path(v, x)
    # either flagged, or the grazing limit of X -> the plane (the bisection truth)
    if valid[0]:
        np.testing.assert_allclose(s, refraction_point(v, x, wai.normal, 0.0, MU_W, 1.0), atol=1e-9)
    else:
        assert np.all(np.isnan(s)) and np.all(np.isnan(d))


def test_solve_path_flags_points_on_the_wrong_side() -> None:
    wai = FlatInterface.water_surface(height=0.0)
    v = np.array([[0, 0, -0.2], [0, 0, 0.1], [0, 0, 0.0], [0, 0, -0.2]])
    x = np.array([[0.5, 0, 1.0], [0.5, 0, 1.0], [0.5, 0, 1.0], [0.5, 0, -0.1]])
    s, d, _, valid = wai.solve_path(v, x)
    assert valid.tolist() == [True, False, False, False]
    assert np.all(np.isnan(s[1:])) and np.all(np.isnan(d[1:]))


def test_lateral_solve_closes_the_path() -> None:
    rng = np.random.default_rng(5)
    h = rng.uniform(0.01, 1.0, 200)
    big_h = rng.uniform(0.0, 3.0, 200)
    rho = rng.uniform(0.0, 5.0, 200)
    for mu_near, mu_far in [(1.333, 1.0), (1.0, 1.333)]:
        wai = FlatInterface(mu_near=mu_near, mu_far=mu_far)
        _, s = wai.lateral_solve(h, big_h, rho)
        v = np.stack([np.zeros(200), np.zeros(200), -h], axis=-1)
        x = np.stack([rho, np.zeros(200), big_h], axis=-1)
        truth = refraction_point(v, x, np.array([0.0, 0.0, 1.0]), 0.0, mu_near, mu_far)
        np.testing.assert_allclose(s, truth[:, 0], atol=1e-12)

"""True distorted pixels: the traced ray of the returned pixel passes through the point."""
from __future__ import annotations

import numpy as np

from wavy_triangulation.estimation.synthetic_tracks import pool_rig, random_points
from wavy_triangulation.sim.distorted_projection import project_through_surface
from wavy_triangulation.sim.ray_tracer import FlatSurface, trace_camera

CAMS = pool_rig(tilt_deg=5.0)


class Ripple:
    """A single travelling sinusoid, eta = A sin(k x - w t) (slopes analytic)."""

    def __init__(self, amp: float = 0.004, wavelength: float = 0.12, omega: float = 6.0) -> None:
        self.a, self.k, self.w = amp, 2 * np.pi / wavelength, omega

    def height(self, x, y, t):
        return self.a * np.sin(self.k * x - self.w * t) + 0.0 * y

    def slopes(self, x, y, t):
        return self.a * self.k * np.cos(self.k * x - self.w * t) + 0.0 * y, np.zeros(np.broadcast(x, y).shape)


def test_flat_surface_gives_x_flat() -> None:
    pts = random_points(np.random.default_rng(0), CAMS, 30)
    for cam in CAMS:
        u, ok = project_through_surface(cam, FlatSurface(), 0.0, pts)
        assert ok.all()
        np.testing.assert_allclose(u, cam.project(pts).pixels, atol=1e-6)


def test_rippled_surface_pixel_sees_the_point() -> None:
    pts = random_points(np.random.default_rng(1), CAMS, 40)
    surf = Ripple()
    for cam in CAMS:
        u, ok = project_through_surface(cam, surf, 0.3, pts)
        assert ok.mean() > 0.9
        rays = trace_camera(cam, u[ok], surf, 0.3)
        d = np.cross(pts[ok] - rays.origins, rays.directions)
        assert np.linalg.norm(d, axis=-1).max() < 1e-8  # the traced ray passes through the point
        shift = np.linalg.norm(u[ok] - cam.project(pts[ok]).pixels, axis=-1)
        assert shift.mean() > 1.0  # and the ripple really displaced the image


def test_points_seen_inverts_the_true_distorted_projection() -> None:
    from wavy_triangulation.sim.pixel_truth import points_seen
    from wavy_triangulation.sim.scenario import load_scenario

    sc = load_scenario('pool')
    target = sc.scene.targets[0]
    a, b = np.meshgrid(np.linspace(-0.3, 0.3, 4), np.linspace(-0.3, 0.3, 4))
    pts = target.center + a.reshape(-1, 1) * target.u_axis + b.reshape(-1, 1) * target.v_axis
    t = sc.frame_time(3)
    for cam in sc.cameras:
        px, ok = project_through_surface(cam, sc.surface, t, pts)
        back = points_seen(cam, sc.surface, t, sc.scene, px)
        assert ok.all() and np.abs(back - pts).max() < 1e-5  # metres
    sky = points_seen(sc.cameras[0], sc.surface, t, sc.scene, np.array([[1.0, 1.0], [np.nan, 3.0]]))
    assert np.isnan(sky[1]).all()

"""Ray tracing through the wavy surface: flat and tilted-plane surfaces against closed forms."""
from __future__ import annotations

import numpy as np

from wavy_triangulation.estimation.synthetic_tracks import pool_rig
from wavy_triangulation.geometry.snell import refract
from wavy_triangulation.sim.ray_tracer import FlatSurface, intersect_surface, trace_camera

CAMS = pool_rig(tilt_deg=10.0)
PIXELS = np.stack(np.meshgrid(np.linspace(0, 639, 17), np.linspace(0, 479, 13)), axis=-1).reshape(-1, 2)


class TiltedPlane:
    """eta = a x + b y + c: a plane, so the crossing and the refraction have closed forms."""

    def __init__(self, a: float, b: float, c: float) -> None:
        self.a, self.b, self.c = a, b, c

    def height(self, x, y, t):
        return self.a * x + self.b * y + self.c + 0.0 * t

    def slopes(self, x, y, t):
        shape = np.broadcast(x, y).shape
        return np.full(shape, self.a), np.full(shape, self.b)


def test_flat_surface_reproduces_the_flat_wai_model() -> None:
    for cam in CAMS:
        traced = trace_camera(cam, PIXELS, FlatSurface(), 0.0)
        flat = cam.backproject(PIXELS)
        np.testing.assert_array_equal(traced.valid, flat.valid)
        ok = flat.valid
        np.testing.assert_allclose(traced.origins[ok], flat.origins[ok], atol=1e-12)
        np.testing.assert_allclose(traced.directions[ok], flat.directions[ok], atol=1e-12)


def test_tilted_plane_surface_matches_the_closed_form() -> None:
    surf = TiltedPlane(0.12, -0.07, 0.004)
    cam = CAMS[0]
    traced = trace_camera(cam, PIXELS, surf, 0.0)
    o, d, ok = cam.water_rays(cam.lens.pixel_to_ray(PIXELS))
    # plane n.X = c0 with n = (-a, -b, 1), c0 = h0 + c
    n = np.array([-surf.a, -surf.b, 1.0])
    c0 = cam.interface.offset + surf.c
    s = (c0 - o @ n) / (d @ n)
    points = o + s[:, None] * d
    air, tir_ok = refract(d, n / np.linalg.norm(n), cam.interface.mu_near, cam.interface.mu_far)
    expect = ok & tir_ok
    np.testing.assert_array_equal(traced.valid, expect)
    np.testing.assert_allclose(traced.origins[expect], points[expect], atol=1e-9)
    np.testing.assert_allclose(traced.directions[expect], air[expect], atol=1e-12)


def test_rays_pointing_down_or_nan_are_invalid() -> None:
    o = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.6, 0.8], [0.0, 0.0, 1.0]])
    pts, ok = intersect_surface(o, d, FlatSurface(), 0.0, 0.15)
    assert ok.tolist() == [False, True, False]
    np.testing.assert_allclose(pts[1], [0.0, 0.1125, 0.15])

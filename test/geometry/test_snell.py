"""Vector Snell refraction (``wavy_triangulation.geometry.snell``) against scalar Snell's law."""
from __future__ import annotations

import numpy as np
import pytest
from raytrace_truth import refract_scalar

from wavy_triangulation.geometry.snell import refract, refract_with_tangents

MU_W = 1.333
CRITICAL = np.arcsin(1.0 / MU_W)  # water -> air, 48.6 degrees


def direction(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def direction_tangents(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """d direction / d(theta, phi), (..., 3, 2), analytic."""
    d_theta = np.stack([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), -np.sin(theta)], axis=-1)
    d_phi = np.stack([-np.sin(theta) * np.sin(phi), np.sin(theta) * np.cos(phi), np.zeros_like(theta)], axis=-1)
    return np.stack([d_theta, d_phi], axis=-1)


def random_units(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.mark.parametrize('mu_in, mu_out', [(1.0, 1.333), (1.333, 1.0), (1.0, 1.49), (1.49, 1.333)])
def test_normal_incidence_is_unchanged(mu_in: float, mu_out: float) -> None:
    n = np.array([0.3, -0.2, 0.9])
    n /= np.linalg.norm(n)
    for sign in (1.0, -1.0):
        out, ok = refract(sign * n, n, mu_in, mu_out)
        assert ok
        np.testing.assert_allclose(out, sign * n, atol=1e-15)


def test_45_degrees_air_to_water_closed_form() -> None:
    d = np.array([np.sqrt(0.5), 0.0, np.sqrt(0.5)])
    out, ok = refract(d, np.array([0.0, 0.0, 1.0]), 1.0, MU_W)
    assert ok
    theta_w = np.arcsin(np.sin(np.pi / 4) / MU_W)  # scalar Snell: 32.037 degrees
    assert abs(np.degrees(theta_w) - 32.0367) < 1e-4
    np.testing.assert_allclose(out, [np.sin(theta_w), 0.0, np.cos(theta_w)], atol=1e-15)
    # and back out again: water -> air restores 45 degrees
    back, ok = refract(out, np.array([0.0, 0.0, 1.0]), MU_W, 1.0)
    assert ok
    np.testing.assert_allclose(back, d, atol=1e-15)


def test_random_rays_match_scalar_snell() -> None:
    rng = np.random.default_rng(11)
    d = random_units(rng, 500)
    n = random_units(rng, 500)
    for mu_in, mu_out in [(1.0, 1.333), (1.333, 1.0), (1.49, 1.0), (1.2, 1.7)]:
        out, ok = refract(d, n, mu_in, mu_out)
        truth = refract_scalar(d, n, mu_in, mu_out)
        t_ok = np.all(np.isfinite(truth), axis=-1)
        cos_in = np.abs(np.sum(d * n, axis=-1))
        near_edge = np.abs((mu_in / mu_out) ** 2 * (1 - cos_in ** 2) - 1.0) < 1e-9
        assert np.array_equal(ok[~near_edge], t_ok[~near_edge])
        np.testing.assert_allclose(out[ok], truth[ok], atol=1e-12)
        assert np.all(np.isnan(out[~ok]))
        # vector form of Snell's law (Alterman eq. 3): mu_in v_in x N = mu_out v_out x N, and |v_out| = 1
        np.testing.assert_allclose(mu_in * np.cross(d[ok], n[ok]), mu_out * np.cross(out[ok], n[ok]), atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(out[ok], axis=-1), 1.0, atol=1e-14)


def test_normal_orientation_does_not_matter() -> None:
    rng = np.random.default_rng(12)
    d = random_units(rng, 200)
    n = random_units(rng, 200)
    a, ok_a = refract(d, n, 1.0, 1.49)
    b, ok_b = refract(d, -n, 1.0, 1.49)
    assert ok_a.all() and np.array_equal(ok_a, ok_b)
    np.testing.assert_allclose(a, b, atol=1e-15)
    # the refracted ray keeps the side of propagation
    assert np.all(np.sign(np.sum(a * n, -1)) == np.sign(np.sum(d * n, -1)))


def test_per_ray_normals_broadcast() -> None:
    rng = np.random.default_rng(13)
    d = random_units(rng, 50).reshape(5, 10, 3)
    n = random_units(rng, 50).reshape(5, 10, 3)
    out, ok = refract(d, n, 1.0, MU_W)
    assert out.shape == (5, 10, 3) and ok.shape == (5, 10)
    for i in range(5):
        for j in range(10):
            single, _ = refract(d[i, j], n[i, j], 1.0, MU_W)
            np.testing.assert_allclose(out[i, j], single, atol=0)


@pytest.mark.parametrize('degrees, expect_valid', [
    (48.0, True), (48.5, True), (48.7, False), (60.0, False), (89.0, False)])
def test_total_internal_reflection_water_to_air(degrees: float, expect_valid: bool) -> None:
    theta = np.deg2rad(degrees)
    out, ok = refract(direction(np.array(theta), np.array(0.4)), np.array([0.0, 0.0, 1.0]), MU_W, 1.0)
    assert bool(ok) is expect_valid
    if expect_valid:
        assert np.all(np.isfinite(out))
        assert abs(np.arccos(out[2]) - np.arcsin(MU_W * np.sin(theta))) < 1e-12
    else:
        assert np.all(np.isnan(out))


def test_total_internal_reflection_just_around_the_critical_angle() -> None:
    eps = np.array([-1e-7, -1e-9, 1e-9, 1e-7])
    theta = CRITICAL + eps
    out, ok = refract(direction(theta, np.zeros(4)), np.array([0.0, 0.0, -1.0]), MU_W, 1.0)
    assert ok.tolist() == [True, True, False, False]
    assert np.all(np.isnan(out[~ok]))
    # just inside, the air ray is almost grazing (sin(theta_a) -> 1)
    assert np.all(out[ok, 2] < 1e-3) and np.all(out[ok, 2] > 0)


def test_grazing_incidence_is_flagged() -> None:
    out, ok = refract(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), 1.0, MU_W)
    assert not ok and np.all(np.isnan(out))


def test_tangents_match_finite_differences() -> None:
    rng = np.random.default_rng(14)
    theta = rng.uniform(0.0, 1.2, 100)
    phi = rng.uniform(0.0, 2 * np.pi, 100)
    for normal in (np.array([0.0, 0.0, 1.0]), np.array([0.2, -0.1, -0.97])):
        normal = normal / np.linalg.norm(normal)
        for mu_in, mu_out in [(1.0, 1.49), (1.49, 1.333), (1.333, 1.0)]:
            d = direction(theta, phi)
            out, dout, ok = refract_with_tangents(d, direction_tangents(theta, phi), normal, mu_in, mu_out)
            ref, ok_ref = refract(d, normal, mu_in, mu_out)
            assert np.array_equal(ok, ok_ref)
            np.testing.assert_allclose(out[ok], ref[ok], atol=0)
            h = 1e-6
            fd = np.stack([
                (refract(direction(theta + h, phi), normal, mu_in, mu_out)[0]
                 - refract(direction(theta - h, phi), normal, mu_in, mu_out)[0]) / (2 * h),
                (refract(direction(theta, phi + h), normal, mu_in, mu_out)[0]
                 - refract(direction(theta, phi - h), normal, mu_in, mu_out)[0]) / (2 * h)], axis=-1)
            # stay away from the critical angle, where the derivative blows up
            safe = ok & np.all(np.isfinite(fd), axis=(-1, -2))
            cos_in = np.abs(d @ normal)
            safe &= (mu_in / mu_out) ** 2 * (1 - cos_in ** 2) < 0.98
            assert safe.sum() > 50
            np.testing.assert_allclose(dout[safe], fd[safe], atol=1e-7)

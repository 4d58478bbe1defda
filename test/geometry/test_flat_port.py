"""FlatPortHousing (Agrawal et al. 2012 §2-3) against the from-scratch tracer in raytrace_truth."""
from __future__ import annotations

import numpy as np
import pytest
from raytrace_truth import (
    PortStack,
    point_line_distance,
    random_rays_in_fov,
    tilted_axis,
)

from wavy_triangulation.geometry.flat_port import FlatPortHousing
from wavy_triangulation.errors import GeometryError

STACKS = {
    'case1_air_water': ((0.02,), (1.0, 1.333)),
    'case2_air_glass_air': ((0.02, 0.01), (1.0, 1.49, 1.0)),
    'case3_air_glass_water': ((0.015, 0.008), (1.0, 1.49, 1.333)),
    'four_layers': ((0.01, 0.006, 0.004, 0.003), (1.0, 1.49, 1.2, 1.6, 1.333)),
    'water_camera_air_gap': ((0.01, 0.005), (1.333, 1.0, 1.333)),
}


def make(name: str, axis: np.ndarray) -> tuple[FlatPortHousing, PortStack]:
    dist, idx = STACKS[name]
    return FlatPortHousing(normal=axis, distances=dist, indices=idx), PortStack(axis, dist, idx)


# ------------------------------------------------------------------ parameter validation
@pytest.mark.parametrize('kwargs, pattern', [
    (dict(distances=(0.01, -0.002), indices=(1.0, 1.49, 1.333)), r'FlatPortHousing\.distances'),
    (dict(distances=(0.0,), indices=(1.0, 1.333)), r'FlatPortHousing\.distances'),
    (dict(distances=(0.01, np.inf), indices=(1.0, 1.49, 1.333)), r'FlatPortHousing\.distances'),
    (dict(distances=(0.01, 0.01), indices=(1.0, 0.9, 1.333)), r'FlatPortHousing\.indices'),
    (dict(distances=(0.01,), indices=(1.0, np.nan)), r'FlatPortHousing\.indices'),
    (dict(normal=np.zeros(3)), r'FlatPortHousing\.normal'),
    (dict(normal=np.array([0.0, np.nan, 1.0])), r'FlatPortHousing\.normal'),
    (dict(normal=np.array([0.0, 1.0])), r'FlatPortHousing\.normal'),
    (dict(distances=(0.01, 0.01), indices=(1.0, 1.333)), r'FlatPortHousing\.indices'),
    (dict(distances=(0.01,), indices=(1.0, 1.49, 1.333)), r'FlatPortHousing\.indices'),
    (dict(distances=(), indices=(1.0, 1.333)), r'FlatPortHousing\.indices'),
])
def test_invalid_parameters_raise_naming_the_parameter(kwargs: dict, pattern: str) -> None:
    with pytest.raises((ValueError, GeometryError), match=pattern):
        FlatPortHousing(**kwargs)


def test_normal_is_normalised_and_read_only() -> None:
    h = FlatPortHousing(normal=np.array([0.0, 0.0, 2.0]))
    np.testing.assert_array_equal(h.normal, [0.0, 0.0, 1.0])
    with pytest.raises(ValueError):
        h.normal[0] = 1.0


# ------------------------------------------------------------------ back-projection
@pytest.mark.parametrize('name', sorted(STACKS))
def test_backproject_matches_ray_trace(name: str) -> None:
    rng = np.random.default_rng(sum(map(ord, name)))
    axis = tilted_axis(rng, 5.0)
    housing, truth = make(name, axis)
    rays = random_rays_in_fov(rng, 300, half_diag_deg=45.0)
    o, d, ok = housing.backproject(rays)
    o_t, d_t = truth.trace(rays)
    ok_t = np.all(np.isfinite(d_t), axis=-1)
    assert np.array_equal(ok, ok_t)
    assert ok.sum() > 100
    np.testing.assert_allclose(o[ok], o_t[ok], atol=1e-15)
    np.testing.assert_allclose(d[ok], d_t[ok], atol=1e-14)
    assert np.all(np.isnan(o[~ok])) and np.all(np.isnan(d[~ok]))
    # the exit point is on the outer surface n.X = D
    np.testing.assert_allclose(o[ok] @ axis, housing.total_thickness, atol=1e-15)


def test_water_camera_behind_air_gap_reflects_wide_rays() -> None:
    # mu_0 = 1.333 -> air: rays beyond asin(1/1.333) from the axis are totally reflected.
    housing = FlatPortHousing(distances=(0.01, 0.005), indices=(1.333, 1.0, 1.333))
    crit = np.arcsin(1.0 / 1.333)
    theta = np.array([crit - 1e-6, crit + 1e-6, 1.2])
    rays = np.stack([np.sin(theta), np.zeros(3), np.cos(theta)], axis=-1)
    o, d, ok = housing.backproject(rays)
    assert ok.tolist() == [True, False, False]
    assert np.all(np.isnan(o[1:])) and np.all(np.isnan(d[1:]))


def test_rays_pointing_away_from_the_port_are_invalid() -> None:
    housing = FlatPortHousing(normal=np.array([0.05, 0.0, 1.0]))
    rays = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, -0.05 * 1.0000001], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    o, d, ok = housing.backproject(rays)
    assert ok.tolist() == [False, False, False, True]
    assert np.all(np.isnan(o[:3])) and np.all(np.isnan(d[:3]))


@pytest.mark.parametrize('num_layers', [1, 2, 3])
def test_all_indices_one_is_a_pinhole(num_layers: int) -> None:
    rng = np.random.default_rng(num_layers)
    axis = tilted_axis(rng, 5.0)
    dist = tuple(rng.uniform(0.002, 0.02, num_layers))
    housing = FlatPortHousing(normal=axis, distances=dist, indices=(1.0,) * (num_layers + 1))
    rays = random_rays_in_fov(rng, 200)
    o, d, ok = housing.backproject(rays)
    assert ok.all()
    np.testing.assert_allclose(d, rays, atol=1e-15)
    # the exit point lies on the camera ray, on the outer surface
    np.testing.assert_allclose(o, rays * (sum(dist) / (rays @ axis))[:, None], atol=1e-15)


def test_no_housing_passes_rays_through() -> None:
    housing = FlatPortHousing.none(1.333)
    assert housing.num_layers == 0 and housing.total_thickness == 0.0
    rays = random_rays_in_fov(np.random.default_rng(5), 50)
    o, d, ok = housing.backproject(rays)
    assert ok.all()
    np.testing.assert_array_equal(o, 0.0)
    np.testing.assert_allclose(d, rays, atol=0)


def test_single_interface_constructor() -> None:
    h = FlatPortHousing.single_interface(d0=0.03, mu_in=1.0, mu_out=1.34, normal=(0.0, 0.1, 1.0))
    assert h.distances == (0.03,) and h.indices == (1.0, 1.34)
    np.testing.assert_allclose(np.linalg.norm(h.normal), 1.0)


def test_backproject_tangents_match_finite_differences() -> None:
    rng = np.random.default_rng(21)
    housing, _ = make('four_layers', tilted_axis(rng, 5.0))
    m = rng.uniform(-0.6, 0.6, (100, 2))

    def rays_of(mm: np.ndarray) -> np.ndarray:
        q = np.concatenate([mm, np.ones((len(mm), 1))], axis=-1)
        return q / np.linalg.norm(q, axis=-1, keepdims=True)

    h = 1e-6
    tang = np.stack([(rays_of(m + [h, 0]) - rays_of(m - [h, 0])) / (2 * h),
                     (rays_of(m + [0, h]) - rays_of(m - [0, h])) / (2 * h)], axis=-1)
    o, do, d, dd, ok = housing.backproject_with_tangents(rays_of(m), tang)
    assert ok.all()
    plain = housing.backproject(rays_of(m))
    np.testing.assert_allclose(o, plain[0], atol=1e-17)
    np.testing.assert_allclose(d, plain[1], atol=1e-16)
    fd_o, fd_d = [], []
    for k in range(2):
        dm = np.zeros(2)
        dm[k] = h
        op, dp, _ = housing.backproject(rays_of(m + dm))
        om, dmn, _ = housing.backproject(rays_of(m - dm))
        fd_o.append((op - om) / (2 * h))
        fd_d.append((dp - dmn) / (2 * h))
    np.testing.assert_allclose(do, np.stack(fd_o, -1), atol=1e-8)
    np.testing.assert_allclose(dd, np.stack(fd_d, -1), atol=1e-7)


# ------------------------------------------------------------------ POR maps of the Snell invariant
@pytest.mark.parametrize('name', sorted(STACKS))
def test_radial_offset_and_axis_crossing_match_traced_rays(name: str) -> None:
    rng = np.random.default_rng(3 + len(name))
    axis = tilted_axis(rng, 5.0)
    housing, truth = make(name, axis)
    mu0 = housing.indices[0]
    p = np.linspace(0.0, 0.999 * min(housing.indices), 60)[1:]
    # camera rays with invariant p = mu_0 sin(theta_0), in random azimuths around the axis
    helper = np.cross(axis, [1.0, 0.0, 0.0])
    helper /= np.linalg.norm(helper)
    az = rng.uniform(0, 2 * np.pi, p.size)
    e_r = np.cos(az)[:, None] * helper + np.sin(az)[:, None] * np.cross(axis, helper)
    s0 = p / mu0
    rays = s0[:, None] * e_r + np.sqrt(1 - s0 ** 2)[:, None] * axis
    o, d = truth.trace(rays)
    assert np.all(np.isfinite(o))
    axial_o = o @ axis
    r_traced = np.linalg.norm(o - axial_o[:, None] * axis, axis=-1)
    np.testing.assert_allclose(housing.radial_offset(p), r_traced, rtol=1e-12, atol=1e-15)
    # extend the outer ray backwards to the axis: radial(o) + tau radial(d) = 0
    rad_d = np.linalg.norm(d - (d @ axis)[:, None] * axis, axis=-1)
    tau = -r_traced / rad_d
    crossing_point = o + tau[:, None] * d
    np.testing.assert_allclose(np.linalg.norm(crossing_point - (crossing_point @ axis)[:, None] * axis, axis=-1),
                               0.0, atol=1e-12)
    np.testing.assert_allclose(housing.axis_crossing(p), crossing_point @ axis, rtol=1e-10, atol=1e-12)
    # paraxial limit
    z_small = (truth.trace((1e-5 / mu0) * e_r[:1] + np.sqrt(1 - (1e-5 / mu0) ** 2) * axis))
    o1, d1 = z_small
    r1 = np.linalg.norm(o1 - (o1 @ axis)[:, None] * axis, axis=-1)
    rd1 = np.linalg.norm(d1 - (d1 @ axis)[:, None] * axis, axis=-1)
    z_par = float(((o1 - (r1 / rd1)[:, None] * d1) @ axis)[0])
    assert abs(housing.paraxial_axis_crossing() - z_par) < 1e-9
    assert abs(housing.axis_crossing(np.array(0.0)) - housing.paraxial_axis_crossing()) < 1e-15


@pytest.mark.parametrize('name', sorted(STACKS))
def test_radial_reach_matches_trace_and_its_slope(name: str) -> None:
    rng = np.random.default_rng(7 + len(name))
    housing, truth = make(name, tilted_axis(rng, 5.0))
    theta_max = truth.theta_max()
    theta = np.linspace(0.0, 0.98 * min(theta_max, 1.2), 50)
    u_y = housing.total_thickness + rng.uniform(0.1, 2.0, theta.size)
    reach, slope = housing.radial_reach(np.tan(theta), u_y)
    np.testing.assert_allclose(reach, truth.reach(theta, u_y), rtol=1e-12, atol=1e-15)
    h = 1e-7
    fd = (housing.radial_reach(np.tan(theta) + h, u_y)[0] - housing.radial_reach(np.tan(theta) - h, u_y)[0]) / (2 * h)
    np.testing.assert_allclose(slope, fd, rtol=1e-6)


def test_por_coordinates_and_camera_ray() -> None:
    rng = np.random.default_rng(8)
    axis = tilted_axis(rng, 5.0)
    housing = FlatPortHousing(normal=axis)
    pts = rng.normal(size=(100, 3)) + [0, 0, 2]
    pts[0] = 1.7 * axis  # on the axis
    u_x, u_y, e_r = housing.por_coordinates(pts)
    np.testing.assert_allclose(u_y[:, None] * axis + u_x[:, None] * e_r, pts, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(e_r, axis=-1), 1.0, atol=1e-15)
    np.testing.assert_allclose(e_r @ axis, 0.0, atol=1e-14)
    assert u_x[0] < 1e-15 and np.all(u_x >= 0)
    s = rng.uniform(0, 0.99, 100)
    ray = housing.camera_ray(s, e_r)
    np.testing.assert_allclose(np.linalg.norm(ray, axis=-1), 1.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(np.cross(ray, axis), axis=-1), s, atol=1e-15)


def test_forward_points_lie_on_backprojected_rays() -> None:
    """The truth's own consistency: rays found by bisection, traced back, pass through the points."""
    rng = np.random.default_rng(9)
    housing, truth = make('four_layers', tilted_axis(rng, 5.0))
    rays = random_rays_in_fov(rng, 200)
    o, d = truth.trace(rays)
    pts = o + rng.uniform(0.2, 3.0, (200, 1)) * d
    found = truth.project(pts)
    np.testing.assert_allclose(found, rays, atol=1e-13)
    o2, d2, ok = housing.backproject(found)
    assert ok.all()
    assert point_line_distance(pts, o2, d2).max() < 1e-12

"""Forward projection through a flat port, three ways, against the bisection truth.

``afp_project`` (Agrawal 2012 §5 polynomials), ``varifocal_project`` (pixel-wise
varifocal model §4) and ``newton_project`` (Gauss-Newton on back-projection)
must agree with each other and with ``raytrace_truth.PortStack.project`` (an
independent bisection on the camera-ray angle) to 1e-6 px at f = 800 px.
The Case-1/2/3 AFP polynomials are re-derived here with sympy.
"""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from raytrace_truth import (
    PortStack,
    point_line_distance,
    random_rays_in_fov,
    tilted_axis,
)

from wavy_triangulation.geometry.agrawal_afp import (
    WarmAfp,
    afp_case,
    afp_polynomial,
    afp_project,
)
from wavy_triangulation.geometry.flat_port import FlatPortHousing
from wavy_triangulation.geometry.housing_newton import newton_project
from wavy_triangulation.geometry.varifocal import VarifocalTable, varifocal_project
from wavy_triangulation.errors import GeometryError

F_PX = 800.0
TOL_PX = 1e-6

CASES = {
    'case1_air_water': ((0.02,), (1.0, 1.333)),
    'case1_thin_port': ((0.005,), (1.0, 1.333)),
    'case2_air_glass_air': ((0.02, 0.01), (1.0, 1.49, 1.0)),
    'case2_water_glass_water': ((0.03, 0.012), (1.333, 1.52, 1.333)),
    'case3_air_glass_water': ((0.015, 0.008), (1.0, 1.49, 1.333)),
    'case3_thick_glass': ((0.005, 0.03), (1.0, 1.52, 1.34)),
}
MULTI = {
    'three_layers': ((0.012, 0.006, 0.004), (1.0, 1.49, 1.2, 1.333)),
    'four_layers': ((0.01, 0.005, 0.004, 0.003), (1.0, 1.52, 1.33, 1.6, 1.333)),
}


def pixels(rays: np.ndarray) -> np.ndarray:
    """Pinhole f = 800 px (principal point at the origin) of camera-frame rays."""
    return F_PX * rays[..., :2] / rays[..., 2:3]


def setup(dist: tuple[float, ...], idx: tuple[float, ...], seed: int, n: int = 300,
          tilt_deg: float = 5.0) -> tuple[FlatPortHousing, PortStack, np.ndarray, np.ndarray]:
    """A housing with a port tilted up to ``tilt_deg``, and points in its 90-degree diagonal field of view."""
    rng = np.random.default_rng(seed)
    axis = tilted_axis(rng, tilt_deg)
    housing = FlatPortHousing(normal=axis, distances=dist, indices=idx)
    truth = PortStack(axis, dist, idx)
    rays = random_rays_in_fov(rng, n, half_diag_deg=45.0)
    o, d = truth.trace(rays)
    assert np.all(np.isfinite(o))
    pts = o + rng.uniform(0.05, 3.0, (n, 1)) * d
    return housing, truth, pts, rays


def run(method: str, housing: FlatPortHousing, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if method == 'afp':
        return afp_project(housing, pts)
    if method == 'afp_warm':  # roots first solved for a port 3 % thicker and 0.6 deg off, then polished
        warm = WarmAfp()
        axis = housing.normal + np.array([0.01, 0.0, 0.0])
        warm(FlatPortHousing(normal=axis, distances=tuple(1.03 * d for d in housing.distances),
                             indices=housing.indices), pts)
        return warm(housing, pts)
    if method == 'varifocal':
        rays, valid, _ = varifocal_project(VarifocalTable(housing), pts)
        return rays, valid
    return newton_project(housing, pts)


# ------------------------------------------------------------------ against the truth
@pytest.mark.parametrize('method', ['afp', 'afp_warm', 'varifocal', 'newton'])
@pytest.mark.parametrize('name', sorted(CASES))
def test_matches_bisection_truth(name: str, method: str) -> None:
    housing, truth, pts, rays = setup(*CASES[name], seed=len(name))
    expected = truth.project(pts)
    # the truth recovers the rays the points were built from
    assert np.abs(pixels(expected) - pixels(rays)).max() < 1e-9
    got, valid = run(method, housing, pts)
    assert valid.all()
    np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1.0, atol=1e-14)
    err = np.abs(pixels(got) - pixels(expected)).max()
    assert err < TOL_PX, f'{method} {name}: {err:.3g} px'


@pytest.mark.parametrize('name', sorted(CASES))
def test_three_methods_agree(name: str) -> None:
    housing, _, pts, _ = setup(*CASES[name], seed=100 + len(name))
    a, va = run('afp', housing, pts)
    v, vv = run('varifocal', housing, pts)
    n, vn = run('newton', housing, pts)
    assert va.all() and vv.all() and vn.all()
    assert np.abs(pixels(a) - pixels(v)).max() < TOL_PX
    assert np.abs(pixels(a) - pixels(n)).max() < TOL_PX
    assert np.abs(pixels(v) - pixels(n)).max() < TOL_PX


@pytest.mark.parametrize('method', ['varifocal', 'newton'])
@pytest.mark.parametrize('name', sorted(MULTI))
def test_multilayer_stacks(name: str, method: str) -> None:
    housing, truth, pts, _ = setup(*MULTI[name], seed=7 + len(name))
    got, valid = run(method, housing, pts)
    assert valid.all()
    assert np.abs(pixels(got) - pixels(truth.project(pts))).max() < TOL_PX


@pytest.mark.parametrize('name', sorted(MULTI))
def test_afp_rejects_stacks_beyond_case_3(name: str) -> None:
    dist, idx = MULTI[name]
    housing = FlatPortHousing(distances=dist, indices=idx)
    with pytest.raises((ValueError, GeometryError), match='varifocal or newton'):
        afp_case(housing)
    with pytest.raises((ValueError, GeometryError)):
        afp_project(housing, np.array([[0.1, 0.0, 1.0]]))
    with pytest.raises((ValueError, GeometryError)):
        afp_polynomial(housing, np.array([0.1]), np.array([1.0]))


@pytest.mark.parametrize('dist, idx, case', [
    ((0.02,), (1.0, 1.333), 1), ((0.02, 0.01), (1.0, 1.49, 1.0), 2), ((0.02, 0.01), (1.0, 1.49, 1.333), 3)])
def test_afp_case_numbers(dist: tuple, idx: tuple, case: int) -> None:
    assert afp_case(FlatPortHousing(distances=dist, indices=idx)) == case


@pytest.mark.parametrize('dist, idx', [((0.02,), (1.0, 1.0)), ((0.02, 0.01), (1.0, 1.0, 1.333))])
def test_afp_rejects_a_first_layer_without_refraction(dist: tuple, idx: tuple) -> None:
    with pytest.raises((ValueError, GeometryError)):
        afp_case(FlatPortHousing(distances=dist, indices=idx))


@pytest.mark.parametrize('method', ['afp', 'afp_warm', 'varifocal', 'newton'])
def test_point_on_the_axis(method: str) -> None:
    axis = np.array([0.05, -0.03, 1.0])
    axis /= np.linalg.norm(axis)
    housing = FlatPortHousing(normal=axis, distances=(0.02, 0.01), indices=(1.0, 1.49, 1.333))
    got, valid = run(method, housing, np.array([1.5 * axis, 0.2 * axis]))
    assert valid.all()
    np.testing.assert_allclose(got, [axis, axis], atol=1e-9)


@pytest.mark.parametrize('method', ['varifocal', 'newton'])
def test_all_indices_one_is_the_pinhole_ray(method: str) -> None:
    rng = np.random.default_rng(31)
    axis = tilted_axis(rng, 5.0)
    housing = FlatPortHousing(normal=axis, distances=(0.02, 0.01), indices=(1.0, 1.0, 1.0))
    rays = random_rays_in_fov(rng, 100)
    pts = rays * rng.uniform(0.2, 3.0, (100, 1))
    got, valid = run(method, housing, pts)
    assert valid.all()
    assert np.abs(pixels(got) - pixels(rays)).max() < TOL_PX


# ------------------------------------------------------------------ round trip
@pytest.mark.parametrize('name, method', [
    (name, method) for name in ('case1_air_water', 'case2_air_glass_air', 'case3_air_glass_water')
    for method in ('afp', 'varifocal', 'newton')] + [('four_layers', 'varifocal'), ('four_layers', 'newton')])
def test_forward_then_back_passes_through_the_point(name: str, method: str) -> None:
    dist, idx = {**CASES, **MULTI}[name]
    housing, _, pts, _ = setup(dist, idx, seed=200 + len(name))
    rays, valid = run(method, housing, pts)
    assert valid.all()
    o, d, ok = housing.backproject(rays)
    assert ok.all()
    assert point_line_distance(pts, o, d).max() < 1e-9
    # and the point is ahead on the outer ray, not behind the port
    assert np.all(np.sum((pts - o) * d, axis=-1) > 0)


# ------------------------------------------------------------------ unreachable points
def _points_not_beyond_the_port(housing: FlatPortHousing) -> np.ndarray:
    n, big_d = housing.normal, housing.total_thickness
    side = np.cross(n, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    return np.array([-0.5 * n,                      # behind the camera
                     0.5 * big_d * n + 0.001 * side,  # inside the housing
                     0.99 * big_d * n,               # just inside the outer surface
                     0.2 * side])                    # in the plane of the camera centre


@pytest.mark.parametrize('method', ['afp', 'afp_warm', 'varifocal'])
def test_points_not_beyond_the_port_are_invalid(method: str) -> None:
    housing = FlatPortHousing(normal=np.array([0.03, 0.02, 1.0]), distances=(0.02, 0.01),
                              indices=(1.0, 1.49, 1.333))
    rays, valid = run(method, housing, _points_not_beyond_the_port(housing))
    assert not valid.any()
    assert np.all(np.isnan(rays))


def test_newton_points_behind_the_camera_are_invalid() -> None:
    housing = FlatPortHousing(normal=np.array([0.03, 0.02, 1.0]), distances=(0.02, 0.01),
                              indices=(1.0, 1.49, 1.333))
    pts = _points_not_beyond_the_port(housing)[[0, 3]]
    rays, valid = newton_project(housing, pts)
    assert not valid.any() and np.all(np.isnan(rays))


def test_newton_points_inside_the_housing_are_invalid() -> None:
    housing = FlatPortHousing(normal=np.array([0.03, 0.02, 1.0]), distances=(0.02, 0.01),
                              indices=(1.0, 1.49, 1.333))
    pts = _points_not_beyond_the_port(housing)[[1, 2]]
    rays, valid = newton_project(housing, pts)
    assert not valid.any() and np.all(np.isnan(rays))


# ------------------------------------------------------------------ the AFP polynomials, symbolically
X, M1, M2, D1, DEPTH, UX = sp.symbols('x m1 m2 d1 depth ux', real=True)
S1, S2 = sp.symbols('s1 s2')


def _eliminated_closure(case: int) -> sp.Expr:
    """Closure of the light path on the POR (lengths / d_0, indices / mu_0, x = tan(theta_0)),
    with every square root eliminated by resultants (not by the package's squaring steps).

    In layer i, tan(theta_i) = x / s_i with s_i^2 = A_i = m_i^2 + (m_i^2 - 1) x^2.
    """
    a1 = M1 ** 2 + (M1 ** 2 - 1) * X ** 2
    a2 = M2 ** 2 + (M2 ** 2 - 1) * X ** 2
    if case == 1:   # x + depth x / s1 = ux, depth = u_y - 1
        closure = (X - UX) * S1 + DEPTH * X
        return sp.expand(sp.resultant(closure, S1 ** 2 - a1, S1))
    if case == 2:   # x + d1 x / s1 + depth x = ux   (mu_2 = mu_0: tan(theta_2) = x)
        closure = (X + DEPTH * X - UX) * S1 + D1 * X
        return sp.expand(sp.resultant(closure, S1 ** 2 - a1, S1))
    # case 3: x + d1 x / s1 + depth x / s2 = ux  ->  (x - ux) s1 s2 + d1 x s2 + depth x s1 = 0
    closure = (X - UX) * S1 * S2 + D1 * X * S2 + DEPTH * X * S1
    r1 = sp.resultant(closure, S1 ** 2 - a1, S1)
    return sp.expand(sp.resultant(sp.expand(r1), S2 ** 2 - a2, S2))


@pytest.fixture(scope='module')
def eliminated() -> dict[int, sp.Expr]:
    return {case: _eliminated_closure(case) for case in (1, 2, 3)}


def _normalised(coeffs_low_first: np.ndarray) -> np.ndarray:
    c = np.trim_zeros(np.asarray(coeffs_low_first, dtype=float), 'b')
    return c / c[-1]


@pytest.mark.parametrize('case, degree', [(1, 4), (2, 4), (3, 12)])
def test_afp_polynomial_matches_symbolic_elimination(eliminated: dict, case: int, degree: int) -> None:
    rng = np.random.default_rng(40 + case)
    expr = eliminated[case]
    assert sp.degree(expr, X) == degree
    for _ in range(4):
        mu0 = rng.choice([1.0, 1.333])
        mu1 = rng.uniform(1.4, 1.7)
        mu2 = mu0 if case == 2 else rng.uniform(1.2, 1.4)
        d0, d1 = rng.uniform(0.005, 0.03), rng.uniform(0.003, 0.02)
        if case == 1:
            housing = FlatPortHousing(distances=(d0,), indices=(mu0, mu1))
            big_d = d0
        else:
            housing = FlatPortHousing(distances=(d0, d1), indices=(mu0, mu1, mu2))
            big_d = d0 + d1
        u_x, u_y = rng.uniform(0.01, 2.0), big_d + rng.uniform(0.1, 3.0)
        subs = {M1: mu1 / mu0, M2: mu2 / mu0, D1: d1 / d0, UX: u_x / d0,
                DEPTH: (u_y - big_d) / d0}
        sym = np.array(sp.Poly(expr.subs(subs), X).all_coeffs()[::-1], dtype=float)
        got = afp_polynomial(housing, np.array(u_x), np.array(u_y))
        assert got.shape == (degree + 1,)
        assert got[-1] != 0.0
        np.testing.assert_allclose(_normalised(got), _normalised(sym), rtol=1e-9, atol=1e-9 * np.abs(
            _normalised(sym)).max())


def test_case3_leading_coefficient_never_vanishes(eliminated: dict) -> None:
    lead = sp.factor(sp.Poly(eliminated[3], X).LC())
    # ((m1^2 - 1)(m2^2 - 1))^2: non-zero whenever both layers refract relative to mu_0
    assert sp.simplify(lead - ((M1 ** 2 - 1) * (M2 ** 2 - 1)) ** 2) == 0


def test_agrawal_eq15_for_case_2() -> None:
    """Agrawal eq. 15 (mu_0 = 1, x in metres):
    (d0^2 mu1^2 + mu1^2 x^2 - x^2)(d0 u^x + d1 x - u^y x)^2 = (d0 d1 x)^2."""
    rng = np.random.default_rng(15)
    xm, xt, d0s, d1s, mu1s, uxs, uys = sp.symbols('x_m xt d0 d1 mu1 ux uy')
    eq15 = (d0s ** 2 * mu1s ** 2 + mu1s ** 2 * xm ** 2 - xm ** 2) * (d0s * uxs + d1s * xm - uys * xm) ** 2 \
        - (d0s * d1s * xm) ** 2
    for _ in range(5):
        d0, d1, mu1 = rng.uniform(0.005, 0.03), rng.uniform(0.003, 0.02), rng.uniform(1.4, 1.7)
        u_x, u_y = rng.uniform(0.01, 2.0), d0 + d1 + rng.uniform(0.1, 3.0)
        housing = FlatPortHousing(distances=(d0, d1), indices=(1.0, mu1, 1.0))
        assert afp_case(housing) == 2
        # the package's unknown is x~ = x / d0
        poly = sp.Poly(sp.expand(eq15.subs({xm: d0s * xt}).subs(
            {d0s: d0, d1s: d1, mu1s: mu1, uxs: u_x, uys: u_y})), xt)
        paper = np.array(poly.all_coeffs()[::-1], dtype=float)
        got = afp_polynomial(housing, np.array(u_x), np.array(u_y))
        np.testing.assert_allclose(_normalised(got), _normalised(paper), rtol=1e-9,
                                   atol=1e-9 * np.abs(_normalised(paper)).max())


@pytest.mark.parametrize('name', ['case1_air_water', 'case2_air_glass_air', 'case3_air_glass_water'])
def test_physical_root_is_a_root_of_afp_polynomial(name: str) -> None:
    housing, truth, pts, _ = setup(*CASES[name], seed=50 + len(name), n=100)
    rays = truth.project(pts)
    tan0 = np.linalg.norm(np.cross(rays, housing.normal), axis=-1) / (rays @ housing.normal)
    u_x, u_y, _ = housing.por_coordinates(pts)
    poly = afp_polynomial(housing, u_x, u_y)
    powers = tan0[:, None] ** np.arange(poly.shape[-1])
    value = np.sum(poly * powers, axis=-1)
    scale = np.sum(np.abs(poly * powers), axis=-1)
    assert np.all(np.abs(value) <= 1e-9 * scale)
    # while a nearby x is not (the check above is not trivially small)
    off = np.sum(poly * (1.01 * tan0[:, None]) ** np.arange(poly.shape[-1]), axis=-1)
    assert np.all(np.abs(value) < 1e-5 * np.abs(off))


# ------------------------------------------------------------------ varifocal specifics
def test_varifocal_table_is_the_axis_crossing_map() -> None:
    housing = FlatPortHousing(distances=(0.02, 0.01), indices=(1.0, 1.49, 1.333))
    table = VarifocalTable(housing)
    # f(r_g) = D - z_c(p), at r_g = r_g(p): independent check on a few invariants via the tracer
    truth = PortStack(housing.normal, housing.distances, housing.indices)
    p = np.array([0.05, 0.3, 0.6, 0.9])
    rays = np.stack([p, np.zeros(4), np.sqrt(1 - p ** 2)], axis=-1)
    o, d = truth.trace(rays)
    r_g = o[:, 0]
    z_c = o[:, 2] - r_g * d[:, 2] / d[:, 0]
    np.testing.assert_allclose(table.focal_length(r_g), housing.total_thickness - z_c, rtol=1e-6)
    np.testing.assert_allclose(table.invariant_at(r_g), p, rtol=1e-6)
    with pytest.raises(GeometryError):
        VarifocalTable(FlatPortHousing.none(1.333))


def test_varifocal_converges_in_a_few_newton_steps() -> None:
    housing, truth, pts, _ = setup(*CASES['case3_air_glass_water'], seed=77)
    rays, valid, steps = varifocal_project(VarifocalTable(housing), pts)
    assert valid.all() and steps <= 6
    assert np.abs(pixels(rays) - pixels(truth.project(pts))).max() < TOL_PX
    fixed, valid3, steps3 = varifocal_project(VarifocalTable(housing), pts, newton_iterations=3)
    assert steps3 == 3 and valid3.all()
    assert np.abs(pixels(fixed) - pixels(truth.project(pts))).max() < TOL_PX


def test_warm_afp_falls_back_to_the_polynomial_far_from_its_last_roots() -> None:
    # a start from another point set (or a jump across the field) must not give a wrong root
    housing, truth, pts, _ = setup(*CASES['case3_air_glass_water'], seed=7)
    warm = WarmAfp()
    warm(housing, pts[::-1].copy())  # every point's start is some other point's root
    got, valid = warm(housing, pts)
    assert valid.all()
    assert np.abs(pixels(got) - pixels(truth.project(pts))).max() < TOL_PX
    fewer, ok = warm(housing, pts[:10])  # a different count: solved afresh
    assert ok.all() and np.allclose(fewer, got[:10], atol=1e-12)

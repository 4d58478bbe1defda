"""Analytical forward projection (AFP) through a flat port: Agrawal et al. 2012 §5.

Everything happens on the plane of refraction (POR) of the point (§4): ``u_x``
is its distance from the axis, ``u_y`` its axial coordinate. The unknown camera
ray is ``vp_0 = [x, d_0]``: ``x`` is where it crosses the first interface.
Lengths are scaled by ``d_0`` (``x~ = x / d_0`` ...) and indices by ``mu_0``
(``m_i = mu_i / mu_0``), so in layer ``i`` the ray has

    tan(theta_i) = x~ / sqrt(A_i),    A_i(x~) = m_i^2 + (m_i^2 - 1) x~^2,

and the light path closes on the point when (radial offsets add up, eq. 9)

    x~ + sum_{i=1}^{k-1} d~_i x~ / sqrt(A_i) + D~ x~ / sqrt(A_k) = u~_x,
    D~ = u~_y - sum_{i<k} d~_i   (the path length in the outer medium, axially).

Case 1, one refraction (eq. 10, Glaeser & Schroecker): with ``c = u~_x - x~``,
    c^2 A_1 - D~^2 x~^2 = 0                                         (degree 4)
Case 2, two refractions with ``mu_2 = mu_0`` (eq. 15): ``tan(theta_2) = x~`` so
    (u~_x - (1 + D~) x~)^2 A_1 - d~_1^2 x~^2 = 0                    (degree 4)
Case 3, air-glass-water, ``mu_2 != mu_0`` (derived here; the paper defers it to
its supplement). With ``c = u~_x - x~``, ``a = d~_1 x~``, ``b = D~ x~`` the
closure is ``c = a / sqrt(A_1) + b / sqrt(A_2)``. Multiplying by
``sqrt(A_1 A_2)`` and squaring gives
    c^2 A_1 A_2 = a^2 A_2 + b^2 A_1 + 2 a b sqrt(A_1 A_2);
isolating the remaining root, ``Q = c^2 A_1 A_2 - a^2 A_2 - b^2 A_1``, and
squaring once more:
    Q^2 - 4 a^2 b^2 A_1 A_2 = 0.                                    (degree 12)
``Q`` has degree 6 (``c^2``, ``A_1``, ``A_2`` are quadratics) with leading
coefficient ``(m_1^2 - 1)(m_2^2 - 1) != 0``, so the polynomial has exact
degree 12; ``4 a^2 b^2 A_1 A_2`` only reaches degree 8. ``test_agrawal_afp``
re-derives it symbolically with sympy.

Squaring admits spurious roots (other sign choices of the square roots), so the
physical one is picked by the Snell check: real, ``0 <= x~ <= u~_x``, and the
smallest residual of the *unsquared* closure. The roots are eigenvalues of the
batched companion matrices (vectorised over points).
"""
from __future__ import annotations

import numpy as np

from ..errors import GeometryError
from .flat_port import FlatPortHousing


def _pmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched polynomial product, coefficients lowest power first (..., n)."""
    shape = np.broadcast_shapes(a.shape[:-1], b.shape[:-1]) + (a.shape[-1] + b.shape[-1] - 1,)
    out = np.zeros(shape)
    for i in range(a.shape[-1]):
        out[..., i:i + b.shape[-1]] += a[..., i:i + 1] * b
    return out


def _padd(*polys: np.ndarray) -> np.ndarray:
    """Batched sum of polynomials of any degrees (lowest power first)."""
    size = max(p.shape[-1] for p in polys)
    shape = np.broadcast_shapes(*(p.shape[:-1] for p in polys)) + (size,)
    out = np.zeros(shape)
    for p in polys:
        out[..., :p.shape[-1]] += p
    return out


def _poly(*coeffs: np.ndarray | float) -> np.ndarray:
    """Stack per-point coefficients (lowest power first) into a (..., n) array."""
    arrs = np.broadcast_arrays(*[np.asarray(c, dtype=np.float64) for c in coeffs])
    return np.stack(arrs, axis=-1)


def afp_polynomial(housing: FlatPortHousing, u_x: np.ndarray, u_y: np.ndarray) -> np.ndarray:
    """The AFP polynomial in ``x~`` (..., deg+1), lowest power first (module docstring).

    Raises:
        ValueError: for stacks other than Agrawal's Cases 1-3.
    """
    case = afp_case(housing)
    d = np.asarray(housing.distances) / housing.distances[0]
    m = np.asarray(housing.indices) / housing.indices[0]
    ux = np.asarray(u_x, dtype=np.float64) / housing.distances[0]
    uy = np.asarray(u_y, dtype=np.float64) / housing.distances[0]
    zero = np.zeros_like(ux)
    x = _poly(zero, 1.0 + zero)
    a1 = _poly(m[1] ** 2 + zero, zero, m[1] ** 2 - 1.0 + zero)
    if case == 1:
        c = _poly(ux, -1.0 + zero)
        return _padd(_pmul(_pmul(c, c), a1), -((uy - 1.0) ** 2)[..., None] * _pmul(x, x))
    depth = uy - 1.0 - d[1]
    if case == 2:
        c = _poly(ux, -(1.0 + depth))
        return _padd(_pmul(_pmul(c, c), a1), -(d[1] ** 2) * _pmul(x, x))
    a2 = _poly(m[2] ** 2 + zero, zero, m[2] ** 2 - 1.0 + zero)
    c = _poly(ux, -1.0 + zero)
    aa = d[1] ** 2 * _pmul(x, x)
    bb = (depth ** 2)[..., None] * _pmul(x, x)
    a12 = _pmul(a1, a2)
    q = _padd(_pmul(_pmul(c, c), a12), -_pmul(aa, a2), -_pmul(bb, a1))
    return _padd(_pmul(q, q), -4.0 * _pmul(_pmul(aa, bb), a12))


def afp_case(housing: FlatPortHousing) -> int:
    """Agrawal's case number (1, 2 or 3) of a housing; GeometryError otherwise."""
    mu = housing.indices
    if housing.num_layers == 1 and mu[1] != mu[0]:
        return 1
    if housing.num_layers == 2 and mu[1] != mu[0]:
        return 2 if mu[2] == mu[0] else 3
    raise GeometryError(
        'agrawal_afp: the analytical forward projection covers one refraction (Case 1) '
        'or two (Cases 2-3) with a first layer index different from mu_0; got distances '
        f'{housing.distances} and indices {housing.indices}; use varifocal or newton')


def _roots(poly: np.ndarray) -> np.ndarray:
    """Complex roots (..., deg) of batched polynomials via companion eigenvalues."""
    deg = poly.shape[-1] - 1
    comp = np.zeros(poly.shape[:-1] + (deg, deg))
    comp[..., np.arange(1, deg), np.arange(deg - 1)] = 1.0
    comp[..., :, -1] = -poly[..., :deg] / poly[..., deg:]
    return np.linalg.eigvals(comp)


def afp_project(housing: FlatPortHousing, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points in the outer medium (..., 3) -> unit camera rays (..., 3).

    Returns ``(rays, valid)``; points with no physical root (behind the port,
    unreachable) are NaN with ``valid`` False.
    """
    pts = np.asarray(points, dtype=np.float64)
    u_x, u_y, e_r = housing.por_coordinates(pts)
    flat_ux, flat_uy = u_x.reshape(-1), u_y.reshape(-1)
    d0 = housing.distances[0]
    ux = flat_ux / d0
    beyond = flat_uy > housing.total_thickness
    roots = _roots(afp_polynomial(housing, flat_ux, flat_uy)) if flat_ux.size else np.zeros((0, 4), complex)
    re = roots.real
    real = np.abs(roots.imag) <= 1e-7 * (1.0 + np.abs(re))
    in_range = (re >= -1e-9 * (1.0 + ux[:, None])) & (re <= ux[:, None] * (1.0 + 1e-9) + 1e-12)
    cand = np.where(real & in_range, re, np.nan)
    resid = np.abs(housing.radial_reach(cand, flat_uy[:, None])[0] - flat_ux[:, None]) / d0
    resid = np.where(np.isfinite(resid), resid, np.inf)
    best = np.argmin(resid, axis=-1)
    x = np.take_along_axis(cand, best[:, None], axis=-1)[:, 0]
    ok = np.isfinite(np.take_along_axis(resid, best[:, None], axis=-1)[:, 0]) & beyond
    # Snell check: the chosen root must close the unsquared light path.
    ok &= np.abs(housing.radial_reach(x, flat_uy)[0] - flat_ux) <= 1e-6 * (d0 + flat_ux)
    x = np.clip(np.where(ok, x, np.nan), 0.0, None)
    sin0 = (x / np.sqrt(1.0 + x * x)).reshape(u_x.shape)
    rays = housing.camera_ray(sin0, e_r)
    valid = ok.reshape(u_x.shape)
    return np.where(valid[..., None], rays, np.nan), valid


_POLISH_ITERATIONS = 8
_POLISH_TOL = 1e-12  # closure residual relative to d_0 + u_x: the polynomial root's own accuracy


class WarmAfp:
    """The AFP of one fixed point set under a slowly changing housing and pose.

    A refinement projects the same board points hundreds of times through nearly the same
    geometry (finite-difference steps, small Levenberg-Marquardt steps). The first call solves
    the AFP polynomial (:func:`afp_project`, companion eigenvalues: ~60 us a point for the
    degree-12 Case 3); later calls start from each point's previous root ``tan(theta_0)`` and
    Newton-iterate the unsquared closure ``r(tan theta_0) = u_x`` (eq. 9,
    ``FlatPortHousing.radial_reach``, monotone in ``tan theta_0``, so its root is the AFP's
    physical root, without the squaring's spurious ones). A point whose Newton iteration
    does not close to ``1e-12 (d_0 + u_x)``, or whose count of points changes, is solved by
    the polynomial again. Same rays as :func:`afp_project` to ~1e-12.
    """

    def __init__(self) -> None:
        self._tan0: np.ndarray | None = None

    def __call__(self, housing: FlatPortHousing, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points (N, 3) -> unit camera rays (N, 3) and validity (N,), as :func:`afp_project`."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        n = pts.shape[0]
        u_x, u_y, e_r = housing.por_coordinates(pts)
        tan0, solved = self._polish(housing, self._tan0, u_x, u_y)
        rest = ~solved
        if rest.any():  # the polynomial, then the same polish: every call equally accurate
            r_rays, r_ok = afp_project(housing, pts[rest])
            cos0 = r_rays @ housing.normal
            sin0 = np.linalg.norm(r_rays - cos0[:, None] * housing.normal, axis=-1)
            start = np.full(n, np.nan)
            start[rest] = np.where(r_ok, sin0 / np.where(r_ok, cos0, 1.0), np.nan)
            t2, ok2 = self._polish(housing, start, u_x, u_y)
            tan0 = np.where(rest, t2, tan0)
            solved = solved | (rest & ok2)
        self._tan0 = np.where(solved, tan0, np.nan)
        rays = np.full((n, 3), np.nan)
        t = tan0[solved]
        rays[solved] = housing.camera_ray(t / np.sqrt(1.0 + t * t), e_r[solved])
        return rays, solved

    @staticmethod
    def _polish(housing: FlatPortHousing, start: np.ndarray | None, u_x: np.ndarray, u_y: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """Newton on the closure from ``start`` (N,) (NaN: no start); the roots and which closed."""
        n = u_x.shape[0]
        if start is None or start.shape != (n,):
            return np.full(n, np.nan), np.zeros(n, dtype=bool)
        d0 = housing.distances[0]
        x = np.clip(np.nan_to_num(start, nan=0.0), 0.0, u_x / d0)
        for _ in range(_POLISH_ITERATIONS):
            reach, slope = housing.radial_reach(x, u_y)
            x = x - (reach - u_x) / slope
        reach, _ = housing.radial_reach(x, u_y)
        ok = ((np.abs(reach - u_x) <= _POLISH_TOL * (d0 + u_x)) & (x >= 0.0)
              & (u_y > housing.total_thickness) & np.isfinite(start))
        return np.where(ok, x, np.nan), ok

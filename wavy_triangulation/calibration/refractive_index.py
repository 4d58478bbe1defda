"""Unknown refractive index, single refraction (Case 1): Agrawal et al. 2012 §6.2.

Unknowns ``d_0``, ``alpha`` (translation along the axis) and ``gamma = (mu_1 / mu_0)^2``;
known: the axis ``A``, rotation ``R`` and ``t_perp`` (§3). On the plane of refraction
of a camera ray (``s = sin(theta_0)``, ``c = cos(theta_0)``) with the board point at
``(u_x, u_y + alpha)`` the light path closes when

    (u_x - d_0 s / c) sqrt(gamma - s^2) = s (u_y + alpha - d_0)            (eq. 16)

Squaring and multiplying by ``c^2`` gives eq. 17 (the paper prints its left factor
unsquared)::

    (c u_x - d_0 s)^2 (gamma - s^2) = (s c (u_y + beta))^2,   beta = alpha - d_0.

For fixed ``d_0`` it is *linear* in ``X = (gamma, beta^2, beta)``:
``a_i gamma - b_i beta^2 - 2 b_i w_i beta = a_i s_i^2 + b_i w_i^2`` with
``a_i = (c_i u_i - d_0 s_i)^2``, ``b_i = s_i^2 c_i^2``, ``w_i = u_y``. Three
correspondences give ``M(d_0) X = r(d_0)``; by Cramer ``X_j = det_j / det`` and the
consistency ``beta^2 = (beta)^2`` is ``det det_2 - det_3^2 = 0``. Because
``b = s^2 - s^4`` is a combination of the columns ``s^2`` and ``s^4`` of the leading
terms, the ``d_0^7`` and ``d_0^8`` coefficients cancel: a 6th-degree equation in ``d_0``
as in the paper (there obtained by eliminating ``gamma`` then ``alpha^2``). Real roots
with ``d_0 > 0``, ``gamma > s^2``, the board beyond the port and the *unsquared* eq. 16
satisfied are kept; over all points the best triplet's root starts a least-squares
polish of eq. 16 (residual: distance of the point from the outer ray, metres).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Polynomial
from scipy.optimize import least_squares

from .layers import LayerError, checked_array, checked_rotation, checked_unit_vector


class RefractiveIndexError(LayerError):
    """Bad input to, or no physical solution of, the §6.2 unknown-index solve."""


@dataclass(frozen=True)
class IndexSolution:
    """Result of :func:`solve_index_case1` (lengths in metres).

    Attributes:
        index: ``mu_1`` (outer medium; ``mu_0`` given).
        d0: camera centre to the interface.
        alpha: translation along the axis; ``translation`` (3,) = ``t_perp + alpha A``.
        rms_residual: RMS distance of the points from their outer rays (m).
        initial: ``(d0, alpha, index)`` of the closed-form (6th-degree) triplet solution.
    """

    index: float
    d0: float
    alpha: float
    translation: np.ndarray
    rms_residual: float
    initial: tuple[float, float, float]


def _det3(c1: list, c2: list, c3: list) -> Polynomial:
    return (c1[0] * (c2[1] * c3[2] - c2[2] * c3[1]) - c2[0] * (c1[1] * c3[2] - c1[2] * c3[1])
            + c3[0] * (c1[1] * c2[2] - c1[2] * c2[1]))


def index_polynomial(s: np.ndarray, c: np.ndarray, u_x: np.ndarray, u_y: np.ndarray) -> tuple[
        np.ndarray, list, list, list]:
    """The 6th-degree equation in ``d_0`` of three correspondences (eq. 17, module docstring).

    Args:
        s, c, u_x, u_y: (3,) sine and cosine of the camera rays from the axis, POR
            coordinates of the points (``u_y`` without ``alpha``).

    Returns:
        ``(coefficients (7,) lowest power first, cols, rhs)``: ``cols`` / ``rhs`` are
        the polynomial columns of ``M(d_0)`` and ``r(d_0)`` for back-substitution.
    """
    a = [Polynomial([ci * ui, -si]) ** 2 for si, ci, ui in zip(s, c, u_x)]
    b = s * s * c * c
    cols = [a, [Polynomial([-bi]) for bi in b], [Polynomial([-2.0 * bi * wi]) for bi, wi in zip(b, u_y)]]
    rhs = [ai * (si * si) + Polynomial([bi * wi * wi]) for ai, si, bi, wi in zip(a, s, b, u_y)]
    det = _det3(*cols)
    det2 = _det3(cols[0], rhs, cols[2])
    det3 = _det3(cols[0], cols[1], rhs)
    coef = np.zeros(7)
    full = (det * det2 - det3 * det3).coef  # the d0^7, d0^8 terms cancel identically
    coef[:min(7, full.size)] = full[:7]
    return coef, cols, rhs


def _closure(params: np.ndarray, s: np.ndarray, c: np.ndarray, u_x: np.ndarray, u_y: np.ndarray) -> np.ndarray:
    """Eq. 16 as the signed distance of each point from its outer ray (m)."""
    d0, alpha, m = params
    s1 = s / m
    c1 = np.sqrt(np.clip(1.0 - s1 * s1, 1e-300, None))
    return c1 * (u_x - d0 * s / c) - s1 * (u_y + alpha - d0)


def _triplet_candidates(s, c, u_x, u_y, idx) -> list[np.ndarray]:
    coef, cols, rhs = index_polynomial(s[idx], c[idx], u_x[idx], u_y[idx])
    if not np.any(coef):
        return []
    out = []
    for root in Polynomial(coef).roots():
        if abs(root.imag) > 1e-6 * (1.0 + abs(root.real)) or root.real <= 0.0:
            continue
        d0 = float(root.real)
        m = np.array([[p(d0) for p in col] for col in cols]).T
        r = np.array([p(d0) for p in rhs])
        try:
            gamma, _, beta = np.linalg.solve(m, r)
        except np.linalg.LinAlgError:
            continue
        if gamma > np.max(s * s):
            out.append(np.array([d0, beta + d0, np.sqrt(gamma)]))
    return out


def solve_index_case1(rays: np.ndarray, points: np.ndarray, *, axis: np.ndarray, rotation: np.ndarray,
                      t_perp: np.ndarray, mu0: float = 1.0, triplets: int = 40, seed: int = 0,
                      polish: bool = True) -> IndexSolution:
    """``mu_1``, ``d_0`` and ``alpha`` of a single-refraction port (§6.2, eq. 16-17).

    Args:
        rays: (K, 3) unit camera rays; points: (K, 3) board-frame points, K >= 4.
        axis: (3,) port axis; rotation: (3, 3) and t_perp: (3,) from the axis step.
        mu0: index at the camera (air: 1).
        triplets: random correspondence triplets tried for the closed-form start.
        polish: refine ``(d_0, alpha, mu_1)`` over all points by least squares.

    Raises:
        RefractiveIndexError: malformed input, too few points, or no physical root.
    """
    axis_u = checked_unit_vector(axis, 'axis', RefractiveIndexError)
    v = checked_array(rays, (-1, 3), 'rays', RefractiveIndexError)
    P = checked_array(points, (v.shape[0], 3), 'points', RefractiveIndexError)
    if v.shape[0] < 4:
        raise RefractiveIndexError(f'too few points: {v.shape[0]} correspondences, the unknown-index solve needs >= 4')
    if not (np.isfinite(mu0) and mu0 >= 1.0):
        raise RefractiveIndexError(f'mu0 must be >= 1, got {mu0!r}')
    tp = checked_array(t_perp, (3,), 't_perp', RefractiveIndexError)
    pc = P @ checked_rotation(rotation, 'rotation', RefractiveIndexError).T + tp
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    c = v @ axis_u
    if np.any(c <= 0.0):
        raise RefractiveIndexError('camera rays point away from the port axis (wrong axis sign?)')
    radial = v - c[:, None] * axis_u
    s = np.linalg.norm(radial, axis=-1)
    if np.any(s < 1e-9):
        raise RefractiveIndexError('a camera ray lies on the port axis: its plane of refraction is undefined')
    u_x = np.einsum('ij,ij->i', radial / s[:, None], pc)
    u_y = pc @ axis_u
    scale = float(np.median(np.linalg.norm(pc, axis=-1)))  # work in units of the board distance
    sx, sy = u_x / scale, u_y / scale
    rng = np.random.default_rng(seed)
    order = np.argsort(s)
    picks = [np.array([order[0], order[len(order) // 2], order[-1]])]  # the widest spread of angles first
    picks += [rng.choice(v.shape[0], 3, replace=False) for _ in range(max(0, triplets - 1))]
    best, best_cost = None, np.inf
    for idx in picks:
        for cand in _triplet_candidates(s, c, sx, sy, idx):
            if np.min(sy + cand[1]) <= cand[0]:
                continue  # board not beyond the interface
            cost = float(np.median(np.abs(_closure(cand, s, c, sx, sy))))
            if cost < best_cost:
                best, best_cost = cand, cost
    if best is None:
        raise RefractiveIndexError('no physical root of the 6th-degree equation (d_0 > 0, mu_1 > sin(theta_0), board '
                          'beyond the port): wrong rotation candidate, wrong axis or degenerate data')
    sol = best
    if polish:
        res = least_squares(_closure, best, args=(s, c, sx, sy), method='lm', xtol=1e-15, ftol=1e-15)
        if res.success and np.all(np.isfinite(res.x)) and res.x[0] > 0 and res.x[2] > np.max(s):
            sol = res.x
    resid = _closure(sol, s, c, sx, sy) * scale
    d0, alpha = float(sol[0] * scale), float(sol[1] * scale)
    return IndexSolution(index=float(sol[2] * mu0), d0=d0, alpha=alpha, translation=tp + alpha * axis_u,
                         rms_residual=float(np.sqrt(np.mean(resid * resid))),
                         initial=(float(best[0] * scale), float(best[1] * scale), float(best[2] * mu0)))

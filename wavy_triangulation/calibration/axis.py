"""Axis of a flat-port (axial) refractive camera from 2D-3D correspondences.

Agrawal et al. 2012, §3. A camera with known intrinsics looks through parallel
flat layers with unknown common normal, the *axis* ``A`` (camera frame, unit,
pointing away from the camera into the water), at target points ``P`` known in
the target frame, whose pose ``(R, t)`` (target -> camera) is unknown. Every
light path lies in its plane of refraction, spanned by ``A`` and the camera ray
``v``, so (eq. 5-6)

    (R P + t)^T (A x v) = 0   <=>   v^T E P + v^T s = 0,   E = [A]_x R,  s = A x t,

whatever the number of layers, their thicknesses and indices. ``E`` has the
structure of an essential matrix. The coplanarity constraint fixes ``A``,
``R`` and ``t_perp = s x A = t - (t.A) A``; the component of ``t`` along ``A``
is left to the layer-thickness step (§4).

The solvers return hypotheses ``(E, s)`` (any scale); ``pose`` decomposes them
into candidates ``(A, R, t_perp)`` (the twisted pair, and for a planar target the
mirror pose, are kept as candidates, ordered by radial cheirality).

Residual: ``r = v . (A x Pc) / |Pc_perp|`` with ``Pc = R P + t_perp``: the
tangential distance of the ray from the point's plane through the axis, in
radians of camera ray (about pixel noise / focal length), independent of the
distance of the point.
"""
from __future__ import annotations

import numpy as np

from .axis_refine import refine_axis
from .errors import CalibrationError
from .five_point import essential_in_span
from .pose import (AxisEstimate, PoseCandidate, cheirality, coplanarity_residual, cross, decompose,
                   hypothesis_residual, planar_poses, skew)

__all__ = ['AxisEstimate', 'PoseCandidate', 'axis_8_point', 'axis_11_point', 'axis_planar', 'coplanarity_residual',
           'decompose', 'ransac_axis']

_RANK_TOL = 1e-9          # relative singular value below which the linear system counts as rank-deficient
_FLAT_TOL = 1e-6          # relative spread below which the target points count as coplanar / collinear
_MIN_OFF_AXIS = 1e-2      # median |v x A| below this: rays (nearly) along the axis
Hypothesis = tuple[np.ndarray, np.ndarray]  # (E (3, 3), s (3,)), common scale unknown


# ----------------------------------------------------------------- input guards
def _rays(rays: object, *, minimum: int, name: str = 'rays') -> np.ndarray:
    v = np.asarray(rays, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise CalibrationError(f'{name} must have shape (N, 3), got {v.shape}')
    if not np.isfinite(v).all():
        raise CalibrationError(f'{name} contain NaN or inf (row {int(np.argmin(np.isfinite(v).all(axis=1)))})')
    off = float(np.abs(np.linalg.norm(v, axis=1) - 1.0).max()) if len(v) else 0.0
    if off > 1e-6:
        raise CalibrationError(f'{name} must be unit vectors (max | |v| - 1 | = {off:.3g}); normalise them')
    if len(v) < minimum:
        raise CalibrationError(f'too few correspondences: {len(v)} given, at least {minimum} needed')
    return v


def _points(points: object, n: int, *, dim: int) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != dim or len(p) != n:
        raise CalibrationError(f'points must have shape ({n}, {dim}) to match the rays, got {p.shape}')
    if not np.isfinite(p).all():
        raise CalibrationError(f'points contain NaN or inf (row {int(np.argmin(np.isfinite(p).all(axis=1)))})')
    return p


def _normalised(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Centre and isotropically scale the target points (keeps ``E`` essential-like).

    Returns ``(p', centre, scale, singular values of p')`` with ``p = scale p' + centre``.
    """
    centre = p.mean(axis=0)
    spread = float(np.sqrt(((p - centre) ** 2).sum(axis=1).mean()))
    if spread == 0.0:
        raise CalibrationError('degenerate configuration: all target points coincide')
    q = (p - centre) / spread
    return q, centre, spread, np.sqrt(np.maximum(np.linalg.eigvalsh(q.T @ q)[::-1], 0.0))


def _null_space(b: np.ndarray, dim: int, rank: int) -> np.ndarray:
    """(12 or 9, dim) right singular vectors of the ``dim`` smallest singular values of ``b``."""
    if b.shape[0] > b.shape[1]:
        b = np.linalg.qr(b, mode='r')  # same singular values and right vectors, a small SVD
    _, sv, vt = np.linalg.svd(b, full_matrices=True)
    if len(sv) < rank or sv[rank - 1] <= _RANK_TOL * sv[0]:
        raise CalibrationError(
            f'degenerate configuration: the coplanarity system has rank < {rank} '
            '(points collinear, rays parallel to each other, or all rays along the axis)')
    return vt[-dim:].T


def _pad(points: np.ndarray) -> np.ndarray:
    return points if points.shape[1] == 3 else np.concatenate([points, np.zeros((len(points), 1))], axis=1)


# --------------------------------------------------------------- the solvers
def _unnormalise(e: np.ndarray, s: np.ndarray, centre: np.ndarray, spread: float) -> Hypothesis:
    """Undo ``P = spread P' + centre``: ``E = E'/spread``, ``s = s' - E centre``."""
    e = e / spread
    return e, s - e[:, :centre.size] @ centre


def _consistent(e: np.ndarray, s: np.ndarray) -> Hypothesis:
    """Project ``E`` onto the essential-like matrices and ``s`` onto ``A^T s = 0`` (``s = A x t``).

    The linear solve and the five-point system impose neither ``A^T s = 0`` nor (for
    least squares) the equal singular values; after this projection the residual of
    the hypothesis equals that of its decompositions. With 8 points it also singles
    out the true root: the five-point system has up to 10 roots that fit 8 points, but
    generically only one has ``s`` orthogonal to its axis (8 equations, 7 unknowns).
    """
    u, sv, vt = np.linalg.svd(e)
    axis = u[:, 2]
    return (0.5 * (sv[0] + sv[1])) * (u[:, :2] @ vt[:2]), s - (s @ axis) * axis


def _system_3d(rays: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Eq. 7: rows ``[P^T (x) v^T, v^T]`` (here row-major ``E``) on normalised, non-coplanar points."""
    q, centre, spread, sv = _normalised(points)
    if sv[2] <= _FLAT_TOL * sv[0]:
        raise CalibrationError('degenerate configuration: the target points are coplanar; use axis_planar')
    b = np.concatenate([np.einsum('ni,nj->nij', rays, q).reshape(len(rays), 9), rays], axis=1)
    return b, centre, spread


def _solve_11(rays: np.ndarray, points: np.ndarray) -> list[Hypothesis]:
    # Agrawal eq. 7: [E; s] is the right null vector of B (N x 12, rank 11).
    b, centre, spread = _system_3d(rays, points)
    x = _null_space(b, 1, 11)[:, 0]
    return [_consistent(*_unnormalise(x[:9].reshape(3, 3), x[9:], centre, spread))]


def _solve_8(rays: np.ndarray, points: np.ndarray) -> list[Hypothesis]:
    # Agrawal eq. 8: [E; s] = l1 V1 + l2 V2 + l3 V3 + V4 on the 4-D null space of B (N x 12, rank 8),
    # (l1, l2, l3) from det(E) = 0 and 2 E E^T E - tr(E E^T) E = 0 (Nister's five-point system).
    b, centre, spread = _system_3d(rays, points)
    basis = _null_space(b, 4, 8)  # (12, 4)
    out = []
    for coeffs in essential_in_span(basis[:9].T.reshape(4, 3, 3)):
        x = basis @ coeffs
        out.append(_consistent(*_unnormalise(x[:9].reshape(3, 3), x[9:], centre, spread)))
    return out


def _solve_planar(rays: np.ndarray, points: np.ndarray) -> list[Hypothesis]:
    # Agrawal §6.1: P_z = 0 zeroes columns 7-9 of B; B' (N x 9, rank 8) gives the first two columns of E
    # and s by SVD. The third column (det(E) = 0 + Demazure) is completed in pose.planar_poses.
    q, centre, spread, sv = _normalised(points)
    if sv[1] <= _FLAT_TOL * sv[0]:
        raise CalibrationError('degenerate configuration: the board points are collinear')
    b = np.concatenate([np.einsum('ni,nj->nij', rays, q).reshape(len(rays), 6), rays], axis=1)
    x = _null_space(b, 1, 8)[:, 0]
    cols, s = _unnormalise(x[:6].reshape(3, 2), x[6:], centre, spread)
    axis = cross(cols[:, 0], cols[:, 1])
    norm = np.linalg.norm(axis)
    if norm > 0.0:
        s = s - (s @ axis) * axis / norm ** 2  # s = A x t is orthogonal to A ~ c1 x c2
    return [(np.column_stack([cols, np.zeros(3)]), s)]


_SOLVERS = {'11point': (_solve_11, 11, 3), '8point': (_solve_8, 8, 3), 'planar': (_solve_planar, 8, 2)}


def _best(hyps: list[Hypothesis], rays: np.ndarray, p3: np.ndarray) -> Hypothesis:
    """The hypothesis with the smallest RMS residual (the 8-point method has up to 10)."""
    if not hyps:
        raise CalibrationError('degenerate configuration: the five-point system has no real solution')
    costs = [float(np.mean(hypothesis_residual(e, s, rays, p3) ** 2)) for e, s in hyps]
    return hyps[int(np.argmin(costs))]


def _finish(hyp: Hypothesis, rays: np.ndarray, p3: np.ndarray, inliers: np.ndarray, method: str) -> AxisEstimate:
    """Decompose the chosen hypothesis, score radial cheirality on the inliers, guard against on-axis rays."""
    v, p = rays[inliers], p3[inliers]
    e, s = hyp
    if method == 'planar':
        poses = planar_poses(e, s, v)
    else:
        mean_ray = v.sum(axis=0)
        poses = [c for c in decompose(e, s) if float(c.axis @ mean_ray) > 0.0]  # rays reach the port
    scored = sorted((PoseCandidate(c.axis, c.rotation, c.t_perp, cheirality(c, v, p)) for c in poses),
                    key=lambda c: -c.cheirality)
    best = scored[0]
    off_axis = np.linalg.norm(cross(v, best.axis), axis=1)
    if np.median(off_axis) < _MIN_OFF_AXIS:
        raise CalibrationError(
            f'degenerate configuration: the rays are nearly along the axis (median angle '
            f'{np.degrees(np.arcsin(np.median(off_axis))):.2f} deg), coplanarity cannot fix it')
    res = coplanarity_residual(v, p, best.axis, best.rotation, best.t_perp)
    essential = skew(best.axis) @ best.rotation
    return AxisEstimate(best.axis, best.rotation, best.t_perp, inliers, float(np.sqrt(np.mean(res ** 2))),
                        tuple(scored), method, essential)


def _estimate(method: str, rays: object, points: object, refine: bool) -> AxisEstimate:
    solver, minimum, dim = _SOLVERS[method]
    v = _rays(rays, minimum=minimum)
    p = _points(points, len(v), dim=dim)
    p3 = _pad(p)
    hyps = solver(v, p)
    everyone = np.ones(len(v), dtype=bool)
    if not refine:
        return _finish(_best(hyps, v, p3), v, p3, everyone, method)
    # polish every root (the 8-point method has up to 10): the smallest residual before the
    # polish is not always the basin of the smallest residual after it
    polished = []
    for hyp in hyps:
        try:
            start = _finish(hyp, v, p3, everyone, method)
            polished.append(_finish(refine_axis(v, p3, start), v, p3, everyone, method))
        except CalibrationError:
            continue
    if not polished:
        _best(hyps, v, p3)  # raises the reason
        return _finish(hyps[0], v, p3, everyone, method)
    return min(polished, key=lambda e: e.residual_rms)


def axis_11_point(rays: np.ndarray, points: np.ndarray, *, refine: bool = False) -> AxisEstimate:
    """11-point linear algorithm (Agrawal eq. 7), least squares for N > 11.

    Args:
        rays: (N, 3) unit camera rays, N >= 11.
        points: (N, 3) non-coplanar target points in the target frame.
        refine: polish the result by least squares on the geometric residual (``axis_refine``).

    Returns:
        :class:`AxisEstimate` with ``E`` projected onto the essential-like matrices.

    Raises:
        CalibrationError: too few / non-finite / non-unit input, coplanar points, rank < 11,
            rays along the axis.
    """
    return _estimate('11point', rays, points, refine)


def axis_8_point(rays: np.ndarray, points: np.ndarray, *, refine: bool = False) -> AxisEstimate:
    """8-point algorithm (Agrawal eq. 8): five-point polynomial solver on the 4-D null space.

    For N > 8 the null space is spanned by the four smallest right singular vectors;
    of the (up to 10) real solutions the one with the smallest RMS residual is kept.
    With many noisy points that 4-D least-squares space is a poor one (the method is
    meant for minimal samples): use :func:`ransac_axis` or ``refine=True`` there.

    Args:
        rays: (N, 3) unit camera rays, N >= 8.
        points: (N, 3) non-coplanar target points in the target frame.
        refine: polish the result by least squares on the geometric residual (``axis_refine``).

    Raises:
        CalibrationError: as :func:`axis_11_point` (rank < 8), or no real solution.
    """
    return _estimate('8point', rays, points, refine)


def axis_planar(rays: np.ndarray, board_points_2d: np.ndarray, *, refine: bool = False) -> AxisEstimate:
    """Planar-grid 8-point algorithm (Agrawal §6.1): one pose of a board with ``P_z = 0``.

    Args:
        rays: (N, 3) unit camera rays, N >= 8.
        board_points_2d: (N, 2) board coordinates ``(P_x, P_y)``, not collinear.
        refine: polish the result by least squares on the geometric residual (``axis_refine``).

    Returns:
        An estimate whose four candidates are two mirror poses (the board reflected in a
        plane orthogonal to the axis: same ``axis`` and ``t_perp``, rotations ``R`` and
        ``H R diag(1, 1, -1)``, ``H = I - 2 A A^T``), each with its twisted pair. Both
        mirror poses satisfy coplanarity exactly (they coincide for a board orthogonal to
        the axis), so the top-level rotation is *one of the two* cheirality-1 candidates:
        the layer-thickness step must try both.

    Raises:
        CalibrationError: too few / bad input, collinear board points, rank < 8.
    """
    return _estimate('planar', rays, board_points_2d, refine)


# -------------------------------------------------------------------- RANSAC
def ransac_axis(rays: np.ndarray, points: np.ndarray, *, method: str = '8point', threshold: float = 2e-3,
                iterations: int = 200, rng: np.random.Generator | int | None = None,
                refit: bool = True, refine: bool = False) -> AxisEstimate:
    """RANSAC around :func:`axis_8_point`, :func:`axis_11_point` or :func:`axis_planar` (Agrawal §3.2).

    Each iteration solves a minimal sample (8, 11 or 8 points); every real solution is
    scored on all points by the number with ``|residual| < threshold`` (ties: smaller
    truncated squared residual). The best hypothesis is then re-estimated on its
    inliers with the same method (least squares) as long as that does not lose consensus.

    Args:
        rays: (N, 3) unit camera rays.
        points: (N, 3) target points, or (N, 2) board points for ``method='planar'``.
        method: ``'8point'``, ``'11point'`` or ``'planar'``.
        threshold: inlier bound on the coplanarity residual (radians of camera ray, about
            pixel error / focal length in pixels).
        iterations: number of minimal samples.
        rng: generator or seed; the result is deterministic for a given seed.
        refit: re-estimate on the inliers of the best hypothesis.
        refine: then polish by least squares on the geometric residual over the inliers
            (``axis_refine``; inliers re-selected once with the polished pose).

    Returns:
        :class:`AxisEstimate` with ``inliers`` and the RMS residual over them.

    Raises:
        CalibrationError: bad input (as the direct methods), or no hypothesis with more
            inliers than the minimal sample ("no consensus").
    """
    if method not in _SOLVERS:
        raise CalibrationError(f'unknown method {method!r} (expected one of {sorted(_SOLVERS)})')
    if not (isinstance(threshold, (int, float)) and np.isfinite(threshold) and threshold > 0.0):
        raise CalibrationError(f'threshold must be a positive number, got {threshold!r}')
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise CalibrationError(f'iterations must be a positive integer, got {iterations!r}')
    solver, minimum, dim = _SOLVERS[method]
    v = _rays(rays, minimum=minimum)
    p = _points(points, len(v), dim=dim)
    p3 = _pad(p)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    t2 = float(threshold) ** 2

    def score(hyp: Hypothesis) -> tuple[int, float, np.ndarray]:
        r2 = hypothesis_residual(hyp[0], hyp[1], v, p3) ** 2
        inl = r2 < t2
        return int(inl.sum()), float(np.minimum(r2, t2).sum()), inl

    best = None
    for _ in range(int(iterations)):
        sample = gen.choice(len(v), size=minimum, replace=False)
        try:
            hyps = solver(v[sample], p[sample])
        except CalibrationError:
            continue  # a degenerate sample
        for hyp in hyps:
            count, cost, inl = score(hyp)
            if best is None or (count, -cost) > (best[0], -best[1]):
                best = (count, cost, inl, hyp)
    if best is None or best[0] <= minimum:
        found = 0 if best is None else best[0]
        raise CalibrationError(f'RANSAC found no consensus: the best hypothesis has {found} inliers of {len(v)} '
                               f'at threshold {threshold:g} after {iterations} iterations')
    count, cost, inl, hyp = best
    for _ in range(3 if refit else 0):
        try:
            cand = _best(solver(v[inl], p[inl]), v[inl], p3[inl])
        except CalibrationError:
            break
        c_count, c_cost, c_inl = score(cand)
        if (c_count, -c_cost) < (count, -cost):
            break
        same = np.array_equal(c_inl, inl)
        count, cost, inl, hyp = c_count, c_cost, c_inl, cand
        if same:
            break
    est = _finish(hyp, v, p3, inl, method)
    for _ in range(2 if refine else 0):
        hyp = refine_axis(v, p3, est)
        new_inl = hypothesis_residual(hyp[0], hyp[1], v, p3) ** 2 < t2
        if new_inl.sum() <= minimum:
            break
        same = np.array_equal(new_inl, est.inliers)
        est = _finish(hyp, v, p3, new_inl, method)
        if same:
            break
    return est

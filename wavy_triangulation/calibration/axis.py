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

Decompositions: ``E`` up to scale gives the two rotations of an essential matrix,
``R`` and its twisted pair ``R_A(pi) R``, each with both signs of ``A``. With the
axis oriented towards the rays (``A . v > 0``, a ray that reaches the port) two
remain, and exactly one of them puts every point on the same side of the axis
as its ray (the *radial cheirality*: the light path leaves the port on the ray's
side and moves away from the axis). Candidates are therefore ordered by the
fraction of points that pass this test. A planar target adds a second, exact
ambiguity that coplanarity cannot resolve (see :func:`axis_planar`).

Residual: ``r = v . (A x Pc) / |Pc_perp|`` with ``Pc = R P + t_perp``: the
tangential distance of the ray from the point's plane through the axis, in
radians of camera ray (about pixel noise / focal length), independent of the
distance of the point.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import CalibrationError
from .five_point import essential_in_span

_RANK_TOL = 1e-9          # relative singular value below which the linear system counts as rank-deficient
_FLAT_TOL = 1e-6          # relative spread below which the target points count as coplanar / collinear
_MIN_OFF_AXIS = 1e-2      # median |v x A| below this: rays (nearly) along the axis
_W = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class PoseCandidate:
    """One decomposition of the coplanarity solution.

    Attributes:
        axis: (3,) unit axis ``A`` in the camera frame.
        rotation: (3, 3) target -> camera rotation ``R`` (det +1).
        t_perp: (3,) translation component orthogonal to ``A``.
        cheirality: fraction of (inlier) points on the same side of the axis as their
            rays (1 for the physical decomposition, 0 for its twisted pair); NaN if not scored.
    """

    axis: np.ndarray
    rotation: np.ndarray
    t_perp: np.ndarray
    cheirality: float = float('nan')


@dataclass(frozen=True, eq=False)
class AxisEstimate:
    """Result of an axis computation (the first candidate's pose is repeated at the top level).

    Attributes:
        axis: (3,) unit axis in the camera frame, oriented so that ``A . v > 0`` for the rays.
        rotation: (3, 3) target -> camera rotation of the best candidate.
        t_perp: (3,) translation orthogonal to the axis of the best candidate.
        inliers: (N,) bool, the points used (all True outside RANSAC).
        residual_rms: RMS coplanarity residual over the inliers (radians of camera ray).
        candidates: every decomposition with this axis orientation, best radial
            cheirality first: 2 for 3D targets (``R`` and its twisted pair), 4 for a
            planar target (two mirror poses, each with its twisted pair). The layer
            thickness step (§4, positive thicknesses) picks among the cheirality-1 ones.
        method: ``'11point'``, ``'8point'`` or ``'planar'``.
    """

    axis: np.ndarray
    rotation: np.ndarray
    t_perp: np.ndarray
    inliers: np.ndarray
    residual_rms: float
    candidates: tuple[PoseCandidate, ...] = field(default=())
    method: str = ''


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
    return q, centre, spread, np.linalg.svd(q, compute_uv=False)


def _null_space(b: np.ndarray, dim: int, rank: int) -> np.ndarray:
    """(12 or 9, dim) right singular vectors of the ``dim`` smallest singular values of ``b``."""
    _, sv, vt = np.linalg.svd(b, full_matrices=True)
    if len(sv) < rank or sv[rank - 1] <= _RANK_TOL * sv[0]:
        raise CalibrationError(
            f'degenerate configuration: the coplanarity system has rank < {rank} '
            '(points collinear, rays parallel to each other, or all rays along the axis)')
    return vt[-dim:].T


# ------------------------------------------------------------- decomposition
def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def decompose(E: np.ndarray, s: np.ndarray) -> tuple[PoseCandidate, ...]:
    """All four ``(A, R, t_perp)`` with ``[A]_x R ~ E`` (eq. 6), like an essential matrix.

    Args:
        E: (3, 3) coplanarity matrix, any scale and sign (projected to the nearest
            essential-like matrix first).
        s: (3,) the vector estimated together with ``E`` (same scale).

    Returns:
        Four candidates: ``(A1, R1), (-A1, R1), (A2, R2), (-A2, R2)`` where ``R2`` is the
        twisted pair of ``R1`` and ``A2 = -A1``; ``t_perp = s x A`` after rescaling
        ``E`` to singular values (1, 1, 0). Cheirality is not scored (NaN).
    """
    E = np.asarray(E, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    u, sv, vt = np.linalg.svd(E)
    scale = 0.5 * (sv[0] + sv[1])
    if not np.isfinite(scale) or scale <= 0.0 or sv[1] <= _RANK_TOL * sv[0]:
        raise CalibrationError('degenerate configuration: E has rank < 2, no axis can be recovered')
    u = u * np.sign(np.linalg.det(u))
    vt = vt * np.sign(np.linalg.det(vt))
    e_unit = u @ np.diag([1.0, 1.0, 0.0]) @ vt
    sign = np.sign(np.sum(e_unit * E)) or 1.0  # e_unit and E agree up to a positive scale
    e_unit, s_unit = sign * e_unit, s / scale
    out = []
    for rot in (u @ _W @ vt, u @ _W.T @ vt):
        m = e_unit @ rot.T  # = [A]_x
        a = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]) * 0.5
        a /= np.linalg.norm(a)
        for sgn in (1.0, -1.0):  # [-A]_x R = -E: same constraint with s -> -s, t_perp unchanged
            out.append(PoseCandidate(sgn * a, rot, np.cross(sgn * s_unit, sgn * a)))
    return tuple(out)


def _oriented(cands: tuple[PoseCandidate, ...], rays: np.ndarray) -> list[PoseCandidate]:
    """Candidates whose axis points towards the rays (``sum v . A > 0``: the rays reach the port)."""
    mean_ray = rays.sum(axis=0)
    return [c for c in cands if float(c.axis @ mean_ray) > 0.0]


def coplanarity_residual(rays: np.ndarray, points: np.ndarray, axis: np.ndarray, rotation: np.ndarray,
                         t_perp: np.ndarray) -> np.ndarray:
    """(N,) signed residual ``v . (A x Pc) / |Pc_perp|`` of eq. 5, ``Pc = R P + t_perp``.

    ``points`` may be (N, 3) or planar (N, 2) (z = 0). Radians of camera ray; points
    on the axis (``Pc_perp = 0``) get the unnormalised value.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1] == 2:
        p = np.concatenate([p, np.zeros(p.shape[:-1] + (1,))], axis=-1)
    pc = p @ np.asarray(rotation).T + t_perp
    perp = pc - (pc @ axis)[:, None] * axis
    norm = np.linalg.norm(perp, axis=1)
    return np.einsum('ij,ij->i', rays, np.cross(axis, pc)) / np.where(norm > 0.0, norm, 1.0)


def _cheirality(c: PoseCandidate, rays: np.ndarray, points: np.ndarray) -> float:
    p = points if points.shape[1] == 3 else np.concatenate([points, np.zeros((len(points), 1))], axis=1)
    pc = p @ c.rotation.T + c.t_perp
    pc_perp = pc - (pc @ c.axis)[:, None] * c.axis
    v_perp = rays - (rays @ c.axis)[:, None] * c.axis
    return float(np.mean(np.einsum('ij,ij->i', pc_perp, v_perp) > 0.0))


def _poses_from_es(E: np.ndarray, s: np.ndarray, rays: np.ndarray) -> list[PoseCandidate]:
    return _oriented(decompose(E, s), rays)


# --------------------------------------------------------------- the solvers
def _system_3d(rays: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Eq. 7: rows ``[P^T (x) v^T, v^T]`` (row-major ``E``) on normalised points; the points must be 3D."""
    q, centre, spread, sv = _normalised(points)
    if sv[2] <= _FLAT_TOL * sv[0]:
        raise CalibrationError('degenerate configuration: the target points are coplanar; use axis_planar')
    b = np.concatenate([np.einsum('ni,nj->nij', rays, q).reshape(len(rays), 9), rays], axis=1)
    return b, centre, spread


def _unnormalise(e: np.ndarray, s: np.ndarray, centre: np.ndarray, spread: float) -> tuple[np.ndarray, np.ndarray]:
    """Undo ``P = spread P' + centre``: ``E = E'/spread``, ``s = s' - E centre``."""
    e = e / spread
    return e, s - e[:, :centre.size] @ centre


def _solve_11(rays: np.ndarray, points: np.ndarray) -> list[list[PoseCandidate]]:
    # Eq. 7: the right null vector of B (N x 12, rank 11), E projected onto the essential-like set.
    b, centre, spread = _system_3d(rays, points)
    x = _null_space(b, 1, 11)[:, 0]
    e, s = _unnormalise(x[:9].reshape(3, 3), x[9:], centre, spread)
    return [_poses_from_es(e, s, rays)]


def _solve_8(rays: np.ndarray, points: np.ndarray) -> list[list[PoseCandidate]]:
    # Eq. 8: [E; s] = l1 V1 + l2 V2 + l3 V3 + V4 on the 4-D null space, l_i from the five-point system.
    b, centre, spread = _system_3d(rays, points)
    basis = _null_space(b, 4, 8)  # (12, 4)
    out = []
    for coeffs in essential_in_span(basis[:9].T.reshape(4, 3, 3)):
        x = basis @ coeffs
        e, s = _unnormalise(x[:9].reshape(3, 3), x[9:], centre, spread)
        try:
            out.append(_poses_from_es(e, s, rays))
        except CalibrationError:
            continue
    return out


def _solve_planar(rays: np.ndarray, points: np.ndarray) -> list[list[PoseCandidate]]:
    # §6.1: P_z = 0 drops columns 7-9 of B; B' (N x 9, rank 8) gives c1 = A x r1, c2 = A x r2 and s
    # up to one scale k. The third column follows from det(E) = 0 and the Demazure constraints; here
    # they are solved in closed form: A ~ c1 x c2 (A^T E = 0), r_j = l (c_j x A) + a_j A with
    # |r1| = |r2| = 1, r1 . r2 = 0, i.e. (ab - c^2) m^2 - (a + b) m + 1 = 0 in m = l^2 (the smaller
    # root is the one with a_j real). a_j -> -a_j (the paper's pair of E differing in the sign of
    # the last column) is an exact mirror ambiguity of a planar target, kept as a candidate.
    q, centre, spread, sv = _normalised(points)
    if sv[1] <= _FLAT_TOL * sv[0]:
        raise CalibrationError('degenerate configuration: the board points are collinear')
    b = np.concatenate([np.einsum('ni,nj->nij', rays, q).reshape(len(rays), 6), rays], axis=1)
    x = _null_space(b, 1, 8)[:, 0]
    cols, s = _unnormalise(x[:6].reshape(3, 2), x[6:], centre, spread)
    c1, c2 = cols[:, 0], cols[:, 1]
    axis = np.cross(c1, c2)
    norm = np.linalg.norm(axis)
    if norm <= _RANK_TOL * np.linalg.norm(c1) * np.linalg.norm(c2):
        raise CalibrationError('degenerate configuration: the first two columns of E are parallel')
    axis = axis / norm
    if float(axis @ rays.sum(axis=0)) < 0.0:
        axis = -axis
    p1, p2 = np.cross(c1, axis), np.cross(c2, axis)
    a, bb, c = p1 @ p1, p2 @ p2, p1 @ p2
    m = 2.0 / ((a + bb) + np.sqrt((a - bb) ** 2 + 4.0 * c * c))
    al1 = np.sqrt(max(1.0 - m * a, 0.0))
    al2 = -np.sign(c) * np.sqrt(max(1.0 - m * bb, 0.0)) if al1 > 0.0 else np.sqrt(max(1.0 - m * bb, 0.0))
    poses = []
    for lam in (np.sqrt(m), -np.sqrt(m)):
        for mirror in (1.0, -1.0):
            r1 = lam * p1 + mirror * al1 * axis
            r2 = lam * p2 + mirror * al2 * axis
            u, _, vt = np.linalg.svd(np.column_stack([r1, r2, np.cross(r1, r2)]))
            rot = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
            poses.append(PoseCandidate(axis, rot, np.cross(lam * s, axis)))
    return [poses]


_SOLVERS = {'11point': (_solve_11, 11, 3), '8point': (_solve_8, 8, 3), 'planar': (_solve_planar, 8, 2)}


def _finish(poses: list[PoseCandidate], rays: np.ndarray, points: np.ndarray, inliers: np.ndarray,
            method: str) -> AxisEstimate:
    v, p = rays[inliers], points[inliers]
    scored = sorted((PoseCandidate(c.axis, c.rotation, c.t_perp, _cheirality(c, v, p)) for c in poses),
                    key=lambda c: -c.cheirality)
    best = scored[0]
    off_axis = np.linalg.norm(np.cross(v, best.axis), axis=1)
    if np.median(off_axis) < _MIN_OFF_AXIS:
        raise CalibrationError(
            f'degenerate configuration: the rays are nearly along the axis (median angle '
            f'{np.degrees(np.arcsin(np.median(off_axis))):.2f} deg), coplanarity cannot fix it')
    res = coplanarity_residual(v, p, best.axis, best.rotation, best.t_perp)
    return AxisEstimate(best.axis, best.rotation, best.t_perp, inliers, float(np.sqrt(np.mean(res ** 2))),
                        tuple(scored), method)


def _best_by_residual(sets: list[list[PoseCandidate]], rays: np.ndarray, points: np.ndarray) -> list[PoseCandidate]:
    sets = [ps for ps in sets if ps]
    if not sets:
        raise CalibrationError('degenerate configuration: the polynomial system has no real solution')
    costs = [np.mean(coplanarity_residual(rays, points, ps[0].axis, ps[0].rotation, ps[0].t_perp) ** 2)
             for ps in sets]
    return sets[int(np.argmin(costs))]


def _estimate(method: str, rays: object, points: object) -> AxisEstimate:
    solver, minimum, dim = _SOLVERS[method]
    v = _rays(rays, minimum=minimum)
    p = _points(points, len(v), dim=dim)
    poses = _best_by_residual(solver(v, p), v, p)
    return _finish(poses, v, p, np.ones(len(v), dtype=bool), method)


def axis_11_point(rays: np.ndarray, points: np.ndarray) -> AxisEstimate:
    """11-point linear algorithm (Agrawal eq. 7), least squares for N > 11.

    Args:
        rays: (N, 3) unit camera rays, N >= 11.
        points: (N, 3) non-coplanar target points in the target frame.

    Raises:
        CalibrationError: too few / non-finite / non-unit input, coplanar points, rank < 11.
    """
    return _estimate('11point', rays, points)


def axis_8_point(rays: np.ndarray, points: np.ndarray) -> AxisEstimate:
    """8-point algorithm (Agrawal eq. 8): five-point polynomial solver on the 4-D null space.

    For N > 8 the null space is spanned by the four smallest right singular vectors;
    of the (up to 10) real solutions the one with the smallest RMS residual is kept.

    Args:
        rays: (N, 3) unit camera rays, N >= 8.
        points: (N, 3) non-coplanar target points in the target frame.
    """
    return _estimate('8point', rays, points)


def axis_planar(rays: np.ndarray, board_points_2d: np.ndarray) -> AxisEstimate:
    """Planar-grid 8-point algorithm (Agrawal §6.1): one pose of a board with ``P_z = 0``.

    Args:
        rays: (N, 3) unit camera rays, N >= 8.
        board_points_2d: (N, 2) board coordinates ``(P_x, P_y)``, not collinear.

    Returns:
        An estimate whose four candidates are two mirror poses (the board reflected in a
        plane orthogonal to the axis: the same ``t_perp``, rotations ``R`` and
        ``H R diag(1, 1, -1)``, ``H = I - 2 A A^T``), each with its twisted pair. Both
        mirror poses satisfy coplanarity exactly, so the top-level rotation is one of the
        two cheirality-1 candidates; the layer-thickness step decides between them.
    """
    return _estimate('planar', rays, board_points_2d)


# -------------------------------------------------------------------- RANSAC
def ransac_axis(rays: np.ndarray, points: np.ndarray, *, method: str = '8point', threshold: float = 2e-3,
                iterations: int = 200, rng: np.random.Generator | int | None = None,
                refit: bool = True) -> AxisEstimate:
    """RANSAC around :func:`axis_8_point`, :func:`axis_11_point` or :func:`axis_planar` (§3.2).

    Each iteration solves a minimal sample (8, 11 or 8 points); every real solution is
    scored on all points by the number of ``|residual| < threshold`` (ties: smaller
    truncated squared residual). The best hypothesis is then re-estimated on its
    inliers with the same method (least squares over the inliers) while that keeps
    at least as many inliers.

    Args:
        rays: (N, 3) unit camera rays.
        points: (N, 3) target points, or (N, 2) board points for ``method='planar'``.
        method: ``'8point'``, ``'11point'`` or ``'planar'``.
        threshold: inlier bound on the coplanarity residual (radians of camera ray,
            about pixel error / focal length in pixels).
        iterations: number of minimal samples.
        rng: generator or seed; the result is deterministic for a given seed.
        refit: re-estimate on the inliers of the best hypothesis.

    Raises:
        CalibrationError: bad input (as the direct methods), or no hypothesis with more
            inliers than the minimal sample ("no consensus").
    """
    if method not in _SOLVERS:
        raise CalibrationError(f'unknown method {method!r} (expected one of {sorted(_SOLVERS)})')
    if not (np.isfinite(threshold) and threshold > 0.0):
        raise CalibrationError(f'threshold must be a positive number, got {threshold!r}')
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise CalibrationError(f'iterations must be a positive integer, got {iterations!r}')
    solver, minimum, dim = _SOLVERS[method]
    v = _rays(rays, minimum=minimum)
    p = _points(points, len(v), dim=dim)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    t2 = threshold * threshold

    def score(poses: list[PoseCandidate]) -> tuple[int, float, np.ndarray]:
        r2 = coplanarity_residual(v, p, poses[0].axis, poses[0].rotation, poses[0].t_perp) ** 2
        inl = r2 < t2
        return int(inl.sum()), float(np.minimum(r2, t2).sum()), inl

    best: tuple[int, float, np.ndarray, list[PoseCandidate]] | None = None
    for _ in range(int(iterations)):
        sample = gen.choice(len(v), size=minimum, replace=False)
        try:
            sets = solver(v[sample], p[sample])
        except CalibrationError:
            continue  # a degenerate sample
        for poses in sets:
            if not poses:
                continue
            count, cost, inl = score(poses)
            if best is None or (count, -cost) > (best[0], -best[1]):
                best = (count, cost, inl, poses)
    if best is None or best[0] <= minimum:
        found = 0 if best is None else best[0]
        raise CalibrationError(f'RANSAC found no consensus: best hypothesis has {found} inliers of {len(v)} '
                               f'at threshold {threshold:g} after {iterations} iterations')
    count, cost, inl, poses = best
    for _ in range(3 if refit else 0):
        try:
            cand = _best_by_residual(solver(v[inl], p[inl]), v[inl], p[inl])
        except CalibrationError:
            break
        c_count, c_cost, c_inl = score(cand)
        if (c_count, -c_cost) < (count, -cost) or np.array_equal(c_inl, inl):
            if (c_count, -c_cost) >= (count, -cost):
                poses = cand
            break
        count, cost, inl, poses = c_count, c_cost, c_inl, cand
    return _finish(poses, v, p, inl, method)

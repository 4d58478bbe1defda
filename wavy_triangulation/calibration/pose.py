"""Results of the axis step and the decompositions of the coplanarity matrix.

Agrawal et al. 2012 §3.1 and §6.1. ``E = [A]_x R`` and ``s = A x t`` are known up
to one common scale (and sign) after the linear / polynomial solve; this module
turns them into poses ``(A, R, t_perp)``, ``t_perp = s x A = t - (t.A) A``.

3D target: ``E`` decomposes like an essential matrix into ``R`` and its twisted
pair ``R_A(pi) R``, each with both signs of ``A`` (:func:`decompose`, four
candidates). With the axis oriented towards the rays (``A . v > 0``: a ray that
reaches the port) two remain, and exactly one of them puts every point on the
ray's side of the axis (*radial cheirality*: the light path leaves the port on
the ray's side and moves away from the axis).

Planar target (``P_z = 0``): only ``c1 = A x r1``, ``c2 = A x r2`` are observed, and
reflecting the board in a plane orthogonal to ``A`` (``r_j -> H r_j``,
``H = I - 2 A A^T``) changes no perpendicular component, so it satisfies the
coplanarity constraint exactly: two mirror poses, each with its twisted pair.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import CalibrationError

_RANK_TOL = 1e-9  # relative singular value below which a matrix counts as rank-deficient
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
        essential: (3, 3) ``E = [A]_x R`` of the best candidate (third column of no
            consequence for a planar target).
    """

    axis: np.ndarray
    rotation: np.ndarray
    t_perp: np.ndarray
    inliers: np.ndarray
    residual_rms: float
    candidates: tuple[PoseCandidate, ...] = field(default=())
    method: str = ''
    essential: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (broadcast), cheaper than ``np.cross`` for small inputs."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def skew(a: np.ndarray) -> np.ndarray:
    """(3, 3) ``[a]_x`` with ``[a]_x b = a x b``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def hypothesis_residual(E: np.ndarray, s: np.ndarray, rays: np.ndarray, points3: np.ndarray) -> np.ndarray:
    """(N,) residual of a hypothesis ``(E, s)`` of any scale: ``v . w / |w|``, ``w = E P + s``.

    Since ``E P + s = A x (R P + t)``, this equals :func:`coplanarity_residual` of every
    decomposition of ``(E, s)`` up to sign.
    """
    w = points3 @ E.T + s
    norm = np.sqrt(np.einsum('ij,ij->i', w, w))
    return np.einsum('ij,ij->i', rays, w) / np.where(norm > 0.0, norm, 1.0)


def coplanarity_residual(rays: np.ndarray, points: np.ndarray, axis: np.ndarray, rotation: np.ndarray,
                         t_perp: np.ndarray) -> np.ndarray:
    """(N,) signed residual ``v . (A x Pc) / |A x Pc|`` of eq. 5, ``Pc = R P + t_perp``.

    ``rays`` (N, 3) unit, ``points`` (N, 3) or planar (N, 2) (``z = 0``). The value is the
    tangential offset of the ray from the point's plane through the axis, in radians of
    camera ray (about pixel error / focal length); points on the axis get the unnormalised value.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1] == 2:
        p = np.concatenate([p, np.zeros(p.shape[:-1] + (1,))], axis=-1)
    axis = np.asarray(axis, dtype=np.float64)
    return hypothesis_residual(skew(axis) @ np.asarray(rotation), cross(axis, t_perp), np.asarray(rays), p)


def cheirality(c: PoseCandidate, rays: np.ndarray, points3: np.ndarray) -> float:
    """Fraction of points with ``Pc_perp . v_perp > 0`` (same side of the axis as the ray)."""
    pc = points3 @ c.rotation.T + c.t_perp
    pc_perp = pc - (pc @ c.axis)[:, None] * c.axis
    v_perp = rays - (rays @ c.axis)[:, None] * c.axis
    return float(np.mean(np.einsum('ij,ij->i', pc_perp, v_perp) > 0.0))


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

    Raises:
        CalibrationError: ``E`` has rank < 2.
    """
    E = np.asarray(E, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    u, sv, vt = np.linalg.svd(E)
    scale = 0.5 * (sv[0] + sv[1])
    if not np.isfinite(scale) or scale <= 0.0 or sv[1] <= _RANK_TOL * sv[0]:
        raise CalibrationError('degenerate configuration: E has rank < 2, no axis can be recovered')
    u = u * np.sign(np.linalg.det(u))
    vt = vt * np.sign(np.linalg.det(vt))
    e_unit = (u[:, :2] * [1.0, 1.0]) @ vt[:2]
    if np.sum(e_unit * E) < 0.0:  # make e_unit = E / scale (the pair (E, s) fixes the sign)
        e_unit = -e_unit
    s_unit = s / scale
    out = []
    for rot in (u @ _W @ vt, u @ _W.T @ vt):
        m = e_unit @ rot.T  # = [A]_x
        a = 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
        a /= np.linalg.norm(a)
        t_perp = cross(s_unit, a)  # (-A, R) pairs with -s: (-s) x (-A) = s x A
        out.append(PoseCandidate(a, rot, t_perp))
        out.append(PoseCandidate(-a, rot, t_perp))
    return tuple(out)


def planar_poses(E: np.ndarray, s: np.ndarray, rays: np.ndarray) -> list[PoseCandidate]:
    """The four poses of a planar-target hypothesis (Agrawal §6.1), axis oriented towards the rays.

    ``E`` (3, 3) holds ``c1 = k A x r1``, ``c2 = k A x r2`` in its first two columns (third
    ignored), ``s = k A x t``, one unknown scale ``k``. The paper completes ``E`` with
    ``det(E) = 0`` and two Demazure quadrics (a quartic). The same constraints in closed
    form: ``A ~ c1 x c2`` (``A^T E = 0``), ``r_j = l (c_j x A) + a_j A`` with ``l = 1/k`` and
    ``|r1| = |r2| = 1``, ``r1 . r2 = 0``, i.e. ``(ab - c^2) m^2 - (a + b) m + 1 = 0`` in ``m = l^2``
    (``a = |p1|^2, b = |p2|^2, c = p1 . p2``, ``p_j = c_j x A``); only the smaller root gives
    real ``a_j``. ``(a1, a2) -> -(a1, a2)`` is the paper's pair of ``E`` differing in the sign of
    the last column: the mirror pose; ``l -> -l`` is the twisted pair.

    Raises:
        CalibrationError: ``c1`` and ``c2`` are parallel (degenerate).
    """
    c1, c2 = E[:, 0], E[:, 1]
    axis = cross(c1, c2)
    norm = np.linalg.norm(axis)
    if not norm > _RANK_TOL * np.linalg.norm(c1) * np.linalg.norm(c2):
        raise CalibrationError('degenerate configuration: the first two columns of E are parallel')
    axis = axis / norm
    if float(axis @ rays.sum(axis=0)) < 0.0:
        axis = -axis
    p1, p2 = cross(c1, axis), cross(c2, axis)
    a, b, c = p1 @ p1, p2 @ p2, p1 @ p2
    m = 2.0 / ((a + b) + np.sqrt((a - b) ** 2 + 4.0 * c * c))
    al1 = np.sqrt(max(1.0 - m * a, 0.0))
    al2 = np.sqrt(max(1.0 - m * b, 0.0))
    if al1 > 0.0 and c != 0.0:
        al2 = -np.sign(c) * al2  # a1 a2 = -m c
    poses = []
    for lam in (np.sqrt(m), -np.sqrt(m)):
        for mirror in (1.0, -1.0):
            r1 = lam * p1 + mirror * al1 * axis
            r2 = lam * p2 + mirror * al2 * axis
            u, _, vt = np.linalg.svd(np.column_stack([r1, r2, cross(r1, r2)]))
            rot = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
            poses.append(PoseCandidate(axis, rot, cross(lam * s, axis)))
    return poses

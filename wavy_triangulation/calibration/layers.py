"""Flat-port layer thicknesses and axial translation: Agrawal et al. 2012 §4.

After the axis step (§3) the port axis ``A`` (unit, pointing from the camera into
the water), the board rotation ``R`` and the translation ``t_perp`` orthogonal to
``A`` are known. With known indices ``mu_0 .. mu_k`` every light path can be traced
on its plane of refraction (POR): ``z_1 = A``, ``z_2`` the radial direction of the
camera ray, Snell invariant ``p = mu_0 sin(theta_0)``, ``sin(theta_i) = p / mu_i``.
The board point ``P_c = R P + t_perp`` has POR coordinates ``u = (u_x, u_y)`` and the
true point is ``u + alpha z_p`` (``t = t_perp + alpha A``). The flat refraction
constraint (FRC, eq. 9), with ``q_n = sum_i d_i vp_i / c_i = (sum_i d_i tan(theta_i), D)``,

    vp_n x (u + alpha z_p - q_n) = 0
    <=>  sum_i d_i (s_n - c_n tan(theta_i)) - alpha s_n = s_n u_y - c_n u_x,

(``s_n, c_n`` = sine, cosine of the outer ray; 2-D cross ``a x b = a_x b_y - a_y b_x``)
is one *linear* equation per correspondence in ``d_0 .. d_{k-1}`` and ``alpha``
(eq. 10 Case 1, eq. 11 Case 2, eq. 12 Case 3). Its residual is the perpendicular
distance (m) of the point from the outer ray. A layer whose index equals the outer
index has a zero column (``vp_i || vp_n``): its thickness is unobservable (``d_0`` in
Case 2, ``mu_2 = mu_0``) and is returned as NaN. Of the (up to 4) rotation
candidates of the axis step, the right one gives positive thicknesses and a board
beyond the port (§5.1: ``alpha > sum d_i``, ``d_i > 0``).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..geometry import FlatPortHousing
from .errors import CalibrationError


class LayerError(CalibrationError):
    """Bad input to, or an infeasible result of, the §4 layer solve."""


_SAME_INDEX = 1e-12


@dataclass(frozen=True)
class LayerSolution:
    """Result of :func:`solve_layers` (lengths in metres).

    Attributes:
        distances: (k,) ``d_0 .. d_{k-1}``; NaN for unobservable layers (index = outer index).
        observable: (k,) bool, False where the FRC does not constrain the layer.
        alphas: (V,) translation along the axis, one per board view.
        translations: (V, 3) full board translations ``t_perp + alpha A``.
        rms_residual: RMS perpendicular distance of the points from their outer rays (m).
        feasible: every observable thickness > 0 and every point beyond the port.
    """

    distances: np.ndarray
    observable: np.ndarray
    alphas: np.ndarray
    translations: np.ndarray
    rms_residual: float
    feasible: bool

    @property
    def alpha(self) -> float:
        """The axial translation of the first (usually only) view."""
        return float(self.alphas[0])

    @property
    def translation(self) -> np.ndarray:
        """(3,) full translation of the first view."""
        return self.translations[0]

    def housing(self, *, normal: np.ndarray, indices: Sequence[float],
                unobservable: float | None = None) -> FlatPortHousing:
        """The housing with these thicknesses; unobservable ones become ``unobservable``."""
        dists = self.distances.copy()
        if not self.observable.all():
            if unobservable is None:
                raise LayerError('the housing has unobservable layer thicknesses '
                                 f'{np.flatnonzero(~self.observable).tolist()}: pass unobservable=<metres>')
            dists[~self.observable] = unobservable
        return FlatPortHousing(normal=np.asarray(normal, float), distances=tuple(dists), indices=tuple(indices))


@dataclass(frozen=True)
class RotationChoice:
    """Result of :func:`choose_rotation`: the index of the chosen candidate, its
    axis (3,), rotation (3, 3), ``t_perp`` (3,), layer solution, and every candidate's
    solution (None: a reflection or an axis pointing back at the camera)."""

    index: int
    axis: np.ndarray
    rotation: np.ndarray
    t_perp: np.ndarray
    solution: LayerSolution
    solutions: tuple[LayerSolution | None, ...]


def checked_array(value: object, shape: tuple[int, ...], name: str,
                  error: type[CalibrationError] = LayerError) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (-1 matches any length), else ``error`` naming ``name``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f'{name} must be numeric, got {type(value).__name__}') from exc
    if arr.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, arr.shape)):
        raise error(f'{name} must have shape {shape}, got {arr.shape}')
    if not np.isfinite(arr).all():
        raise error(f'{name} contains NaN or inf')
    return arr


def checked_unit_vector(value: object, name: str, error: type[CalibrationError] = LayerError) -> np.ndarray:
    """The 3-vector ``value`` normalised to unit length, else ``error`` naming ``name``."""
    vec = checked_array(value, (3,), name, error)
    norm = np.linalg.norm(vec)
    if norm < 1e-12:
        raise error(f'{name} must be a non-zero 3-vector')
    return vec / norm


def checked_rotation(value: object, name: str, error: type[CalibrationError] = LayerError) -> np.ndarray:
    """``value`` as a proper 3x3 rotation matrix (orthonormal, det +1), else ``error`` naming ``name``."""
    mat = checked_array(value, (3, 3), name, error)
    if not np.allclose(mat @ mat.T, np.eye(3), atol=1e-6) or np.linalg.det(mat) < 0:
        raise error(f'{name} must be a proper rotation matrix (orthonormal, det +1)')
    return mat


def _indices(indices: Sequence[float]) -> np.ndarray:
    mu = checked_array(indices, (-1,), 'indices')
    if mu.size < 2 or np.any(mu < 1.0):
        raise LayerError(f'indices must be >= 1 with at least mu_0 and mu_1, got {mu.tolist()}')
    return mu


def frc_rows(rays: np.ndarray, points_cam: np.ndarray, *, axis: np.ndarray,
             indices: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The §4.1 linear FRC system (eq. 9-12) of one view.

    Args:
        rays: (K, 3) unit camera rays ``v_0``.
        points_cam: (K, 3) ``P_c = R P + t_perp`` (camera frame, axial translation missing).
        axis: (3,) unit port axis ``A``.
        indices: (k+1,) ``mu_0 .. mu_k``.

    Returns:
        ``(M (K, k+1), rhs (K,))``: ``M [d_0 .. d_{k-1}, alpha] = rhs``.
    """
    mu = np.asarray(indices, dtype=np.float64)
    v = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    cos0 = v @ axis
    if np.any(cos0 <= 0.0):
        raise LayerError(f'{int(np.sum(cos0 <= 0))} camera rays point away from the port axis '
                         '(wrong axis sign or rays behind the camera)')
    radial = v - cos0[:, None] * axis
    sin0 = np.linalg.norm(radial, axis=-1)
    fallback = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    fallback /= np.linalg.norm(fallback)
    e_r = np.where((sin0 > 1e-12)[:, None], radial / np.maximum(sin0, 1e-300)[:, None], fallback)
    u_x = np.einsum('ij,ij->i', e_r, points_cam)  # negative: point on the far side of the axis
    u_y = points_cam @ axis
    p = mu[0] * sin0  # Snell invariant, the same in every layer
    sin_i = p[:, None] / mu[None, :]
    if np.any(sin_i >= 1.0):
        raise LayerError('a camera ray is totally internally reflected for these indices')
    cos_i = np.sqrt(1.0 - sin_i * sin_i)
    s_n, c_n = sin_i[:, -1], cos_i[:, -1]
    tan_i = sin_i[:, :-1] / cos_i[:, :-1]
    mat = np.concatenate([s_n[:, None] - c_n[:, None] * tan_i, -s_n[:, None]], axis=1)
    return mat, s_n * u_y - c_n * u_x


def solve_layers(rays: np.ndarray | Sequence[np.ndarray], points: np.ndarray | Sequence[np.ndarray], *,
                 axis: np.ndarray, rotation: np.ndarray | Sequence[np.ndarray],
                 t_perp: np.ndarray | Sequence[np.ndarray], indices: Sequence[float],
                 fixed_distances: Mapping[int, float] | None = None,
                 check: bool = True) -> LayerSolution:
    """Layer thicknesses and axial translation(s) by linear least squares (§4.1, eq. 9-12).

    One view: ``rays`` (K, 3) unit camera rays, ``points`` (K, 3) board-frame points,
    ``rotation`` (3, 3), ``t_perp`` (3,). Several views sharing the housing: sequences
    of those (one ``alpha`` per view, common thicknesses). ``axis`` (3,) is the port
    axis, ``indices`` (k+1,) the known ``mu_0 .. mu_k``. ``fixed_distances`` maps layer
    numbers to known thicknesses (moved to the right-hand side).

    Raises:
        LayerError: malformed input, too few points, or (``check``) an infeasible
            result: a negative thickness or a board not beyond the port, which means
            the wrong rotation candidate or degenerate data.
    """
    axis_u = checked_unit_vector(axis, 'axis')
    mu = _indices(indices)
    k = mu.size - 1
    single = np.ndim(rotation) == 2
    ray_list = [rays] if single else list(rays)
    pt_list = [points] if single else list(points)
    rot_list = [rotation] if single else list(rotation)
    tp_list = [t_perp] if single else list(t_perp)
    if not (len(ray_list) == len(pt_list) == len(rot_list) == len(tp_list)) or not ray_list:
        raise LayerError('rays, points, rotation and t_perp must list the same (non-zero) number of views')
    fixed = dict(fixed_distances or {})
    if any(not 0 <= i < k for i in fixed):
        raise LayerError(f'fixed_distances keys must be layer numbers 0..{k - 1}, got {sorted(fixed)}')
    observable = np.abs(mu[:-1] - mu[-1]) > _SAME_INDEX
    free = [i for i in range(k) if observable[i] and i not in fixed]
    free_mu = mu[free]
    if np.unique(np.round(free_mu, 12)).size != free_mu.size:
        raise LayerError(f'layers {free} share a refractive index: only their summed thickness is observable; '
                         'fix all but one with fixed_distances')
    n_views = len(ray_list)
    blocks, rhs_all, pcs = [], [], []
    for j, (r, pt, rot, tp) in enumerate(zip(ray_list, pt_list, rot_list, tp_list)):
        v = checked_array(r, (-1, 3), f'rays[{j}]')
        P = checked_array(pt, (v.shape[0], 3), f'points[{j}]')
        pc = P @ checked_rotation(rot, f'rotation[{j}]').T + checked_array(tp, (3,), f't_perp[{j}]')
        mat, rhs = frc_rows(v, pc, axis=axis_u, indices=mu)
        for i, d in fixed.items():
            rhs = rhs - mat[:, i] * float(d)
        block = np.zeros((v.shape[0], len(free) + n_views))
        block[:, :len(free)] = mat[:, free]
        block[:, len(free) + j] = mat[:, -1]
        blocks.append(block)
        rhs_all.append(rhs)
        pcs.append(pc)
    A = np.concatenate(blocks)
    b = np.concatenate(rhs_all)
    n_unknown = A.shape[1]
    if A.shape[0] <= n_unknown:
        raise LayerError(f'too few points: {A.shape[0]} correspondences for {n_unknown} unknowns (need more)')
    scale = np.linalg.norm(A, axis=0)
    if np.any(scale < 1e-12):
        raise LayerError('degenerate data: a thickness column of the FRC system vanishes')
    x, *_ = np.linalg.lstsq(A / scale, b, rcond=None)
    x = x / scale
    if np.linalg.cond(A / scale) > 1e10:
        raise LayerError('degenerate data: the FRC system is rank deficient (too narrow a field of view?)')
    dists = np.full(k, np.nan)
    for i, d in fixed.items():
        dists[i] = d
    dists[free] = x[:len(free)]
    alphas = x[len(free):]
    known = np.isfinite(dists)
    total = float(np.sum(dists[known]))
    beyond = all(float(np.min(pc @ axis_u)) + a > total for pc, a in zip(pcs, alphas))
    feasible = bool(np.all(dists[known] > 0.0) and beyond)
    resid = A @ x - b
    sol = LayerSolution(distances=dists, observable=observable, alphas=alphas,
                        translations=np.array([checked_array(tp, (3,), 't_perp') for tp in tp_list])
                        + alphas[:, None] * axis_u,
                        rms_residual=float(np.sqrt(np.mean(resid * resid))), feasible=feasible)
    if check and not feasible:
        raise LayerError(f'infeasible layer solution (thicknesses {dists.tolist()}, alphas {alphas.tolist()}): '
                         'a negative thickness or a board not beyond the port means the wrong rotation '
                         'candidate or degenerate data')
    return sol


def choose_rotation(candidates: Sequence[object], rays: np.ndarray, points: np.ndarray, *,
                    indices: Sequence[float], axis: np.ndarray | None = None,
                    fixed_distances: Mapping[int, float] | None = None) -> RotationChoice:
    """Pick the axis step's rotation candidate with positive thicknesses (§3.1, §5.1).

    Args:
        candidates: ``axis.PoseCandidate`` objects (``axis``, ``rotation``, ``t_perp``;
            e.g. ``AxisEstimate.candidates``), or ``(rotation (3, 3), t_perp (3,))`` pairs
            that share ``axis``.
        rays, points, indices, fixed_distances: as in :func:`solve_layers` (one view);
            ``points`` (K, 3) board-frame points (``z = 0`` for a planar board).
        axis: (3,) port axis for candidates without their own.

    Returns:
        The feasible candidate with the smallest FRC residual.

    Raises:
        LayerError: no candidates, or none is feasible.
    """
    if not candidates:
        raise LayerError('choose_rotation needs at least one rotation candidate')
    v = checked_array(rays, (-1, 3), 'rays')
    sols: list[LayerSolution | None] = []
    pairs = []
    for c in candidates:
        rot, tp = (c.rotation, c.t_perp) if hasattr(c, 'rotation') else c  # type: ignore[attr-defined]
        cand_axis = getattr(c, 'axis', axis)
        if cand_axis is None:
            raise LayerError('choose_rotation: a (rotation, t_perp) candidate needs axis=')
        rot = checked_array(rot, (3, 3), 'candidate rotation')
        pairs.append((rot, checked_array(tp, (3,), 'candidate t_perp')))
        if np.linalg.det(rot) < 0 or np.any(v @ checked_unit_vector(cand_axis, 'candidate axis') <= 0.0):
            sols.append(None)  # a reflection (det -1) or an axis pointing back at the camera
            continue
        sols.append(solve_layers(v, points, axis=cand_axis, rotation=rot, t_perp=tp, indices=indices,
                                 fixed_distances=fixed_distances, check=False))
    ok = [i for i, s in enumerate(sols) if s is not None and s.feasible]
    if not ok:
        raise LayerError('no rotation candidate gives positive thicknesses with the board beyond the port: '
                         'wrong axis, wrong indices or degenerate data; thicknesses per candidate: '
                         f'{[None if s is None else s.distances.tolist() for s in sols]}')
    best = min(ok, key=lambda i: sols[i].rms_residual)  # type: ignore[union-attr]
    best_axis = getattr(candidates[best], 'axis', axis)
    return RotationChoice(index=best, axis=checked_unit_vector(best_axis, 'axis'), rotation=pairs[best][0],
                          t_perp=pairs[best][1], solution=sols[best], solutions=tuple(sols))  # type: ignore[arg-type]

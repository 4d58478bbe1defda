"""Non-linear polish of an axis estimate: least squares on the coplanarity residual.

The linear (eq. 7) and five-point (eq. 8) solutions minimise algebraic errors
(or fit a minimal sample). This step minimises the geometric coplanarity
residual of eq. 5, ``r = v . (A x Pc) / |A x Pc|`` (radians of camera ray),
over the 7 degrees of freedom of §3.1 (2 axis, 3 rotation, 2 translation
orthogonal to the axis) by Levenberg-Marquardt, starting from any estimate.
It is not in the paper (which refines everything later by reprojection, §5);
it gives the layer-thickness step a better start.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..geometry.ray_residual import plane_basis
from .errors import CalibrationError
from .pose import AxisEstimate, coplanarity_residual, cross


def refine_pose(rays: np.ndarray, points3: np.ndarray, axis: np.ndarray, rotation: np.ndarray,
                t_perp: np.ndarray, *, max_evaluations: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares ``(A, R, t_perp)`` from a start, on (N, 3) unit ``rays`` and (N, 3) ``points3``.

    Parameters ``(d (2), w (3), tau (2))``: ``A = normalise(A0 + B d)``, ``R = exp([w]_x) R0``,
    ``t = t0 + B tau`` with ``B`` the tangent basis of ``A0`` (no gauge freedom: the
    component of ``t`` along ``A`` does not enter the residual).

    Returns:
        ``(axis (3,), rotation (3, 3), t_perp (3,))``, ``t_perp`` orthogonal to the new axis.
    """
    a0 = np.asarray(axis, dtype=np.float64)
    r0 = np.asarray(rotation, dtype=np.float64)
    t0 = np.asarray(t_perp, dtype=np.float64)
    basis = plane_basis(a0)

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = a0 + basis @ x[:2]
        a = a / np.linalg.norm(a)
        return a, Rotation.from_rotvec(x[2:5]).as_matrix() @ r0, t0 + basis @ x[5:7]

    def fun(x: np.ndarray) -> np.ndarray:
        a, r, t = unpack(x)
        return coplanarity_residual(rays, points3, a, r, t)

    sol = least_squares(fun, np.zeros(7), method='lm', x_scale='jac', max_nfev=max_evaluations)
    if not np.all(np.isfinite(sol.x)):
        raise CalibrationError('axis refinement diverged (non-finite parameters)')
    a, r, t = unpack(sol.x)
    return a, r, t - (t @ a) * a


def refine_axis(rays: np.ndarray, points: np.ndarray, estimate: AxisEstimate) -> tuple[np.ndarray, np.ndarray]:
    """Polish ``estimate`` on its inliers; returns the hypothesis ``(E, s)`` of the refined pose.

    ``points`` (N, 3) or planar (N, 2). Callers re-decompose ``(E, s)`` so that the
    candidates (twisted pair, planar mirror) follow the refined pose.
    """
    v = np.asarray(rays, dtype=np.float64)[estimate.inliers]
    p = np.asarray(points, dtype=np.float64)[estimate.inliers]
    if p.shape[1] == 2:
        p = np.concatenate([p, np.zeros((len(p), 1))], axis=1)
    if len(v) < 8:
        raise CalibrationError(f'too few correspondences to refine: {len(v)} inliers, at least 8 needed')
    a, r, t = refine_pose(v, p, estimate.axis, estimate.rotation, estimate.t_perp)
    e = np.stack([cross(a, r[:, j]) for j in range(3)], axis=1)  # [A]_x R
    return e, cross(a, t)

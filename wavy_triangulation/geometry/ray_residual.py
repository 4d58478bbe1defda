"""Where a parametrised ray meets a plane through a target point, with derivatives.

Shared by the generic Gauss-Newton forward projection and the implicit
differentiation of ``x_flat(X)``. For a ray ``o(m) + lambda d(m)`` and a target
``X``, let ``P(m, X)`` be where the ray reaches the plane ``N.Y = N.X``:

    lambda = N.(X - o) / N.d,    P = o + lambda d,
    F(m, X) = E^T (P - X)        (E: two unit vectors spanning the plane)

``F = 0`` exactly when the ray passes through ``X``. Returned derivatives are
exact given exact ray tangents ``do/dm``, ``dd/dm``.
"""
from __future__ import annotations

import numpy as np

from .small_linalg import dot_const, mat_const


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """Two orthonormal vectors (3, 2) spanning the plane orthogonal to unit ``normal`` (3,)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    return np.stack([e1, e2], axis=1)


def normalized_rays_with_tangents(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit rays ``[m, 1] / |[m, 1]|`` (..., 3) and ``d ray / d m`` (..., 3, 2)."""
    q = np.concatenate([m, np.ones(m.shape[:-1] + (1,))], axis=-1)
    nq = np.linalg.norm(q, axis=-1)
    ray = q / nq[..., None]
    eye = np.zeros(m.shape[:-1] + (3, 2))
    eye[..., 0, 0] = 1.0
    eye[..., 1, 1] = 1.0
    return ray, (eye - ray[..., :, None] * ray[..., None, :2]) / nq[..., None, None]


def intersect_plane_with_tangents(
    origins: np.ndarray, d_origins: np.ndarray, directions: np.ndarray, d_directions: np.ndarray,
    normal: np.ndarray, offset: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where rays reach the plane ``N.Y = offset``: ``(lambda (...), points (..., 3), d points (..., 3, K))``.

    ``offset`` may be per ray (...) but must not depend on the ray parameters.
    """
    n = np.asarray(normal, dtype=np.float64)
    cos_d = directions @ n
    gap = offset - origins @ n
    lam = gap / cos_d
    dlam = (-dot_const(n, d_origins) * cos_d[..., None]
            - gap[..., None] * dot_const(n, d_directions)) / (cos_d * cos_d)[..., None]
    points = origins + lam[..., None] * directions
    d_points = d_origins + directions[..., :, None] * dlam[..., None, :] + lam[..., None, None] * d_directions
    return lam, points, d_points


def ray_plane_residual(
    origins: np.ndarray,
    d_origins: np.ndarray,
    directions: np.ndarray,
    d_directions: np.ndarray,
    targets: np.ndarray,
    normal: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual ``F`` (..., 2) and its Jacobians ``dF/dm`` (..., 2, K), ``dF/dX`` (..., 2, 3).

    Args:
        origins, directions: (..., 3) rays; ``d_origins``, ``d_directions``
            (..., 3, K) their derivatives w.r.t. the K ray parameters.
        targets: (..., 3) points ``X``; normal: (3,) unit plane normal ``N``.
    """
    n = np.asarray(normal, dtype=np.float64)
    _, points, dp_dm = intersect_plane_with_tangents(origins, d_origins, directions, d_directions, n, targets @ n)
    dp_dx = directions[..., :, None] * (n / (directions @ n)[..., None])[..., None, :] - np.eye(3)
    basis = plane_basis(n)
    resid = (points - targets) @ basis
    return resid, mat_const(basis.T, dp_dm), mat_const(basis.T, dp_dx)

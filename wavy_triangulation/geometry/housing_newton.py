"""Generic forward projection through a flat port by Gauss-Newton on the image point.

It uses nothing but back-projection (:meth:`FlatPortHousing.backproject_with_tangents`),
so it works for any number of layers and any port tilt, and serves as an
independent check of the analytical (Agrawal §5) and varifocal solutions.
Unknown: the normalised image point ``m``; residual ``F(m)`` of
:func:`ray_plane_residual` (where the back-projected ray crosses the plane
through the target orthogonal to the port axis, minus the target); Newton
update ``m <- m - (dF/dm)^-1 F`` from the pinhole projection of the point.
"""
from __future__ import annotations

import numpy as np

from .small_linalg import solve2
from .flat_port import FlatPortHousing
from .ray_residual import normalized_rays_with_tangents, ray_plane_residual


def newton_project(
    housing: FlatPortHousing,
    points: np.ndarray,
    *,
    max_iterations: int = 30,
    tol: float = 1e-14,
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points in the outer medium (..., 3) -> unit camera rays (..., 3).

    Returns ``(rays, valid)``; points in front of the port that no ray reaches
    (or that do not converge) are NaN with ``valid`` False.
    """
    pts = np.asarray(points, dtype=np.float64)
    valid = (pts[..., 2] > 0.0) & (pts @ housing.normal > housing.total_thickness)
    m = pts[..., :2] / np.where(valid, pts[..., 2], np.nan)[..., None]
    step_norm = np.zeros(pts.shape[:-1])
    for _ in range(max_iterations):
        ray, dray = normalized_rays_with_tangents(m)
        o, do, d, dd, ok = housing.backproject_with_tangents(ray, dray)
        resid, df_dm, _ = ray_plane_residual(o, do, d, dd, pts, housing.normal)
        step = solve2(np.where(ok[..., None, None], df_dm, np.eye(2)), resid[..., None])[..., 0]
        m = m - step
        step_norm = np.linalg.norm(step, axis=-1)
        if not np.any(step_norm > tol * (1.0 + np.linalg.norm(m, axis=-1))):
            break
    valid &= ok & (step_norm <= 1e-9)
    ray, _ = normalized_rays_with_tangents(m)
    return np.where(valid[..., None], ray, np.nan), valid

"""The true distorted pixel ``x(t)`` of an airborne point seen through the wavy surface.

Alterman eq. (12): ``x(t) = x_flat + d(x_flat, t)``. The simulator knows the
surface, so ``x(t)`` is computed exactly: Gauss-Newton on the pixel ``u`` so that
the ray traced from ``u`` (``ray_tracer.trace_camera``) passes through ``X``.
The residual is where the traced air ray reaches the horizontal plane of
``X`` minus ``X`` (2 components); its 2x2 Jacobian comes from central
differences of the tracer (the tracer is exact, so this is a truth generator,
not a hot path). The start is the flat projection ``x_flat(X)``.
"""
from __future__ import annotations

import numpy as np

from ..geometry import RefractiveCamera
from ..geometry.small_linalg import solve2
from .ray_tracer import HeightField, trace_camera

_STEP_PX = 1e-3


def _residual(camera: RefractiveCamera, surface: HeightField, t: float, pixels: np.ndarray,
              points: np.ndarray) -> np.ndarray:
    rays = trace_camera(camera, pixels, surface, t)
    with np.errstate(invalid='ignore', divide='ignore'):
        lam = (points[..., 2] - rays.origins[..., 2]) / rays.directions[..., 2]
    reach = rays.origins + lam[..., None] * rays.directions
    return np.where(rays.valid[..., None], reach[..., :2] - points[..., :2], np.nan)


def project_through_surface(camera: RefractiveCamera, surface: HeightField, t: float, points: np.ndarray, *,
                            max_iterations: int = 20, tolerance_px: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """Distorted pixels (..., 2) of airborne points (..., 3) at time ``t`` and validity (...).

    Points whose light does not reach the camera (or that do not converge) are NaN / invalid.
    """
    pts = np.asarray(points, dtype=np.float64)
    flat = camera.project(pts)
    u = flat.pixels.copy()
    valid = flat.valid.copy()
    step_norm = np.full(pts.shape[:-1], np.inf)
    # the residual and its four central-difference neighbours in one trace (the tracer's per-call cost, not the
    # points, dominates for the few points a truth query asks about)
    offsets = np.array([[0.0, 0.0], [_STEP_PX, 0.0], [-_STEP_PX, 0.0], [0.0, _STEP_PX], [0.0, -_STEP_PX]])
    offsets = offsets.reshape((5,) + (1,) * (pts.ndim - 1) + (2,))
    many = np.broadcast_to(pts, (5,) + pts.shape)
    for _ in range(max_iterations):
        r = _residual(camera, surface, t, u[None] + offsets, many)
        r0 = r[0]
        jac = np.stack([r[1] - r[2], r[3] - r[4]], axis=-1) / (2 * _STEP_PX)
        ok = np.isfinite(r0).all(axis=-1) & np.isfinite(jac).all(axis=(-2, -1))
        safe = np.where(ok[..., None, None], jac, np.eye(2))
        step = solve2(safe, np.where(ok[..., None], r0, 0.0)[..., None])[..., 0]
        u = u - step
        step_norm = np.where(ok, np.linalg.norm(step, axis=-1), np.inf)
        valid &= ok | (step_norm <= tolerance_px)
        if not np.any(step_norm[valid] > tolerance_px):
            break
    valid &= step_norm <= 1e3 * tolerance_px
    return np.where(valid[..., None], u, np.nan), valid

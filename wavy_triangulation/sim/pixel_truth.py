"""Ground truth for image measurements: which scene point a pixel sees, at one instant.

The inverse of ``distorted_projection``: trace the pixel's ray through lens,
port, water and the wavy surface (``ray_tracer.trace_camera``) and intersect
it with the nearest target. Used to score matches (do both pixels see the same
3D point?) and tracks (where should the tracked point appear later?).
"""
from __future__ import annotations

import numpy as np

from ..geometry import RefractiveCamera
from .ray_tracer import HeightField, trace_camera
from .scene import Scene


def points_seen(camera: RefractiveCamera, surface: HeightField, t: float, scene: Scene,
                pixels: np.ndarray) -> np.ndarray:
    """3D points (..., 3) on the nearest target seen at ``pixels`` (..., 2); NaN for sky, dark water or NaN input."""
    px = np.asarray(pixels, dtype=np.float64)
    finite = np.isfinite(px).all(axis=-1)
    rays = trace_camera(camera, np.where(finite[..., None], px, 0.0), surface, t)
    best = np.full(px.shape[:-1], np.inf)
    for target in scene.targets:
        lam, _, _ = target.hit(rays.origins, rays.directions)
        best = np.minimum(best, lam)
    ok = finite & rays.valid & np.isfinite(best)
    pts = rays.origins + np.where(ok, best, 0.0)[..., None] * rays.directions
    return np.where(ok[..., None], pts, np.nan)

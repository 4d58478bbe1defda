"""Tracing camera rays out through a wavy water surface (exact height-field intersection).

Per ray: lens -> flat port (``RefractiveCamera.water_rays``) -> water -> the
wavy surface ``z = h0 + eta(x, y, t)`` -> air. The surface point solves

    g(s) = o_z + s d_z - h0 - eta(o_x + s d_x, o_y + s d_y) = 0,
    g'(s) = d_z - grad(eta) . (d_x, d_y),

by Newton's method from the flat-surface crossing (safeguarded to stay in
``s > 0``; the slopes of real water are far below the ray's vertical
component, so ``g`` is monotone and convergence is quadratic). The local
normal is ``N = (-eta_x, -eta_y, 1) / |.|`` and the ray refracts by vector
Snell (``geometry.snell.refract``); beyond Snell's window it is totally
reflected and flagged. A flat surface reproduces ``RefractiveCamera.backproject``
exactly (tested).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..geometry import RefractiveCamera
from ..geometry.snell import refract

_NEWTON_ITERS = 12
_TOL_M = 1e-9  # metres on the surface: ~1e-5 px


class HeightField(Protocol):
    """A surface elevation ``eta(x, y, t)`` about the mean level (metres) and its slopes."""

    def height(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray: ...

    def slopes(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]: ...


class FlatSurface:
    """``eta = 0``: the flat WAI."""

    def height(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        return np.zeros(np.broadcast(x, y).shape)

    def slopes(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        zero = np.zeros(np.broadcast(x, y).shape)
        return zero, zero.copy()


@dataclass(frozen=True)
class TracedRays:
    """Air rays after the wavy surface: ``origins`` on it, unit ``directions``,
    ``valid`` (False: missed the port, or totally reflected) and the surface ``normals``."""

    origins: np.ndarray
    directions: np.ndarray
    valid: np.ndarray
    normals: np.ndarray


def intersect_surface(origins: np.ndarray, directions: np.ndarray, surface: HeightField, t: float,
                      mean_level: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 3) where rays (..., 3) cross ``z = mean_level + eta(x, y, t)`` and validity."""
    points, valid, _ = _intersect(origins, directions, surface, t, mean_level)
    return points, valid


def _intersect(origins: np.ndarray, directions: np.ndarray, surface: HeightField, t: float, mean_level: float
               ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """:func:`intersect_surface` plus the slopes at the crossing (from the last Newton
    step, whose remaining move is below ``_TOL_M``: the slope there differs by
    curvature x 1e-9 m)."""
    o, d = np.asarray(origins, dtype=np.float64), np.asarray(directions, dtype=np.float64)
    up = d[..., 2]
    valid = (up > 1e-6) & np.isfinite(o).all(axis=-1) & np.isfinite(d).all(axis=-1)
    safe_up = np.where(valid, up, 1.0)
    s = np.where(valid, (mean_level - o[..., 2]) / safe_up, 0.0)
    for _ in range(_NEWTON_ITERS):
        x = o[..., 0] + s * d[..., 0]
        y = o[..., 1] + s * d[..., 1]
        eta, ex, ey = height_and_slopes(surface, x, y, t)
        g = o[..., 2] + s * up - mean_level - eta
        dg = up - ex * d[..., 0] - ey * d[..., 1]
        step = g / np.where(np.abs(dg) > 1e-9, dg, 1e-9)
        s = np.maximum(s - step, 0.5 * s)  # never jump behind the port
        if not np.any(np.abs(step[valid]) > _TOL_M):
            break
    points = o + s[..., None] * d
    valid &= np.abs(g) < 1e-7
    return np.where(valid[..., None], points, np.nan), valid, (ex, ey)


def height_and_slopes(surface: HeightField, x: np.ndarray, y: np.ndarray, t: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(eta, eta_x, eta_y)``, in one pass where the surface offers it."""
    both = getattr(surface, 'height_and_slopes', None)
    if both is not None:
        return both(x, y, t)
    ex, ey = surface.slopes(x, y, t)
    return surface.height(x, y, t), ex, ey


def trace_camera(camera: RefractiveCamera, pixels: np.ndarray, surface: HeightField, t: float) -> TracedRays:
    """Air rays of ``pixels`` (..., 2) of ``camera`` through ``surface`` at time ``t``.

    The mean water level is the camera's flat interface (``camera.interface``);
    indices are taken from it (``mu_near`` water, ``mu_far`` air).
    """
    rays_cam = camera.lens.pixel_to_ray(np.asarray(pixels, dtype=np.float64))
    return trace_water_rays(camera, *camera.water_rays(rays_cam), surface, t)


def trace_water_rays(camera: RefractiveCamera, o: np.ndarray, d: np.ndarray, ok: np.ndarray,
                     surface: HeightField, t: float) -> TracedRays:
    """:func:`trace_camera` from rays already through the port (``RefractiveCamera.water_rays``):
    the part that changes with the waves, for renderers that reuse the static part."""
    iface = camera.interface
    points, hit, (ex, ey) = _intersect(o, d, surface, t, iface.offset)
    normals = np.stack([-ex, -ey, np.ones_like(ex)], axis=-1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    air, ok_snell = refract(d, normals, iface.mu_near, iface.mu_far)
    valid = ok & hit & ok_snell
    return TracedRays(np.where(valid[..., None], points, np.nan), np.where(valid[..., None], air, np.nan),
                      valid, normals)

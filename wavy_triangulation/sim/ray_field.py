"""Airborne ray field of a camera: exact on a sparse lattice, Catmull-Rom in between.

The rays leaving the wavy surface vary on the scale of the ripples' image (tens
of pixels for centimetre ripples seen from 10-15 cm), so tracing every
``m``-th sub-pixel sample exactly and interpolating origins and directions with
the cubic Catmull-Rom kernel (separable, float64; Keys 1981 with a = -1/2)
costs a fraction of a pixel's accuracy and saves most of the tracing. Samples
whose 4x4 lattice neighbourhood holds an invalid ray (outside Snell's window,
missing the port) are traced exactly.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..geometry import RefractiveCamera
from .ray_tracer import HeightField, trace_water_rays


def catmull_rom(frac: np.ndarray) -> np.ndarray:
    """Weights (..., 4) of the nodes at offsets -1, 0, 1, 2 for fractional positions ``frac`` in [0, 1)."""
    f = np.asarray(frac, dtype=np.float64)[..., None]
    f2, f3 = f * f, f * f * f
    return np.concatenate([-0.5 * f3 + f2 - 0.5 * f, 1.5 * f3 - 2.5 * f2 + 1.0,
                           -1.5 * f3 + 2.0 * f2 + 0.5 * f, 0.5 * f3 - 0.5 * f2], axis=-1)


def _axis_plan(count: int, m: int) -> tuple[np.ndarray, np.ndarray, int]:
    """For ``count`` samples with a node every ``m`` samples (node 0 at sample -2m):
    per-sample node indices (count, 4) and weights (count, 4), and the node count."""
    k = np.arange(count)
    pos = k / m + 2.0  # in node units
    base = np.floor(pos).astype(np.int64)
    idx = base[:, None] + np.arange(-1, 3)[None]
    nodes = int(idx.max()) + 2
    return idx, catmull_rom(pos - base), nodes


def interpolated_rays(camera: RefractiveCamera, surface: HeightField, t: float, samples: np.ndarray, m: int,
                      water: tuple[np.ndarray, np.ndarray, np.ndarray]
                      | Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
                      lattice_water: tuple[np.ndarray, np.ndarray, np.ndarray],
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Air rays (origins, directions (nearly unit), valid) of a regular sample grid ``samples`` (Hs, Ws, 2).

    ``water`` are the port rays of every sample (Hs*Ws), or a function of a mask over
    the samples giving those of the masked ones (only the samples traced exactly need
    them); ``lattice_water`` of the lattice nodes (every ``m``-th sample, two nodes of
    margin on each side, row-major (Hn, Wn)); both come from a cache, the surface part
    is traced here.
    """
    hs, ws = samples.shape[:2]
    iy, wy, ny = _axis_plan(hs, m)
    ix, wx, nx = _axis_plan(ws, m)
    traced = trace_water_rays(camera, *lattice_water, surface, t)
    field = np.concatenate([traced.origins, traced.directions], axis=-1).reshape(ny, nx, 6)
    valid = traced.valid.reshape(ny, nx)
    field = np.where(valid[..., None], field, 0.0)
    # separable: along x (shared weights per column), then along y
    along_x = sum(field[:, ix[:, k]] * wx[None, :, k, None] for k in range(4))  # (ny, ws, 6)
    # along y: rows of one phase p (r = j m + p) share weights and read contiguous node slices
    full = np.empty((hs, ws, 6))
    for p in range(min(m, hs)):  # loop over the m phases, vectorised over rows
        rows = np.arange(p, hs, m)
        first = iy[p, 0]
        acc = np.zeros((len(rows), ws, 6))
        for k in range(4):
            acc += wy[p, k] * along_x[first + k:first + k + len(rows)]
        full[p::m] = acc
    ok_x = valid[:, ix].all(axis=-1)  # (ny, ws)
    ok = ok_x[iy].all(axis=1)  # (hs, ws)
    origins = full[..., :3].reshape(-1, 3)
    dirs = full[..., 3:].reshape(-1, 3)  # unit to ~1e-6: ray-plane hits do not need normalising
    ok = ok.reshape(-1)
    good = ok.copy()
    if not ok.all():
        o, d, v = water(~ok) if callable(water) else (a[~ok] for a in water)
        exact = trace_water_rays(camera, o, d, v, surface, t)
        origins[~ok], dirs[~ok], good[~ok] = exact.origins, exact.directions, exact.valid
    return origins, dirs, good


def lattice_pixels(samples: np.ndarray, m: int) -> np.ndarray:
    """Pixel positions (Hn*Wn, 2) of the lattice nodes of a regular sample grid (Hs, Ws, 2)."""
    hs, ws = samples.shape[:2]
    _, _, ny = _axis_plan(hs, m)
    _, _, nx = _axis_plan(ws, m)
    u0, v0 = samples[0, 0]
    du = samples[0, 1, 0] - u0 if ws > 1 else 1.0
    dv = samples[1, 0, 1] - v0 if hs > 1 else 1.0
    us = u0 + (np.arange(nx) - 2) * m * du
    vs = v0 + (np.arange(ny) - 2) * m * dv
    return np.stack(np.meshgrid(us, vs), axis=-1).reshape(-1, 2)

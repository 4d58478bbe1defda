"""Points projected through every view of a rig at per-point poses, in as few kernel calls as it allows.

The refractive projection (:meth:`RefractiveCamera.project_normalized_posed`) iterates over all its
points at once, so a call costs about the same for 1 or 1000 points: its fixed cost is what a moving rig
pays per frame (each landmark through each view, each window frame through its own cameras). Views whose
ports and water-air interfaces are alike (the same housing, interface normal and indices; the
interface's height is per point anyway) are projected in one call; only the lens is applied per view.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .refractive_camera import RefractiveCamera


@dataclass(frozen=True)
class ViewProjection:
    """Pixels (N, V, 2), their validity (N, V) and, when differenced, the Jacobians (N, V, 2, 3) (NaN where
    the point or a shifted one does not project)."""

    pixels: np.ndarray
    valid: np.ndarray
    jacobian: np.ndarray | None = None


def _alike(a: RefractiveCamera, b: RefractiveCamera) -> bool:
    ia, ib = a.interface, b.interface
    return a.housing == b.housing and np.array_equal(ia.normal, ib.normal) and \
        (ia.mu_near, ia.mu_far) == (ib.mu_near, ib.mu_far)


def kernel_groups(cameras: Sequence[RefractiveCamera]) -> list[list[int]]:
    """The views (indices into ``cameras``) that one projection call serves, grouped in order."""
    groups: list[list[int]] = []
    for v, cam in enumerate(cameras):
        for g in groups:
            if _alike(cameras[g[0]], cam):
                g.append(v)
                break
        else:
            groups.append([v])
    return groups


def project_views_posed(cameras: Sequence[RefractiveCamera], points: np.ndarray, rotations: np.ndarray,
                        centres: np.ndarray, offsets: np.ndarray, *, difference_step_m: float | None = None,
                        jacobian_of: np.ndarray | None = None) -> ViewProjection:
    """``x_flat`` of ``points`` (N, 3) through each view ``v`` of ``cameras`` (V) placed per point at
    ``rotations`` (N, V, 3, 3) (``R_rig_cam``), ``centres`` (N, V, 3) with the interface at ``offsets`` (N, V).

    With ``difference_step_m`` also the Jacobians by forward differences of that step, the shifted point
    sets stacked into the same calls; with ``jacobian_of`` (N,) bool only of those points (the others' are
    NaN, and cost nothing)."""
    x = np.asarray(points, dtype=np.float64)
    n, nv = len(x), len(cameras)
    rot, cen = np.asarray(rotations, dtype=np.float64), np.asarray(centres, dtype=np.float64)
    off = np.asarray(offsets, dtype=np.float64)
    if x.shape != (n, 3) or rot.shape != (n, nv, 3, 3) or cen.shape != (n, nv, 3) or off.shape != (n, nv):
        raise ValueError(f'project_views_posed: points (N, 3), rotations (N, {nv}, 3, 3), centres (N, {nv}, 3), '
                         f'offsets (N, {nv}), got {x.shape}, {rot.shape}, {cen.shape}, {off.shape}')
    rows = np.arange(n)
    if difference_step_m is not None:
        step = float(difference_step_m)
        if not (np.isfinite(step) and step > 0.0):
            raise ValueError(f'difference_step_m must be a positive number, got {difference_step_m!r}')
        sel = np.ones(n, bool) if jacobian_of is None else np.asarray(jacobian_of, dtype=bool)
        if sel.shape != (n,):
            raise ValueError(f'project_views_posed: jacobian_of must have shape ({n},), got {sel.shape}')
        shifted = np.flatnonzero(sel)
        rows = np.concatenate([rows] + [shifted] * 3)  # the point of each stacked row, and its poses
        x = np.concatenate([x] + [x[shifted] + step * e for e in np.eye(3)])
    pixels = np.full((len(rows), nv, 2), np.nan)
    valid = np.zeros((len(rows), nv), bool)
    for g in kernel_groups(cameras):
        # (rows, views of the group) flattened: each stacked point against each view's pose
        k = len(g)
        m, ok = cameras[g[0]].project_normalized_posed(
            np.repeat(x, k, axis=0), rot[rows][:, g].reshape(-1, 3, 3), cen[rows][:, g].reshape(-1, 3),
            off[rows][:, g].reshape(-1))
        m, ok = m.reshape(len(rows), k, 2), ok.reshape(len(rows), k)
        for j, v in enumerate(g):
            pixels[:, v] = cameras[v].lens.normalized_to_pixel(m[:, j])
            valid[:, v] = ok[:, j]
    if difference_step_m is None:
        return ViewProjection(pixels, valid)
    nk = len(shifted)
    base, part = pixels[shifted], [slice(n + a * nk, n + (a + 1) * nk) for a in range(3)]
    d = np.stack([(pixels[q] - base) / step for q in part], axis=-1)
    good = valid[shifted] & np.stack([valid[q] for q in part]).all(axis=0)
    jac = np.full((n, nv, 2, 3), np.nan)
    jac[shifted] = np.where(good[..., None, None], d, np.nan)
    return ViewProjection(pixels[:n], valid[:n], jac)

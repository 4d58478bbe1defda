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
                        centres: np.ndarray, offsets: np.ndarray, *,
                        difference_step_m: float | None = None) -> ViewProjection:
    """``x_flat`` of ``points`` (N, 3) through each view ``v`` of ``cameras`` (V) placed per point at
    ``rotations`` (N, V, 3, 3) (``R_rig_cam``), ``centres`` (N, V, 3) with the interface at ``offsets`` (N, V).

    With ``difference_step_m`` also the Jacobians by forward differences of that step (as
    :meth:`RefractiveCamera.project_posed`): the point sets stacked into the same calls."""
    x = np.asarray(points, dtype=np.float64)
    n, nv = len(x), len(cameras)
    rot, cen = np.asarray(rotations, dtype=np.float64), np.asarray(centres, dtype=np.float64)
    off = np.asarray(offsets, dtype=np.float64)
    if x.shape != (n, 3) or rot.shape != (n, nv, 3, 3) or cen.shape != (n, nv, 3) or off.shape != (n, nv):
        raise ValueError(f'project_views_posed: points (N, 3), rotations (N, {nv}, 3, 3), centres (N, {nv}, 3), '
                         f'offsets (N, {nv}), got {x.shape}, {rot.shape}, {cen.shape}, {off.shape}')
    sets = [x]
    if difference_step_m is not None:
        step = float(difference_step_m)
        if not (np.isfinite(step) and step > 0.0):
            raise ValueError(f'difference_step_m must be a positive number, got {difference_step_m!r}')
        sets += [x + step * e for e in np.eye(3)]
    s = len(sets)
    pixels = np.full((s, n, nv, 2), np.nan)
    valid = np.zeros((s, n, nv), bool)
    for g in kernel_groups(cameras):
        k = len(g)
        # (S, N, k) flattened: each point set against each view's pose of the group
        xs = np.broadcast_to(np.stack(sets)[:, :, None], (s, n, k, 3)).reshape(-1, 3)
        tile = (lambda a: np.broadcast_to(a[:, g], (s,) + a[:, g].shape).reshape((-1,) + a.shape[2:]))
        m, ok = cameras[g[0]].project_normalized_posed(xs, tile(rot), tile(cen), tile(off))
        m, ok = m.reshape(s, n, k, 2), ok.reshape(s, n, k)
        for j, v in enumerate(g):
            pixels[:, :, v] = cameras[v].lens.normalized_to_pixel(m[:, :, j])
            valid[:, :, v] = ok[:, :, j]
    if s == 1:
        return ViewProjection(pixels[0], valid[0])
    jac = np.stack([(pixels[a] - pixels[0]) / step for a in (1, 2, 3)], axis=-1)
    return ViewProjection(pixels[0], valid[0], np.where(valid.all(axis=0)[..., None, None], jac, np.nan))

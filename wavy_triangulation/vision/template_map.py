"""A point's template as another view of it shows it: the local image map between two views of a point.

A small displacement ``d`` of a scene point ``X`` moves its flat pixel by ``J d``, ``J`` (2, 3) the Jacobian
of the flat projection (the refractive camera's, at ``X``). Take the texture around ``X`` to lie across the
line of sight of the view its template was taken in (the reference): ``d`` in the row space of ``J_ref``,
orthogonal to its null space, the in-air ray. A pixel offset ``u`` from the point in the reference view is
then the displacement ``d = J_ref^+ u`` (``J^+ = J^T (J J^T)^-1``), which another view shows at ``J d``:

    A = J J_ref^+   (2, 2),   u' = A u.

A camera turned about its axis by theta gives that rotation, one moved nearer a scale. ``J`` falls as
1 / range, and a young landmark's range is uncertain (tens of percent at 5 m), so ``J_ref`` and ``J`` taken
at two different estimates of ``X`` would put that error into the map's scale. A template's view is kept
instead as ``G = J_ref^+ / r_ref`` (3, 2), the in-air direction change per pixel, which does not depend on
the range, and the reference camera's centre ``c``; with the current estimate ``X`` of the point,

    A = |X - c| J G,

the reference range and the current Jacobian at the same ``X`` (their ratio is what the scale of the
texture changed by). On a moving rig the rig's yaw turns every point's neighbourhood in the image (3
deg/s: 30 deg in 10 s), which a template kept from birth for good (``FrontEndParams.tracker``) no longer
matches; the front end shows each track's birth template through this map (``FrontEnd.move``) and
re-detection a lost landmark's (``Pipeline._looks_now``).

Shapes: a view is (..., 3, 3), columns 0-1 ``G`` and column 2 ``c`` (NaN: not known).
"""
from __future__ import annotations

import numpy as np

# J J^T of a usable Jacobian has a determinant above this (px^2/m^2 squared): a point behind the camera, not
# projected, or at the horizon gives a zero or degenerate one
_MIN_DET = 1e-12
_TAPS = ((0, 0), (1, 0), (0, 1), (1, 1))  # bilinear_taps: (dx, dy) of the four neighbours


def usable(jacobian: np.ndarray) -> np.ndarray:
    """(...,) bool: ``jacobian`` (..., 2, 3) is finite and of rank 2 (a point the view projects)."""
    j = np.asarray(jacobian, dtype=np.float64)
    if j.shape[-2:] != (2, 3):
        raise ValueError(f'Jacobians must have shape (..., 2, 3), got {j.shape}')
    finite = np.isfinite(j).all(axis=(-2, -1))
    jj = np.einsum('...ik,...jk->...ij', np.nan_to_num(j), np.nan_to_num(j))
    return finite & (np.linalg.det(jj) > _MIN_DET * np.maximum(np.einsum('...ii->...', jj), 1.0) ** 2)


def template_view(jacobian: np.ndarray, points: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """The view (..., 3, 3) a template is taken in: ``G = J^+ / |X - c|`` beside ``c`` (module docstring).

    ``jacobian`` (..., 2, 3): the flat projection's at ``points`` (..., 3) (the point's estimate) through
    cameras centred at ``centres`` (..., 3). NaN where the Jacobian is not :func:`usable`."""
    j = np.asarray(jacobian, dtype=np.float64)
    if j.shape[-2:] != (2, 3):
        raise ValueError(f'Jacobians must have shape (..., 2, 3), got {j.shape}')
    x = np.broadcast_to(np.asarray(points, np.float64), j.shape[:-2] + (3,))
    c = np.broadcast_to(np.asarray(centres, np.float64), j.shape[:-2] + (3,))
    r = np.linalg.norm(x - c, axis=-1)
    ok = usable(j) & np.isfinite(r) & (r > 0)
    jj = np.where(ok[..., None, None], j, np.eye(2, 3))
    pinv = np.einsum('...ki,...kj->...ij', jj, np.linalg.inv(np.einsum('...ik,...jk->...ij', jj, jj)))  # (..., 3, 2)
    view = np.concatenate([pinv / np.where(ok, r, 1.0)[..., None, None], c[..., None]], axis=-1)
    return np.where(ok[..., None, None], view, np.nan)


def image_map(jacobian: np.ndarray, points: np.ndarray, view: np.ndarray) -> np.ndarray:
    """The local image map ``A = |X - c| J G`` (..., 2, 2) from a template's ``view`` (..., 3, 3) to the view
    of Jacobian ``jacobian`` (..., 2, 3) at the point's current estimate ``points`` (..., 3) (module
    docstring). NaN where either view is not known."""
    j, v = np.asarray(jacobian, dtype=np.float64), np.asarray(view, dtype=np.float64)
    x = np.broadcast_to(np.asarray(points, np.float64), j.shape[:-2] + (3,))
    if v.shape != j.shape[:-2] + (3, 3):
        raise ValueError(f'views of shape {v.shape} for Jacobians {j.shape}')
    r = np.linalg.norm(x - v[..., 2], axis=-1)
    ok = usable(j) & np.isfinite(v).all(axis=(-2, -1)) & np.isfinite(r)
    out = np.einsum('...ik,...kj->...ij', np.where(ok[..., None, None], j, 0.0), np.nan_to_num(v[..., :2]))
    return np.where(ok[..., None, None], out * np.where(ok, r, 0.0)[..., None, None], np.nan)


def mapped(templates: np.ndarray, maps: np.ndarray) -> np.ndarray:
    """``templates`` (L, s, s) as seen through the local image ``maps`` (L, 2, 2) about their centres:
    (L, s, s) float32, ``out(c + u) = T(c + A^-1 u)`` (``c`` the centre pixel, ``u = (x, y)`` offsets),
    bilinear, the border replicated (a turned patch's corners come from outside the template)."""
    tpl = np.asarray(templates, dtype=np.float32)
    a = np.asarray(maps, dtype=np.float64)
    if tpl.ndim != 3 or tpl.shape[1] != tpl.shape[2]:
        raise ValueError(f'templates must have shape (L, s, s), got {tpl.shape}')
    if a.shape != (len(tpl), 2, 2) or not np.isfinite(a).all():
        raise ValueError(f'maps must be finite, of shape ({len(tpl)}, 2, 2), got {a.shape}')
    n, s = tpl.shape[0], tpl.shape[-1]
    if n == 0:
        return tpl.copy()
    c = (s - 1) / 2.0
    y, x = np.mgrid[0:s, 0:s].astype(np.float64) - c
    offsets = np.stack([x.ravel(), y.ravel()])  # (2, s*s), (x, y)
    src = np.einsum('lij,jk->lik', np.linalg.inv(a), offsets) + c  # (L, 2, s*s)
    index, weight = bilinear_taps(np.moveaxis(src, 1, -1), s)  # (L, s*s, 4)
    out = np.take_along_axis(tpl.reshape(n, s * s), index.reshape(n, -1), axis=1).reshape(index.shape) * weight
    return out.sum(axis=-1).reshape(n, s, s).astype(np.float32)


def bilinear_taps(points: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear sampling of a (size, size) patch raveled x fastest at ``points`` (..., 2) (x, y), clamped to
    the patch (the border replicated): the four raveled indices (..., 4) and their weights (..., 4), taps in
    the order (x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1)."""
    src = np.clip(np.asarray(points, dtype=np.float64), 0.0, size - 1.0)
    lo = np.minimum(np.floor(src).astype(np.int64), size - 2)
    f = src - lo
    index = np.stack([(lo[..., 1] + dy) * size + lo[..., 0] + dx for dx, dy in _TAPS], axis=-1)
    weight = np.stack([(f[..., 0] if dx else 1 - f[..., 0]) * (f[..., 1] if dy else 1 - f[..., 1])
                       for dx, dy in _TAPS], axis=-1)
    return index, weight


"""A point's template as another view of it shows it: the local image map between two views of a point.

A small displacement ``d`` of a scene point ``X`` moves its flat pixel by ``J d``, ``J`` (2, 3) the Jacobian
of the flat projection (the refractive camera's, at ``X``). Take the texture around ``X`` to lie across the
line of sight of the view its template was taken in (the reference, Jacobian ``J_ref``): ``d`` in the row
space of ``J_ref``, which is orthogonal to its null space, the in-air ray. A pixel offset ``u`` from the
point in the reference view is the displacement ``d = J_ref^+ u`` (``J_ref^+ = J_ref^T (J_ref J_ref^T)^-1``,
the pseudo-inverse), which another view shows at ``J d``: the local image map is

    A = J J_ref^+   (2, 2),   u' = A u.

A camera turned about its axis by theta gives that rotation, one moved nearer a scale. On a moving rig the
rig's yaw turns every point's neighbourhood in the image (3 deg/s: 30 deg in 10 s), which a template kept
from birth for good (``FrontEndParams.tracker``) no longer matches; the front end shows each track's birth
template through this map (``FrontEnd.move``) and re-detection a lost landmark's (``Pipeline._redetect``).
"""
from __future__ import annotations

import numpy as np

# J J^T of a usable Jacobian has a determinant above this (px^2/m^2 squared): a point behind the camera, not
# projected, or at the horizon gives a zero or degenerate one
_MIN_DET = 1e-12


def usable(jacobian: np.ndarray) -> np.ndarray:
    """(...,) bool: ``jacobian`` (..., 2, 3) is finite and of rank 2 (a point the view projects)."""
    j = np.asarray(jacobian, dtype=np.float64)
    if j.shape[-2:] != (2, 3):
        raise ValueError(f'Jacobians must have shape (..., 2, 3), got {j.shape}')
    finite = np.isfinite(j).all(axis=(-2, -1))
    jj = np.einsum('...ik,...jk->...ij', np.nan_to_num(j), np.nan_to_num(j))
    return finite & (np.linalg.det(jj) > _MIN_DET * np.maximum(np.einsum('...ii->...', jj), 1.0) ** 2)


def image_map(jacobian: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The local image map ``A = J J_ref^+`` (..., 2, 2) from the reference view of a point to another.

    ``jacobian`` and ``reference`` (..., 2, 3): the flat projection's Jacobians at the point in the other
    view and in the reference view (module docstring). NaN where either is not :func:`usable`."""
    j, ref = np.asarray(jacobian, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    if j.shape != ref.shape:
        raise ValueError(f'Jacobians of shapes {j.shape} and {ref.shape}')
    ok = usable(j) & usable(ref)
    r = np.where(ok[..., None, None], ref, np.eye(2, 3))
    pinv = np.einsum('...ki,...kj->...ij', r, np.linalg.inv(np.einsum('...ik,...jk->...ij', r, r)))  # (..., 3, 2)
    out = np.einsum('...ik,...kj->...ij', np.where(ok[..., None, None], j, 0.0), pinv)
    return np.where(ok[..., None, None], out, np.nan)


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
    sx, sy = np.clip(src[:, 0], 0.0, s - 1.0), np.clip(src[:, 1], 0.0, s - 1.0)
    x0, y0 = np.minimum(np.floor(sx).astype(np.int64), s - 2), np.minimum(np.floor(sy).astype(np.int64), s - 2)
    fx, fy = sx - x0, sy - y0
    flat = tpl.reshape(n, s * s)
    rows = np.arange(n)[:, None]

    def at(yy: np.ndarray, xx: np.ndarray) -> np.ndarray:
        return flat[rows, yy * s + xx]

    out = (at(y0, x0) * (1 - fx) * (1 - fy) + at(y0, x0 + 1) * fx * (1 - fy)
           + at(y0 + 1, x0) * (1 - fx) * fy + at(y0 + 1, x0 + 1) * fx * fy)
    return out.reshape(n, s, s).astype(np.float32)

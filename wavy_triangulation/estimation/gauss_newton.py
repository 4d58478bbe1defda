"""Levenberg-Marquardt on S(X), vectorised over tracks, with the analytic Jacobian of x_flat.

Alterman eq. (31)-(32): ``S(X) = sum_t sum_i r^T W r`` with
``r = x_flat^(i)(X) - x^(i)(t)``. Per track and view the frames enter only
through the quadratic form ``A = sum_t W_t``, ``b = sum_t W_t x_t``,
``c = sum_t x_t^T W_t x_t`` (``W_t`` = ``Sigma_x^-1`` for the Gaussian, the IRLS
weight of eq. 40's mixture otherwise), so

    S(X) = sum_i  f^T A_i f - 2 f^T b_i + c_i,   f = x_flat^(i)(X),
    grad/2 = sum_i J_i^T (A_i f - b_i),          H = sum_i J_i^T A_i J_i,

and one iteration costs one projection with Jacobian per view, whatever the
number of frames. ``H`` is the Gauss-Newton Fisher information of the ML
estimate (``-log L = S / 2``): ``cov(A_hat) = H^-1`` and near the optimum
``S(A_hat + d) - S(A_hat) = d^T H d``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..geometry import RefractiveCamera


@dataclass
class QuadraticStats:
    """Per-track, per-view quadratic form of S: ``A`` (T, V, 2, 2), ``b`` (T, V, 2), ``c`` (T, V), ``n`` (T, V)."""

    A: np.ndarray
    b: np.ndarray
    c: np.ndarray
    n: np.ndarray

    @classmethod
    def zeros(cls, n_tracks: int, n_views: int) -> 'QuadraticStats':
        return cls(np.zeros((n_tracks, n_views, 2, 2)), np.zeros((n_tracks, n_views, 2)),
                   np.zeros((n_tracks, n_views)), np.zeros((n_tracks, n_views)))

    @classmethod
    def from_pixels(cls, pixels: np.ndarray, weights: np.ndarray) -> 'QuadraticStats':
        """From measurements (T, F, V, 2) and their precisions (V, 2, 2) or (T, F, V, 2, 2); NaN frames skipped."""
        px = np.asarray(pixels, dtype=np.float64)
        ok = np.isfinite(px).all(axis=-1)
        x = np.where(ok[..., None], px, 0.0)
        w = np.broadcast_to(weights, px.shape[:-1] + (2, 2)) * ok[..., None, None]
        wx = np.einsum('tfvij,tfvj->tfvi', w, x)
        return cls(w.sum(axis=1), wx.sum(axis=1), np.einsum('tfvi,tfvi->tv', x, wx), ok.sum(axis=1).astype(float))

    @classmethod
    def from_mixture(cls, pixels: np.ndarray, core_weight: np.ndarray, core: np.ndarray, tail: np.ndarray
                     ) -> 'QuadraticStats':
        """From measurements (T, F, V, 2) whose precision is ``g C + (1 - g) P`` (eq. 40's IRLS
        weight), ``g`` = ``core_weight`` (T, F, V), ``C``/``P`` = ``core``/``tail`` (V, 2, 2).

        The same form as :meth:`from_pixels` with those weights, summed through the scalar
        ``g`` only: ``A = G C + (n - G) P`` with ``G = sum_f g``, ``b = C sum g x + P sum (1-g) x``,
        ``c = sum g x^T C x + (1-g) x^T P x`` (no (T, F, V, 2, 2) array is formed)."""
        # views and axes first (V, 2, T, F): per-view constants then broadcast over whole
        # contiguous blocks and the sums run along the last axis (a trailing axis of 2 or V
        # makes numpy's inner loops ~10x slower here)
        px = np.ascontiguousarray(np.moveaxis(np.asarray(pixels, dtype=np.float64), (2, 3), (0, 1)))
        x0, x1 = px[:, 0], px[:, 1]
        ok = np.isfinite(x0) & np.isfinite(x1)
        x0, x1 = np.where(ok, x0, 0.0), np.where(ok, x1, 0.0)
        g = np.where(ok, np.moveaxis(core_weight, 2, 0), 0.0)
        h = ok - g
        c00, c01, c11 = (core[:, i, j, None, None] for i, j in ((0, 0), (0, 1), (1, 1)))
        t00, t01, t11 = (tail[:, i, j, None, None] for i, j in ((0, 0), (0, 1), (1, 1)))
        x00, x01, x11 = x0 * x0, x0 * x1, x1 * x1
        quad = g * (c00 * x00 + 2.0 * c01 * x01 + c11 * x11) + h * (t00 * x00 + 2.0 * t01 * x01 + t11 * x11)
        gx0, gx1, hx0, hx1 = g * x0, g * x1, h * x0, h * x1
        n, big_g = ok.sum(axis=-1).T.astype(float), g.sum(axis=-1).T  # (T, V)
        gx = np.stack([gx0.sum(axis=-1).T, gx1.sum(axis=-1).T], axis=-1)  # (T, V, 2)
        hx = np.stack([hx0.sum(axis=-1).T, hx1.sum(axis=-1).T], axis=-1)
        a = big_g[..., None, None] * core + (n - big_g)[..., None, None] * tail
        b = np.einsum('vij,tvj->tvi', core, gx) + np.einsum('vij,tvj->tvi', tail, hx)
        return cls(a, b, quad.sum(axis=-1).T, n)

    def weighted(self, weights: np.ndarray | None) -> 'QuadraticStats':
        """The form with each track's view weighed by ``weights`` (T, V) (its precision times the weight;
        None: unchanged)."""
        if weights is None:
            return self
        w = np.asarray(weights, dtype=np.float64)
        return QuadraticStats(self.A * w[..., None, None], self.b * w[..., None], self.c * w, self.n)

    def take(self, idx: np.ndarray) -> 'QuadraticStats':
        return QuadraticStats(self.A[idx], self.b[idx], self.c[idx], self.n[idx])

    def cost(self, flat: np.ndarray) -> np.ndarray:
        """``S`` (T,) at flat pixels (T, V, 2); views without data contribute 0."""
        af = np.einsum('tvij,tvj->tvi', self.A, flat)
        per_view = np.einsum('tvi,tvi->tv', flat, af - 2.0 * self.b) + self.c
        return np.where(self.n > 0, per_view, 0.0).sum(axis=1)


# forward-difference step of the estimators' Jacobians: ~1.9x cheaper than the exact one, relative
# error < 1e-6 (RefractiveCamera.project), far below what moves an estimate or a box
JACOBIAN_STEP_M = 1e-6


def project_views(cameras: Sequence[RefractiveCamera], points: np.ndarray, *, jacobian: bool,
                  difference_step_m: float | None = JACOBIAN_STEP_M,
                  ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Flat pixels (T, V, 2), Jacobians (T, V, 2, 3) or None, and visibility (T, V).

    The Jacobian is by forward differences of ``difference_step_m``, exact when it is None."""
    projs = [cam.project(points, jacobian=jacobian, difference_step_m=difference_step_m) for cam in cameras]
    flat = np.stack([p.pixels for p in projs], axis=1)
    jac = np.stack([p.jacobian for p in projs], axis=1) if jacobian else None
    return flat, jac, np.stack([p.valid for p in projs], axis=1)


def initial_points(cameras: Sequence[RefractiveCamera], pixels: np.ndarray, *, fallback_height: float = 1.5
                   ) -> np.ndarray:
    """Closed-form start (T, 3): the point nearest (least squares) to the flat-refracted
    airborne rays of the per-view representative pixels (T, V, 2; NaN = view absent).

    With nearly parallel rays (a far point) the system is regularised towards
    the rays' mean at ``fallback_height`` above the rig origin.
    """
    t_count = pixels.shape[0]
    lhs = np.zeros((t_count, 3, 3))
    rhs = np.zeros((t_count, 3))
    origins = np.zeros((t_count, 3))
    dirs = np.zeros((t_count, 3))
    count = np.zeros(t_count)
    for i, cam in enumerate(cameras):
        rays = cam.backproject(pixels[:, i])
        ok = rays.valid & np.isfinite(pixels[:, i]).all(axis=-1)
        d = np.where(ok[:, None], rays.directions, 0.0)
        o = np.where(ok[:, None], rays.origins, 0.0)
        proj = np.eye(3) - d[:, :, None] * d[:, None, :]
        proj *= ok[:, None, None]
        lhs += proj
        rhs += np.einsum('tij,tj->ti', proj, o)
        origins += o
        dirs += d
        count += ok
    safe = np.maximum(count, 1.0)[:, None]
    o_mean, d_mean = origins / safe, dirs / safe
    d_mean /= np.maximum(np.linalg.norm(d_mean, axis=-1, keepdims=True), 1e-12)
    prior = o_mean + (fallback_height - o_mean[:, 2:3]) / np.maximum(d_mean[:, 2:3], 1e-3) * d_mean
    reg = 1e-6 * np.eye(3)
    x = np.linalg.solve(lhs + reg, (rhs + prior @ reg)[..., None])[..., 0] if t_count else prior
    return np.where((count >= 1)[:, None], x, np.nan)


@dataclass
class Solution:
    """LM result for T tracks: points (T, 3), information ``H`` (T, 3, 3), cost (T,),
    converged (T,), visible (T, V) at the solution, iterations used."""

    points: np.ndarray
    information: np.ndarray
    cost: np.ndarray
    converged: np.ndarray
    visible: np.ndarray
    iterations: int


def normal_equations(jac: np.ndarray, stats: QuadraticStats, flat: np.ndarray, visible: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """``H = sum_i J_i^T A_i J_i`` (T, 3, 3) and ``grad/2 = sum_i J_i^T (A_i f_i - b_i)`` (T, 3).

    Written out for 2-row Jacobians: batched matmul/einsum on (T, V, 2, 3)
    spend most of their time in per-matrix overhead.
    """
    use = visible & (stats.n > 0)  # (T, V)
    a = stats.A * use[..., None, None]
    j = np.where(use[..., None, None], jac, 0.0)
    f = np.where(use[..., None], flat, 0.0)
    aj0 = a[..., 0, 0, None] * j[..., 0, :] + a[..., 0, 1, None] * j[..., 1, :]  # (T, V, 3): row 0 of A J
    aj1 = a[..., 1, 0, None] * j[..., 0, :] + a[..., 1, 1, None] * j[..., 1, :]
    info = (j[..., 0, :, None] * aj0[..., None, :] + j[..., 1, :, None] * aj1[..., None, :]).sum(axis=1)
    r0 = a[..., 0, 0] * f[..., 0] + a[..., 0, 1] * f[..., 1] - stats.b[..., 0] * use
    r1 = a[..., 1, 0] * f[..., 0] + a[..., 1, 1] * f[..., 1] - stats.b[..., 1] * use
    grad = (j[..., 0, :] * r0[..., None] + j[..., 1, :] * r1[..., None]).sum(axis=1)
    return info, grad


def levenberg_marquardt(
    cameras: Sequence[RefractiveCamera],
    stats: QuadraticStats,
    x0: np.ndarray,
    *,
    max_iterations: int = 25,
    step_tolerance: float = 1e-7,
    fixed_axis: np.ndarray | None = None,
) -> Solution:
    """Minimise ``S`` (module docstring) for every track from ``x0`` (T, 3).

    ``fixed_axis`` (T,) optionally holds one coordinate of each track fixed
    (-1 = none): the profile likelihood used for exact uncertainty boxes.
    """
    x = np.array(x0, dtype=np.float64, copy=True)
    t_count = len(x)
    lam = np.full(t_count, 1e-4)
    converged = np.zeros(t_count, dtype=bool)
    keep = np.ones((t_count, 3))
    if fixed_axis is not None:
        has = fixed_axis >= 0
        keep[has, fixed_axis[has]] = 0.0
    flat, jac, visible = project_views(cameras, x, jacobian=True)
    cost = stats.cost(np.where(visible[..., None], flat, 0.0))
    info, grad = normal_equations(jac, stats, flat, visible)
    it = 0
    for it in range(1, max_iterations + 1):
        active = ~converged & np.isfinite(x).all(axis=1)
        if not active.any():
            break
        idx = np.nonzero(active)[0]
        h = info[idx] * keep[idx, :, None] * keep[idx, None, :]
        diag = np.einsum('tii->ti', h)
        h_damped = h + (lam[idx, None] * np.maximum(diag, 1e-12) + (1.0 - keep[idx]))[..., None] * np.eye(3)
        step = -np.linalg.solve(h_damped, (grad[idx] * keep[idx])[..., None])[..., 0]
        x_new = x[idx] + step
        f_new, j_new, v_new = project_views(cameras, x_new, jacobian=True)
        sub = stats.take(idx)
        c_new = sub.cost(np.where(v_new[..., None], f_new, 0.0))
        ok_views = (v_new | (sub.n == 0)).all(axis=1)
        better = ok_views & np.isfinite(c_new) & (c_new <= cost[idx] * (1.0 + 1e-12) + 1e-12)
        acc = idx[better]
        x[acc], cost[acc] = x_new[better], c_new[better]
        flat[acc], jac[acc], visible[acc] = f_new[better], j_new[better], v_new[better]
        info_acc, grad_acc = normal_equations(j_new[better], sub.take(np.nonzero(better)[0]), f_new[better],
                                               v_new[better])
        info[acc], grad[acc] = info_acc, grad_acc
        lam[acc] = np.maximum(lam[acc] * 0.1, 1e-9)
        rej = idx[~better]
        lam[rej] = lam[rej] * 10.0
        small = np.linalg.norm(step, axis=-1) < step_tolerance
        converged[idx[better & small]] = True
        converged[idx[~better & (lam[idx] > 1e8)]] = True  # cannot improve further
    return Solution(x, info, cost, converged, visible, it)

"""The part of one frame's distortion every point shares: an affine field per view, from the mature landmarks.

Waves longer than the patch of surface a camera looks through (about 0.2 m at the pool rig's 15 cm depth)
tilt and lift that patch nearly as a whole, so they move every line of sight of a view together. Alterman et
al. 2017 eq. 13 models the distortion of each pixel alone, ``x(t) = x_flat(A) + d(t)``. Here ``d`` is split
into a field shared by the whole view at ``t`` and a local rest:

    d_v(x, t) = a_v(t) + B_v(t) (x - c_v) + e(x, t).

On the bench scenes' truth (64 points per frame, exact distorted minus flat pixels), the affine field carries
most of the distortion, and what is left is far less correlated in time:

| scene | sigma, all (px) | sigma, rest (px) | lag-1, all | lag-1, rest |
|---|---|---|---|---|
| rough | 15 | 9.3 | 0.63 | 0.16 |
| paper | 7.2 | 4.6 | 0.58 | 0.14 |
| lab tank | 26 | 13 | 0.39 | -0.05 |

Every frame, the live landmarks with at least ``min_frames`` frames measure the field. Their residuals
``r_i = x_i - x_flat_v(A_hat_i)`` are fitted by weighted least squares (Tukey's biweight on the residual
norm, scaled by the per-axis sigma its median implies, ``iterations`` rounds), with a weak ridge on ``B`` so that
clustered anchors cannot tilt the field. The fit is an affine field from ``min_anchors`` anchors on, the shift
``a`` alone from ``MIN_SHIFT_ANCHORS``, and nothing with fewer. An anchor's own field leaves it out
(leave-one-out through the weighted hat matrix, ``e_i / (1 - h_ii)``), so a landmark never corrects itself
towards its own estimate.

The field is not removed from the pixels the likelihood gets. The estimates are those of the measured
pixels, and each landmark's published point is moved by the field averaged over its own frames (the
accumulator's ``add_shifts``, a linearised step). Two reasons, both measured:

* A field is measured against the estimates of its time. Fed back into the likelihood, a common error of
  the estimates (every point too close, say) enters the next fields and is removed as if it were waves,
  so it is never corrected. With the field's time mean kept (the first design) that loop only slowed:
  on two other realisations of the paper sea the median error rose 6x and 3x, and the boxes covered 68 %.
* Each frame's field is re-referred to the estimates of now. ``reference`` ``D(t)`` (per view, affine)
  accumulates how the anchors' estimates moved in the image (``J dA``, a robust affine fit each frame);
  a landmark records ``field(t) - D(t)`` and its step adds ``D(now)``: the field of frame ``t`` as the
  estimates of now would have measured it. Without that, a landmark keeps the errors its first anchors
  had when they were young.

The boxes stay those of the measured pixels (their correlation included): a landmark that lives with its
anchors shares their error, and on the paper seas the step leaves those errors about as they were. The
gain is in the landmarks younger than the anchors (rough scene: births and losses every second).

Shapes: per view, ``anchors`` (N, 2) pixels and ``residuals`` (N, 2); the field is ``coef`` (3, 2), rows
``a`` then ``B^T``, about ``centre`` (2,); a reference ``(V, 3, 2)`` about the image origin.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import compiled
from ..compiled import affine_kernels

MIN_SHIFT_ANCHORS = 5
_SPEED_S = 0.25  # smoothing time of a moving rig's horizontal speed (SharedDistortion.rig_at)
_RIDGE_PX = 10.0  # the ridge on B weighs like anchors this far (px) from the centre: nothing for spread anchors


@dataclass(frozen=True)
class SharedDistortionParams:
    """Settings of :class:`SharedDistortion` (module docstring; validated on construction)."""

    enabled: bool = True
    min_frames: int = 6       # a live landmark with this many frames is an anchor (rough scene: 6 gave
                              # 1.8 % at frame 300, 10 gave 2.3 %: early frames need the anchors)
    min_anchors: int = 12     # per view, for the affine field (6 numbers); fewer: the shift only
    iterations: int = 3
    tukey_c: float = 4.685    # biweight cut-off, in robust standard deviations of the residual norm
    memory_s: float = 20.0    # forgetting time of a moving rig's mean position (rig_at)
    # a moving rig: no correction while the rig is farther than this from its mean position over memory_s
    # (SharedDistortion.rig_at): a landmark's error then moves in the image with the rig (parallax), a
    # smooth field the fit cannot tell from the waves', and removing its change locks the error in (drift
    # scene, 0.12 m/s, exact poses: box coverage fell from 0.98 to 0.13 over 20 s; without: >= 0.87)
    max_rig_shift_m: float = 0.05
    max_rig_speed_mps: float = 0.02  # ... nor while it moves horizontally faster than this (over ~0.25 s)

    def __post_init__(self) -> None:
        for name in ('min_frames', 'min_anchors', 'iterations'):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f'SharedDistortionParams.{name} must be an integer >= 1, got {v!r}')
        if self.min_anchors < MIN_SHIFT_ANCHORS:
            raise ValueError(f'SharedDistortionParams.min_anchors must be >= {MIN_SHIFT_ANCHORS}, '
                             f'got {self.min_anchors}')
        for name in ('tukey_c', 'memory_s', 'max_rig_shift_m', 'max_rig_speed_mps'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f'SharedDistortionParams.{name} must be > 0, got {v!r}')


@dataclass(frozen=True)
class AffineField:
    """One view's shared field ``coef`` (3, 2) about ``centre`` (2,), fitted on ``anchors`` landmarks; the
    hat-matrix diagonal ``leverage`` (N,) and the IRLS ``weights`` (N,) of the anchors the fit used, and
    ``sigma`` the robust per-axis scale (px) of what the field leaves of their residuals (their own
    estimates' errors included: an upper bound of the local rest's)."""

    coef: np.ndarray
    centre: np.ndarray
    anchors: int
    leverage: np.ndarray
    weights: np.ndarray
    sigma: float = float('nan')

    def at(self, pixels: np.ndarray) -> np.ndarray:
        """The field (M, 2) at ``pixels`` (M, 2)."""
        return self.coef[0] + (np.asarray(pixels, dtype=np.float64) - self.centre) @ self.coef[1:]


def fit_affine(anchors: np.ndarray, residuals: np.ndarray, params: SharedDistortionParams,
               prior: np.ndarray | None = None) -> AffineField | None:
    """The robust affine (or shift-only) field of ``residuals`` (N, 2) at ``anchors`` (N, 2) (module
    docstring), each anchor's biweight times its ``prior`` weight (N,) (None: 1); None with fewer than
    ``MIN_SHIFT_ANCHORS`` anchors: :func:`fit_affine_numpy`, by its compiled kernel where that runs."""
    n = len(anchors)
    if n < MIN_SHIFT_ANCHORS:
        return None
    if compiled.enabled():
        base = np.ones(n) if prior is None else prior
        centre, full, w, leverage, sigma = affine_kernels.fit_affine(
            anchors, residuals, base, n >= params.min_anchors, _RIDGE_PX ** 2, params.iterations, params.tukey_c,
            MIN_SHIFT_ANCHORS)
        return AffineField(full, centre, n, leverage, w, float(sigma))
    return fit_affine_numpy(anchors, residuals, params, prior)


def fit_affine_numpy(anchors: np.ndarray, residuals: np.ndarray, params: SharedDistortionParams,
                     prior: np.ndarray | None = None) -> AffineField | None:
    """:func:`fit_affine` in numpy (the reference of its kernel)."""
    n = len(anchors)
    if n < MIN_SHIFT_ANCHORS:
        return None
    centre = anchors.mean(axis=0)
    affine = n >= params.min_anchors
    design = np.c_[np.ones(n), anchors - centre] if affine else np.ones((n, 1))
    ridge = np.zeros(design.shape[1])
    ridge[1:] = _RIDGE_PX ** 2
    base = np.ones(n) if prior is None else np.asarray(prior, dtype=np.float64)
    w = base.copy()
    for _ in range(params.iterations + 1):
        dw = design * w[:, None]
        normal = design.T @ dw + np.diag(ridge * w.sum() / n)
        coef = np.linalg.solve(normal, dw.T @ residuals)
        err = np.linalg.norm(residuals - design @ coef, axis=1)
        scale = np.median(err) / np.sqrt(2.0 * np.log(2.0))  # per-axis sigma of a 2D Gaussian from its median radius
        u = err / max(params.tukey_c * scale, 1e-9)
        w = base * np.where(u < 1.0, (1.0 - u * u) ** 2, 0.0)
        if np.count_nonzero(w) < MIN_SHIFT_ANCHORS:
            w = base.copy()
            break
    dw = design * w[:, None]
    normal = design.T @ dw + np.diag(ridge * w.sum() / n)
    coef = np.linalg.solve(normal, dw.T @ residuals)
    leverage = np.einsum('ij,jk,ik->i', dw, np.linalg.inv(normal), design)
    full = np.zeros((3, 2))
    full[:len(coef)] = coef
    rest = residuals - design @ coef
    sigma = float(1.4826 * np.median(np.abs(rest - np.median(rest, axis=0))))
    return AffineField(full, centre, n, leverage, w, sigma)


@dataclass
class SharedDistortion:
    """The shared field of every view, frame by frame, and the pixels corrected for it (module docstring)."""

    views: int
    params: SharedDistortionParams = field(default_factory=SharedDistortionParams)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._reference = np.zeros((self.views, 3, 2))
        self._prev_ids = np.zeros(0, dtype=np.int64)   # the landmarks whose estimates the reference follows
        self._prev_points = np.zeros((0, 3))
        # a moving rig: its mean position, that mean's weight, the last stamp and position, horizontal speed
        self._rig: tuple[np.ndarray, float, int, np.ndarray, float] | None = None

    @property
    def reference(self) -> np.ndarray:
        """``D(now)`` (V, 3, 2) about the image origin (module docstring)."""
        return self._reference.copy()

    def rig_at(self, position: np.ndarray, stamp_ns: int) -> bool:
        """A moving rig is at ``position`` (3,, world frame) at ``stamp_ns``: may this frame be corrected?
        Not while the rig moves horizontally faster than ``max_rig_speed_mps`` (smoothed over
        ``_SPEED_S``), nor while it is farther than ``max_rig_shift_m`` from its mean position over
        ``memory_s``: the landmarks' errors then move in the image with the rig (parallax), a smooth field
        the fit cannot tell from the waves'. A heaving, rolling buoy passes; a vehicle drifting at
        0.12 m/s does not, from its third frame on (before its sixth no field is fitted anyway)."""
        p = np.asarray(position, dtype=np.float64)
        if self._rig is None:
            self._rig = (p.copy(), 1.0, stamp_ns, p.copy(), 0.0)
            return True
        mean, weight, last, previous, speed = self._rig
        dt = max(stamp_ns - last, 0) * 1e-9
        weight = np.exp(-dt / self.params.memory_s) * weight + 1.0
        mean = mean + (p - mean) / weight
        if dt > 0:
            a = 1.0 - np.exp(-dt / _SPEED_S)
            speed += a * (float(np.linalg.norm(p[:2] - previous[:2])) / dt - speed)
        self._rig = (mean, weight, stamp_ns, p.copy(), speed)
        return bool(np.linalg.norm(p - mean) <= self.params.max_rig_shift_m
                    and speed <= self.params.max_rig_speed_mps)

    def shifts(self, ids: np.ndarray, pixels: np.ndarray, flat: np.ndarray, jac: np.ndarray,
               points: np.ndarray, frames: np.ndarray, *, corrected: bool = True
               ) -> tuple[np.ndarray, list[AffineField | None]]:
        """This frame's record ``field(x) - D(t)(x)`` (M, V, 2) of live landmarks ``ids`` (M,) at their
        ``pixels`` (M, V, 2) (NaN where a view has none), and the fields (module docstring).

        ``flat`` (M, V, 2), ``jac`` (M, V, 2, 3) and ``points`` (M, 3): their estimates' ``x_flat``, its
        Jacobian and the point before this frame (NaN: none yet); ``frames`` (M,): their frame counts.
        ``corrected`` False (a rig that moved away, ``rig_at``): no field this frame. NaN where there is
        no field (too few anchors, none this frame) or no pixel: nothing is known of that frame's field,
        which is not a field of zero (the frame still counts in the landmark's mean, ``add_shifts``)."""
        px = np.asarray(pixels, dtype=np.float64)
        self._follow(np.asarray(ids, dtype=np.int64), flat, jac, points, frames)
        fields = self.fit(px, flat, frames) if corrected else [None] * self.views
        out = np.full(px.shape, np.nan)
        for v in range(self.views):
            f = fields[v]
            if f is None:
                continue
            ok = np.isfinite(px[:, v]).all(axis=1)
            out[ok, v] = f.at(px[ok, v]) - _at_origin(self._reference[v], px[ok, v])
            # anchors: leave-one-out, so a landmark is not pulled towards its own estimate
            res, use = self._anchors(px, flat, frames, v)
            loo = (res[use] - f.at(px[use, v])) / np.maximum(1.0 - f.leverage, 0.05)[:, None]
            out[use, v] += res[use] - loo - f.at(px[use, v])
        return out, fields

    def fit(self, pixels: np.ndarray, flat: np.ndarray, frames: np.ndarray) -> list[AffineField | None]:
        """This frame's field per view from the live tracks' ``pixels`` (M, V, 2), their landmarks' ``flat``
        pixels (M, V, 2) and frame counts ``frames`` (M,) (the anchors: ``min_frames`` or more); None for a
        view with too few anchors, and for every view when disabled. Nothing is remembered."""
        fields: list[AffineField | None] = [None] * self.views
        if not self.params.enabled or not len(pixels):
            return fields
        for v in range(self.views):
            res, use = self._anchors(pixels, flat, frames, v)
            fields[v] = fit_affine(pixels[use, v], res[use], self.params)
        return fields

    def _anchors(self, pixels: np.ndarray, flat: np.ndarray, frames: np.ndarray, v: int
                 ) -> tuple[np.ndarray, np.ndarray]:
        """View ``v``'s residuals (M, 2) and the mask (M,) of the anchors: mature, with a finite residual."""
        res = pixels[:, v] - flat[:, v]
        return res, (frames >= self.params.min_frames) & np.isfinite(res).all(axis=1)

    def _follow(self, ids: np.ndarray, flat: np.ndarray, jac: np.ndarray, points: np.ndarray,
                frames: np.ndarray) -> None:
        """``D(t) = D(t-1) - fit(J (A_hat(t) - A_hat(t-1)))`` over the anchors known at both frames (module
        docstring): the common move of the estimates in the image, robust, per view. Each anchor weighs as
        the number of past fields it measured (``frames - min_frames``): ``D`` re-refers all past fields at
        once, and a young anchor, whose estimate still moves fast, was in few of them (weighed alike, its
        settling was added to every older landmark's frames)."""
        mature = (frames >= self.params.min_frames) & np.isfinite(points).all(axis=1)
        pos = np.searchsorted(self._prev_ids, ids)
        pos = np.minimum(pos, max(len(self._prev_ids) - 1, 0))
        both = mature & (self._prev_ids[pos] == ids) if len(self._prev_ids) else np.zeros(len(ids), bool)
        if both.any():
            moved = np.einsum('mvij,mj->mvi', jac[both], points[both] - self._prev_points[pos[both]])
            fields_in = (frames[both] - self.params.min_frames).astype(np.float64)
            for v in range(self.views):
                ok = np.isfinite(moved[:, v]).all(axis=1) & np.isfinite(flat[both, v]).all(axis=1) & (fields_in > 0)
                f = fit_affine(flat[both, v][ok], moved[ok, v], self.params, fields_in[ok])
                if f is not None:
                    self._reference[v] -= _about(f, np.zeros(2))
        order = np.argsort(ids[mature])
        self._prev_ids, self._prev_points = ids[mature][order], points[mature][order]


def _at_origin(coef: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """A field of coefficients ``coef`` (3, 2) about the image origin, at ``pixels`` (M, 2)."""
    return coef[0] + pixels @ coef[1:]


def _about(f: AffineField, origin: np.ndarray) -> np.ndarray:
    """``f``'s coefficients re-expressed about ``origin`` (so fields of different centres can be averaged)."""
    coef = f.coef.copy()
    coef[0] = f.coef[0] + (origin - f.centre) @ f.coef[1:]
    return coef

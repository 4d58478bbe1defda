"""The refractive epipolar gate: can two (or more) pixels be one airborne point?

Through a wavy surface the pixels ``x^(i)`` of a point ``A`` scatter about its
flat-water projections, ``x^(i) = x_flat^(i)(A) + d^(i)``, ``d^(i) ~ N(0, Sigma_x^(i))``
(Alterman et al. 2017 eq. 12-13), independently between views (§3.3). A
putative correspondence is therefore kept when the flat-refracted airborne rays
of its pixels come close enough to meet *given Sigma_x*: the ML point of the
single-frame likelihood (eq. 22 with N_frames = 1, solved by the continuous
estimator, ``estimation.continuous_ml.solve`` with F = 1) must leave a
reprojection residual

    S = sum_i r_i^T Sigma_i^-1 r_i,   r_i = x_flat^(i)(A_hat) - x^(i),

below the chi-square quantile with ``2V - 3`` degrees of freedom (2V
measurements, 3 unknowns; 1 for a stereo pair), and ``A_hat`` must lie above
the water in the height range of interest. This replaces the epipolar line of
pinhole stereo, which does not exist for refractive (axial) cameras.
All matches are solved at once (vectorised Levenberg-Marquardt); a bad match
is rejected with a reason code, never raised.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..estimation.chi_square import chi2_quantile
from ..estimation.continuous_ml import ContinuousConfig, solve
from ..estimation.gauss_newton import JACOBIAN_STEP_M, initial_points
from ..estimation.distortion_model import DistortionModel
from ..geometry import RefractiveCamera


class GateReason(enum.IntFlag):
    """Why a match was rejected (bit flags, several may be set); ``OK`` = accepted."""

    OK = 0
    NAN_INPUT = 1       # a pixel is NaN / inf
    NOT_CONVERGED = 2   # the ML point did not converge or is not finite
    NOT_VISIBLE = 4     # the ML point does not project into some view (flat water)
    BELOW_SURFACE = 8   # the ML point is not above the water surface
    OUT_OF_RANGE = 16   # above the water but outside [min_height, max_height]
    CHI2 = 32           # S above the chi-square threshold


@dataclass(frozen=True)
class GateParams:
    """Gate settings.

    Attributes:
        covariances: (V, 2, 2) ``Sigma_x`` per view in px^2 (symmetric positive definite), V >= 2.
        quantile: chi-square quantile of the threshold (used when ``chi2_threshold`` is None).
        chi2_threshold: explicit threshold on ``S``; default ``chi2.ppf(quantile, 2V - 3)``.
        min_height, max_height: range of interest of the point's rig-frame z (m).
        max_iterations: Levenberg-Marquardt iterations for the matches the closed-form start does not
            already pass (mostly wrong ones); unconverged after them = rejected.
        hopeless_factor: a match the closed-form start does not pass is rejected without the LM
            when the Gauss-Newton prediction of its minimum S from that start exceeds this many
            thresholds (x_flat is nearly linear over the step, so the margin covers the curvature).
    """

    covariances: np.ndarray
    quantile: float = 0.999
    chi2_threshold: float | None = None
    min_height: float = 0.3
    max_height: float = 20.0
    max_iterations: int = 30
    hopeless_factor: float = 2.0
    _threshold: float = field(init=False, repr=False, compare=False, default=0.0)

    def __post_init__(self) -> None:
        try:
            cov = np.array(self.covariances, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f'GateParams.covariances must be numeric (V, 2, 2), got {self.covariances!r}') from None
        if cov.ndim != 3 or cov.shape[0] < 2 or cov.shape[1:] != (2, 2) or not np.isfinite(cov).all():
            raise ValueError(f'GateParams.covariances must be finite with shape (V >= 2, 2, 2), got {cov.shape}')
        if not np.allclose(cov, cov.transpose(0, 2, 1), rtol=1e-9, atol=1e-12) \
                or np.linalg.eigvalsh(0.5 * (cov + cov.transpose(0, 2, 1)))[:, 0].min() <= 0.0:
            raise ValueError('GateParams.covariances must be symmetric positive definite')
        cov.setflags(write=False)
        object.__setattr__(self, 'covariances', cov)
        if not 0.0 < float(self.quantile) < 1.0:
            raise ValueError(f'GateParams.quantile must be in (0, 1), got {self.quantile!r}')
        if self.chi2_threshold is not None and not (np.isfinite(self.chi2_threshold) and self.chi2_threshold > 0):
            raise ValueError(f'GateParams.chi2_threshold must be > 0 (or None), got {self.chi2_threshold!r}')
        for name in ('min_height', 'max_height'):
            if not np.isfinite(float(getattr(self, name))):
                raise ValueError(f'GateParams.{name} must be finite, got {getattr(self, name)!r}')
        if not float(self.min_height) < float(self.max_height):
            raise ValueError(f'GateParams.max_height ({self.max_height}) must exceed min_height ({self.min_height})')
        if not (np.isfinite(self.hopeless_factor) and self.hopeless_factor >= 1.0):
            raise ValueError(f'GateParams.hopeless_factor must be >= 1, got {self.hopeless_factor!r}')
        if int(self.max_iterations) < 1:
            raise ValueError(f'GateParams.max_iterations must be >= 1, got {self.max_iterations!r}')
        thr = self.chi2_threshold if self.chi2_threshold is not None else chi2_quantile(self.quantile, self.dof)
        object.__setattr__(self, '_threshold', float(thr))

    @property
    def n_views(self) -> int:
        return int(self.covariances.shape[0])

    @property
    def dof(self) -> int:
        """Degrees of freedom of ``S`` at the ML point: 2V measurements minus 3 unknowns."""
        return 2 * self.n_views - 3

    @property
    def threshold(self) -> float:
        """The threshold actually applied to ``S``."""
        return self._threshold


@dataclass(frozen=True)
class GateResult:
    """Per match (M,): ML ``points`` (M, 3) in the rig frame (NaN where unsolved), ``chi2`` = S
    at the ML point (inf where unsolved), ``accepted`` (M,) bool and ``reason`` (M,) int
    :class:`GateReason` flags (0 where accepted)."""

    points: np.ndarray
    chi2: np.ndarray
    accepted: np.ndarray
    reason: np.ndarray

    def count(self, flag: GateReason) -> int:
        """How many matches carry ``flag``."""
        return int(np.count_nonzero(self.reason & int(flag)))


def refractive_gate(cameras: Sequence[RefractiveCamera], pixels: np.ndarray, params: GateParams) -> GateResult:
    """Gate putative correspondences (module docstring).

    Args:
        cameras: the V refractive cameras (flat-water model).
        pixels: (M, V, 2) one distorted pixel per view and match.
        params: covariances (V, 2, 2), threshold and height range.

    Returns:
        :class:`GateResult`. Any M >= 0; NaN rows are rejected with ``NAN_INPUT``.

    Raises:
        ValueError: only for inconsistent shapes (``pixels`` not (M, V, 2) with V = len(cameras)
        = the number of covariances).
    """
    px = np.asarray(pixels, dtype=np.float64)
    n_views = len(cameras)
    if px.ndim != 3 or px.shape[1:] != (n_views, 2) or params.n_views != n_views:
        raise ValueError(f'refractive_gate: pixels must be (M, {n_views}, 2) with {n_views} covariances, '
                         f'got {px.shape} and {params.n_views}')
    m = len(px)
    points = np.full((m, 3), np.nan)
    cost = np.full(m, np.inf)
    reason = np.zeros(m, dtype=np.int64)
    finite = np.isfinite(px).all(axis=(1, 2))
    reason[~finite] |= GateReason.NAN_INPUT
    surface = max(float(cam.interface.offset) for cam in cameras)
    models = [DistortionModel(covariance=c) for c in params.covariances]
    idx = np.nonzero(finite)[0]
    if idx.size:
        # Shortcut: S at the ML point is at most S at any point, so a match whose closed-form
        # start (the rays' closest approach) already passes, in range and visible, is accepted;
        # one Gauss-Newton step from there (kept where it lowers S) gives its point and S.
        # Of the rest (mostly wrong matches, the slow ones), those whose Gauss-Newton predicted
        # minimum S is hopeless are rejected at once; only the others get the full LM.
        x0 = initial_points(cameras, px[idx])
        s0 = np.zeros(len(idx))
        info = np.zeros((len(idx), 3, 3))
        grad = np.zeros((len(idx), 3))  # dS/dX / 2
        seen = np.ones(len(idx), dtype=bool)
        for v, cam in enumerate(cameras):
            proj = cam.project(x0, jacobian=True, difference_step_m=JACOBIAN_STEP_M)
            prec = np.linalg.inv(params.covariances[v])
            r = proj.pixels - px[idx, v]
            pj = np.einsum('ij,njk->nik', prec, proj.jacobian)
            s0 += np.einsum('ni,ij,nj->n', r, prec, r)
            info += np.einsum('nji,njk->nik', proj.jacobian, pj)
            grad += np.einsum('nji,nj->ni', pj, r)
            seen &= proj.valid
        with np.errstate(all='ignore'):
            ok_info = np.isfinite(info).all(axis=(1, 2)) & (np.abs(np.linalg.det(info)) > 1e-300)
            step = -np.linalg.solve(np.where(ok_info[:, None, None], info, np.eye(3)), grad[..., None])[..., 0]
            predicted = np.where(ok_info, s0 + np.einsum('ni,ni->n', grad, step), s0)
        z0 = x0[:, 2]
        easy = seen & np.isfinite(s0) & (s0 <= params.threshold) & (z0 > surface) \
            & (z0 >= params.min_height) & (z0 <= params.max_height)
        if easy.any():
            x1 = np.where(ok_info[easy, None], x0[easy] + step[easy], x0[easy])
            s1 = np.zeros(int(easy.sum()))
            for v, cam in enumerate(cameras):
                proj = cam.project(x1)
                r = proj.pixels - px[idx[easy], v]
                s1 += np.einsum('ni,ij,nj->n', r, np.linalg.inv(params.covariances[v]), r)
            better = np.isfinite(s1) & (s1 <= s0[easy]) & np.isfinite(x1).all(axis=1)
            points[idx[easy]] = np.where(better[:, None], x1, x0[easy])
            cost[idx[easy]] = np.where(better, s1, s0[easy])
        # the rays' closest approach under the water: they diverge in air (a wrong match, or a point
        # far beyond max_height); the LM from there never found a valid point (measured on the pool)
        diverging = ~easy & np.isfinite(z0) & (z0 <= surface)
        hopeless = ~easy & ~diverging & seen & ~(predicted <= params.hopeless_factor * params.threshold)
        reason[idx[diverging]] |= GateReason.BELOW_SURFACE
        reason[idx[hopeless]] |= GateReason.CHI2
        idx = idx[~easy & ~hopeless & ~diverging]
    if idx.size:
        config = ContinuousConfig(max_iterations=int(params.max_iterations), correct_correlation=False)
        with np.errstate(all='ignore'):
            sol, _ = solve(cameras, models, px[idx, None], config)
        pts, s = sol.points, sol.cost
        good = sol.converged & np.isfinite(pts).all(axis=1) & np.isfinite(s)
        r = np.where(good, 0, int(GateReason.NOT_CONVERGED))
        r |= np.where(sol.visible.all(axis=1), 0, int(GateReason.NOT_VISIBLE))
        z = np.where(good, pts[:, 2], -np.inf)
        below = z <= surface
        r |= np.where(below & good, int(GateReason.BELOW_SURFACE), 0)
        r |= np.where(~below & ((z < params.min_height) | (z > params.max_height)), int(GateReason.OUT_OF_RANGE), 0)
        r |= np.where(good & (s > params.threshold), int(GateReason.CHI2), 0)
        reason[idx] = r
        points[idx] = np.where(good[:, None], pts, np.nan)
        cost[idx] = np.where(good, s, np.inf)
    return GateResult(points, cost, reason == 0, reason)

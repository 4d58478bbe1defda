"""Σ_x and the lag-1 temporal correlation of the distortion, estimated online from the landmarks.

Alterman §3.1 and §5 learn ``Sigma_x`` (eq. 13) and the temporal correlation from a static scene
beforehand; the sea changes within minutes, so here they are re-estimated every measured frame
from the residuals ``r = x(t) - x_flat(A_hat)`` of the mature landmarks, per view:

* **Robust.** Per frame and view, a scale from the median of the Mahalanobis distances
  ``d^2 = r^T Sigma^-1 r`` under the current estimate (for ``d ~ N(0, s Sigma)`` in 2-D,
  ``median(d^2) = 2 ln 2 s``), so the frame's cut-off is right whatever the current estimate's
  scale; then the moments of the residuals inside ``d^2 / s < q`` (a mis-tracked point falls
  outside), made consistent for the truncation: for a 2-D Gaussian
  ``E[r r^T | d^2 < q] = Sigma P(chi2_4 < q) / P(chi2_2 < q)`` (the moments of a truncated
  normal), so a frame's ``Sigma`` is ``sum_in (r r^T / kappa) / n_in``, ``kappa`` that ratio.
  The long tail of the mixture (eq. 40) mostly falls outside the cut-off: what is estimated is the
  core covariance, the mixture's ``Sigma_x``.
* **Corrected for what the estimate absorbs.** The residual of a frame that is part of the fit is
  short of the distortion by the fit's own error: ``Cov(r) = Sigma - J C J^T`` (``C`` the
  covariance of the point, ``J`` the Jacobian of ``x_flat``; exact for independent frames, since
  ``Cov(e_t, J (A_hat - X)) = J C J^T``), so ``J C J^T`` is added back per residual. Only landmarks
  with ``min_frames`` frames are used, where this is a few percent.
* **Pooled with forgetting.** The frames' sums are pooled over landmarks and decay by
  ``exp(-dt / forgetting_s)``, so the estimate follows a changing sea; a frame whose short-term
  scale departs from the estimate by more than ``sudden_ratio`` for ``sudden_window_s`` on end (a boat
  wake, not a wave group's burst) is a sudden change: reported once, and the memory is shortened to
  ``sudden_window_s`` until the estimate has caught up.
* **The parameter file's value is the prior**, worth ``prior_samples`` residuals of a first frame
  (they decay like any frame's): it is the estimate until the landmarks are mature, and it is soon
  outweighed; a prior that never decayed would bias the estimate by its weight for good. The memory
  grows with the data over the first ``forgetting_s`` (so a wrong prior is left as fast as the data
  allow, and is not taken for a sudden change of the sea), then stays ``forgetting_s``.

The lag-1 correlation per view is pooled likewise from the products of a landmark's whitened
residuals in consecutive frames, ``rho_1 = sum r_t . r_{t-1} / sum |r|^2`` (the AR(1) of eq. 13's
distortion in time, Alterman §5), with the same absorbed part added to both sums.

**Over the image** (``distortion_shape``): given where the residuals are (their flat pixels), each
view's variance ratio ``s`` per cell of a coarse grid is pooled too, from ``q = (r^T Sigma^-1 r / kappa
+ tr(Sigma^-1 J C J^T)) / 2`` (``E[q] = s``), with a longer memory (``shape_forgetting_s``: the shape is
set by the geometry, incidence angles, more than by the sea) and shrunk towards 1 by
``shape_prior_samples`` residuals per cell; the ratios are normalised to a mean of 1 over the residuals,
so ``Sigma_x`` stays the view's mean and the shape only says where it is more or less. A residual is
trimmed against its own cell's variance, so a strongly distorted place is not taken for outliers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .covariance_fit import trim_consistency_factor
from .distortion_shape import SHAPE_CELLS, DistortionShape

# the median of a chi-square with 2 degrees of freedom: 2 ln 2
_MEDIAN_CHI2_2 = 2.0 * math.log(2.0)


@dataclass(frozen=True)
class OnlineDistortionParams:
    """Settings of :class:`OnlineDistortion` (validated on construction).

    ``enabled``: whether the pipeline follows the statistics at all (the settings' ``distortion.online``;
    off: the parameter file's values stay); ``forgetting_s``: time constant of the exponential forgetting (s); ``min_frames``: landmarks with at
    least this many frames give residuals; ``prior_samples``: the prior's weight in residuals (decaying);
    ``cutoff``: the ``d^2`` cut-off (chi-square, 2 dof: 9.21 is its 0.99 quantile); ``min_residuals``:
    fewest residuals of a view in a frame for that frame to count; ``sudden_ratio``: a frame's scale
    (standard deviation) this many times the estimate's, or its inverse, is a sudden change;
    ``sudden_window_s``: the forgetting time while one is being followed; ``tolerance``: the relative
    change of a standard deviation (or the absolute change of a correlation) beyond which the
    estimators are given the new statistics (:meth:`DistortionStatistics.differs`); ``prior_spread``: the
    factor (variance) by which the prior may be off either way: the gates widen by it while the prior
    still weighs (:meth:`DistortionStatistics.gate_covariance`); ``shape_cells`` (nx, ny): the grid of the
    variance ratio over the image ((1, 1): one ``Sigma_x`` per view); ``shape_forgetting_s`` its memory
    (s); ``shape_prior_samples`` the residuals of ratio 1 each cell starts with (module docstring)."""

    enabled: bool = True
    forgetting_s: float = 5.0  # distortion.forgetting's default; docs/architecture.md step 7 says why not 2 s
    min_frames: int = 8
    prior_samples: float = 200.0
    cutoff: float = 9.21
    min_residuals: int = 12
    sudden_ratio: float = 1.5
    sudden_window_s: float = 0.3
    tolerance: float = 0.03
    prior_spread: float = 4.0
    shape_cells: tuple[int, int] = SHAPE_CELLS
    shape_forgetting_s: float = 20.0
    shape_prior_samples: float = 200.0

    def __post_init__(self) -> None:
        for name in ('forgetting_s', 'prior_samples', 'cutoff', 'sudden_window_s', 'tolerance', 'shape_forgetting_s',
                     'shape_prior_samples'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'OnlineDistortionParams.{name} must be a finite number > 0, got {value!r}')
        if not (math.isfinite(self.prior_spread) and self.prior_spread >= 1.0):
            raise ValueError(f'OnlineDistortionParams.prior_spread must be >= 1, got {self.prior_spread!r}')
        if not self.sudden_ratio > 1.0:
            raise ValueError(f'OnlineDistortionParams.sudden_ratio must be > 1, got {self.sudden_ratio!r}')
        cells = self.shape_cells
        if not (isinstance(cells, tuple) and len(cells) == 2 and all(isinstance(c, int) and c >= 1 for c in cells)):
            raise ValueError(f'OnlineDistortionParams.shape_cells must be two whole numbers >= 1, got {cells!r}')
        for name in ('min_frames', 'min_residuals'):
            if int(getattr(self, name)) < 2:
                raise ValueError(f'OnlineDistortionParams.{name} must be >= 2, got {getattr(self, name)!r}')


@dataclass(frozen=True, eq=False)
class DistortionStatistics:
    """The distortion statistics of every view at one frame.

    ``covariance`` (V, 2, 2) px^2; ``lag1`` (V,) the lag-1 temporal correlation; ``residuals`` (V,) the
    residuals the estimate rests on (after forgetting; 0: the prior alone); ``sudden`` (V,) a sudden
    change is being followed in that view; ``shape`` how the variance varies over each image (None: it
    does not)."""

    covariance: np.ndarray
    lag1: np.ndarray
    residuals: np.ndarray = field(default_factory=lambda: np.zeros(0))
    sudden: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    prior_share: np.ndarray = field(default_factory=lambda: np.zeros(0))
    shape: DistortionShape | None = None

    def gate_covariance(self, spread: float) -> np.ndarray:
        """The covariance (V, 2, 2) for the gates: ``covariance * spread^share``, ``share`` the prior's part of
        the estimate (1 at first, 0 once the data decide). A gate narrower than the distortion kills the very
        tracks the estimate would learn from, and those it keeps are the ones that happened to be distorted
        least (their landmarks stay worse for the whole sequence: a prior 4x too small (variance) left the
        median error ~50 % higher 600 frames later, the same prior given to the likelihood alone ~1.5 %):
        while the prior is unconfirmed, the gates allow for it being off by ``spread``."""
        share = self.prior_share if len(self.prior_share) else np.zeros(len(self.covariance))
        return self.covariance * (float(spread) ** share)[:, None, None]

    @property
    def sigma(self) -> np.ndarray:
        """Standard deviations (V, 2) px along image x and y."""
        return np.sqrt(np.einsum('vii->vi', self.covariance))

    @property
    def xy_correlation(self) -> np.ndarray:
        """Correlation (V,) of a view's x and y distortion."""
        s = self.sigma
        return self.covariance[:, 0, 1] / (s[:, 0] * s[:, 1])

    def differs(self, other: 'DistortionStatistics', tolerance: float) -> bool:
        """Whether the standard deviations differ by more than ``tolerance`` (relative), or the x-y or
        lag-1 correlations by more than ``tolerance`` (absolute)."""
        rel = np.abs(self.sigma / other.sigma - 1.0)
        if (self.shape is None) != (other.shape is None):
            return True
        shaped = self.shape is not None and other.shape is not None and (
            np.abs(np.sqrt(self.shape.ratios / other.shape.ratios) - 1.0) > tolerance).any()
        return bool((rel > tolerance).any() or (np.abs(self.xy_correlation - other.xy_correlation) > tolerance).any()
                    or (np.abs(self.lag1 - other.lag1) > tolerance).any() or shaped)


class OnlineDistortion:
    """The running estimate of every view's distortion statistics (module docstring).

    ``prior`` (V, 2, 2): the parameter file's ``Sigma_x`` per view; ``prior_lag1``: its lag-1;
    ``image_sizes`` (V, 2) each view's (width, height) px: with them (and ``params.shape_cells`` more than
    one cell) the variance's shape over the image is followed too, from ``prior_shape`` (V, ny, nx) (the
    parameter file's; None: 1 everywhere)."""

    def __init__(self, prior: np.ndarray, prior_lag1: float,
                 params: OnlineDistortionParams = OnlineDistortionParams(), *,
                 image_sizes: np.ndarray | None = None, prior_shape: np.ndarray | None = None) -> None:
        cov = np.asarray(prior, dtype=np.float64)
        if cov.ndim != 3 or cov.shape[1:] != (2, 2) or not np.isfinite(cov).all() \
                or (np.linalg.eigvalsh(cov)[:, 0] <= 0).any():
            raise ValueError(f'OnlineDistortion: prior must be (V, 2, 2) positive definite, got shape {cov.shape}')
        if not 0.0 <= prior_lag1 < 1.0:
            raise ValueError(f'OnlineDistortion: prior_lag1 must be in [0, 1), got {prior_lag1!r}')
        self.params = params
        self._prior = cov.copy()
        self._prior_lag1 = float(prior_lag1)
        self._kappa = 1.0 / trim_consistency_factor(params.cutoff)  # P(chi2_4 < q) / P(chi2_2 < q)
        self._sizes: np.ndarray | None = None
        nx, ny = params.shape_cells
        ratios = np.ones((len(cov), ny, nx)) if prior_shape is None else np.asarray(prior_shape, dtype=np.float64)
        if ratios.shape != (len(cov), ny, nx) or not np.isfinite(ratios).all() or (ratios <= 0).any():
            raise ValueError(f'OnlineDistortion: prior_shape must be ({len(cov)}, {ny}, {nx}) ratios > 0, '
                             f'got shape {ratios.shape}')
        self._prior_ratio = ratios.reshape(len(cov), -1)
        self.reset()
        if image_sizes is not None:
            self.set_image_sizes(image_sizes)

    def set_image_sizes(self, image_sizes: np.ndarray) -> None:
        """The views' (width, height) px (V, 2): the shape over the image starts anew when they change (and
        is not followed with ``params.shape_cells`` (1, 1))."""
        sizes = np.asarray(image_sizes, dtype=np.float64).reshape(-1, 2)
        if len(sizes) != len(self._prior):
            raise ValueError(f'set_image_sizes: {len(sizes)} sizes for {len(self._prior)} views')
        if self.params.shape_cells == (1, 1) or (self._sizes is not None and np.array_equal(sizes, self._sizes)):
            return
        self._sizes = sizes  # validated by the DistortionShape _prior_shape makes of them
        self._shape_sum[:] = 0.0
        self._shape_count[:] = 0.0
        self._shape = self._prior_shape()
        self._current = self._statistics()

    def _prior_shape(self) -> DistortionShape | None:
        if self._sizes is None:
            return None
        nx, ny = self.params.shape_cells
        return DistortionShape(self._prior_ratio.reshape(-1, ny, nx), self._sizes)

    def reset(self) -> None:
        """Back to the prior (a new sea, a new rig)."""
        views, w = len(self._prior), self.params.prior_samples
        # the prior enters as w residuals of its own, decaying with the data like an early frame's
        self._sum = w * self._prior.copy()   # decayed sums of r r^T / kappa + J C J^T over the residuals in
        self._count = np.full(views, w)      # ... and their number
        self._lag_num = np.full(views, w * self._prior_lag1)  # ... of whitened r_t . r_{t-1} (+ absorbed)
        self._lag_den = np.full(views, w)    # ... and of |r|^2 (+ absorbed), per axis
        self._prior_left = np.full(views, w)  # the prior's weight in _count, decayed
        self._short = np.ones(views)         # the frames' variance (px^2 per axis) over the last sudden_window_s
        self._history: list[list[tuple[float, float]]] = [[] for _ in range(views)]  # (time, estimate's level)
        self._sudden = np.zeros(views, bool)
        self._since = np.zeros(views)        # time a sudden change has been followed (s)
        self._elapsed = np.zeros(views)      # time since the first frame that counted (s)
        self._outside = np.zeros(views)      # time the short-term variance has been outside the band (s)
        cells = self.params.shape_cells[0] * self.params.shape_cells[1]
        self._shape_sum = np.zeros((views, cells))    # decayed sums of q (module docstring) per cell
        self._shape_count = np.zeros((views, cells))  # ... and the residuals'
        self._shape = self._prior_shape()
        self._current = self._statistics()

    @property
    def current(self) -> DistortionStatistics:
        """The statistics as of the last :meth:`update`."""
        return self._current

    def _statistics(self) -> DistortionStatistics:
        cov = self._sum / self._count[:, None, None]
        lag1 = self._lag_num / self._lag_den
        return DistortionStatistics(covariance=cov, lag1=np.clip(lag1, 0.0, 0.95), residuals=self._count.copy(),
                                    sudden=self._sudden.copy(), prior_share=self._prior_left / self._count,
                                    shape=self._shape)

    def _shape_now(self) -> DistortionShape | None:
        """The cells' pooled ratios shrunk towards the prior's, normalised to a mean of 1 over the residuals."""
        if self._shape is None:
            return None
        n0 = self.params.shape_prior_samples
        ratio = (self._shape_sum + n0 * self._prior_ratio) / (self._shape_count + n0)
        weight = self._shape_count + n0
        ratio = ratio / ((ratio * weight).sum(axis=1, keepdims=True) / weight.sum(axis=1, keepdims=True))
        nx, ny = self.params.shape_cells
        return DistortionShape(ratio.reshape(len(ratio), ny, nx), self._shape.image_sizes)

    def update(self, residuals: np.ndarray, absorbed: np.ndarray, previous: np.ndarray, dt_s: float, *,
               flat: np.ndarray | None = None) -> tuple[DistortionStatistics, list[str]]:
        """Add one measured frame and return the statistics and the lines of any sudden change.

        Args:
            residuals: (N, V, 2) ``x - x_flat(A_hat)`` of the mature landmarks (px; NaN: no pixel).
            absorbed: (N, V, 2, 2) ``J C J^T``, the part of the distortion the estimate absorbs (px^2).
            previous: (N, V, 2) the same landmarks' residuals in the previous measured frame (NaN: none).
            dt_s: time since the previous measured frame (s), > 0.
            flat: (N, V, 2) where the residuals are, their flat pixels ``x_flat(A_hat)`` (px); None: the
                shape over the image is not updated.
        """
        r = np.asarray(residuals, dtype=np.float64)
        views = len(self._prior)
        if r.ndim != 3 or r.shape[1:] != (views, 2):
            raise ValueError(f'residuals must have shape (N, {views}, 2), got {r.shape}')
        a = np.broadcast_to(np.asarray(absorbed, dtype=np.float64), r.shape + (2,))
        prev = np.broadcast_to(np.asarray(previous, dtype=np.float64), r.shape)
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f'dt_s must be a finite time > 0, got {dt_s!r}')
        where = None if flat is None or self._shape is None else \
            np.broadcast_to(np.asarray(flat, dtype=np.float64), r.shape)
        lines: list[str] = []
        for v in range(views):
            line = self._update_view(v, r[:, v], a[:, v], prev[:, v], dt_s,
                                     None if where is None else where[:, v])
            if line:
                lines.append(line)
        if where is not None:
            self._shape = self._shape_now()
        self._current = self._statistics()
        return self._current, lines

    def _update_view(self, v: int, r: np.ndarray, a: np.ndarray, prev: np.ndarray, dt_s: float,
                     flat: np.ndarray | None) -> str | None:
        p = self.params
        ok = np.isfinite(r).all(axis=1) & np.isfinite(a).all(axis=(1, 2))
        if ok.sum() < p.min_residuals:
            return None
        r, a, prev = r[ok], a[ok], prev[ok]
        shaped = flat is not None and self._shape is not None
        where = flat[ok] if shaped else None
        cov = self._current.covariance[v]
        prec = np.linalg.inv(cov)
        d2 = np.einsum('ni,ij,nj->n', r, prec, r)
        # each residual against its own place's variance (the shape in use)
        local = self._shape.scale_at(v, where) if shaped else np.ones(len(r))
        scale = float(np.median(d2 / local)) / _MEDIAN_CHI2_2  # this frame's variance over the estimate's
        inside = d2 / local < p.cutoff * max(scale, 1e-12)
        n_in = int(inside.sum())
        if n_in < p.min_residuals:
            return None
        line = self._sudden_change(v, scale, 0.5 * float(np.trace(cov)), n_in, dt_s)
        # a memory growing with the data at first (the prior is left as fast as the data allow), then
        # forgetting_s; the short one while a sudden change is followed
        tau = p.sudden_window_s if self._sudden[v] else max(p.sudden_window_s, min(self._elapsed[v], p.forgetting_s))
        keep = math.exp(-dt_s / tau)
        ri, ai = r[inside], a[inside]
        frame_sum = np.einsum('ni,nj->ij', ri, ri) / self._kappa + ai.sum(axis=0)
        self._sum[v] = keep * self._sum[v] + frame_sum
        self._count[v] = keep * self._count[v] + n_in
        self._prior_left[v] *= keep
        if shaped:
            keep_shape = math.exp(-dt_s / p.shape_forgetting_s)
            cell = self._shape.cell_of(v, where[inside])
            q = 0.5 * (d2[inside] / self._kappa + np.einsum('ij,nji->n', prec, ai))
            use = cell >= 0
            cells = self._shape_sum.shape[1]
            self._shape_sum[v] = keep_shape * self._shape_sum[v] + np.bincount(cell[use], q[use], minlength=cells)
            self._shape_count[v] = keep_shape * self._shape_count[v] + np.bincount(cell[use], minlength=cells)
        # lag-1 of the whitened residuals in consecutive frames, both inside the cut-off
        chol = np.linalg.inv(np.linalg.cholesky(cov))
        both = inside & np.isfinite(prev).all(axis=1)
        both[both] &= np.einsum('ni,ij,nj->n', prev[both], prec, prev[both]) < p.cutoff * max(scale, 1e-12)
        wa = 0.5 * np.einsum('ij,nij->n', prec, a[both])  # absorbed share per axis, whitened
        wr, wp = r[both] @ chol.T, prev[both] @ chol.T
        self._lag_num[v] = keep * self._lag_num[v] + float(0.5 * np.einsum('ni,ni->n', wr, wp).sum() + wa.sum())
        self._lag_den[v] = keep * self._lag_den[v] + float(
            0.25 * (np.einsum('ni,ni->n', wr, wr) + np.einsum('ni,ni->n', wp, wp)).sum() + wa.sum())
        return line

    def _sudden_change(self, v: int, scale: float, level: float, n_in: int, dt_s: float) -> str | None:
        """Follow view ``v``'s short-term variance (``scale`` times the estimate's per-axis ``level``, px^2) and
        say a sudden change (module docstring): the line, or None."""
        p = self.params
        line = None
        # a sudden change: this view's variance over the last sudden_window_s leaves the band about the
        # estimate as it was 2 sudden_window_s ago (the estimate itself moves towards a change as it comes)
        short = math.exp(-dt_s / p.sudden_window_s)
        self._short[v] = short * self._short[v] + (1.0 - short) * scale * level if self._elapsed[v] > 0 \
            else scale * level
        self._elapsed[v] += dt_s
        now = self._elapsed[v]
        history = self._history[v]
        history.append((now, level))
        while len(history) > 1 and history[1][0] <= now - 2.0 * p.sudden_window_s:
            history.pop(0)
        ratio = self._short[v] / history[0][1]
        band = p.sudden_ratio ** 2
        starting = now < p.forgetting_s  # still leaving the prior: not a change of the sea
        # ... outside the band for a short memory on end (a wave group's burst is not a wake)
        outside = not 1.0 / band < ratio < band
        self._outside[v] = self._outside[v] + dt_s if outside else 0.0
        if not starting and not self._sudden[v] and self._outside[v] >= p.sudden_window_s:
            self._sudden[v], self._since[v] = True, 0.0
            # what was learnt before the change weighs as one short memory's worth, not forgetting_s's
            cut = min(1.0, n_in * p.sudden_window_s / dt_s / self._count[v])
            self._sum[v] *= cut
            self._count[v] *= cut
            self._lag_num[v] *= cut
            self._lag_den[v] *= cut
            self._prior_left[v] *= cut
            line = (f'view {v}: the distortion changed suddenly (sigma x{math.sqrt(ratio):.2f} within '
                    f'{2 * p.sudden_window_s:g} s; e.g. a wake): following it')
        elif self._sudden[v]:
            # followed for three short memories (the frames before the change then weigh < 5 %) and caught up
            self._since[v] += dt_s
            if self._since[v] >= 3.0 * p.sudden_window_s and abs(math.log(self._short[v] / level)) < math.log(
                    1.0 + 2.0 * p.tolerance):
                self._sudden[v] = False
        return line

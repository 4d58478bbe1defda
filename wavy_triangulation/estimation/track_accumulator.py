"""Running ML estimates for many tracks, O(views) work per new frame per track.

Each track keeps (constant memory, however long it lives):
* the quadratic form of S per view (``gauss_newton.QuadraticStats``): for the
  Gaussian model these are exact sufficient statistics of all its frames;
* a ring buffer of its last ``window`` frames. For the mixture (eq. 40) those
  frames are re-weighted by IRLS at every update; a frame leaving the window is
  folded into the quadratic form with its last weight, so an outlier stays
  down-weighted for good. The window also feeds the autocorrelation estimate;
* its current estimate and a linearisation of ``x_flat`` (value and Jacobian
  per view) at a nearby point. A new frame updates the quadratic form and
  solves the linearised problem exactly (one 3x3 solve, no projection). When
  the point has moved more than ``relinearize_distance_m`` the value of
  ``x_flat`` is refreshed there (one projection); the Jacobian every
  ``relinearize_interval`` frames (the curvature of ``x_flat`` over a few cm
  is far below a pixel, and a Jacobian a few percent off only slows the
  convergence of the exact fixed point, it does not move it).

A track reported lost stops updating (Alterman Fig. 12: a detected loss keeps
what was estimated before it), its box included: it keeps the correlation
correction it had when it was lost.

Boxes (Alterman eq. 33) come from the covariance of the stacked frames widened by
the variance inflation ``VIF(n)`` of temporally correlated distortion
(``autocorrelation``), ``n`` the track's frames. Its autocorrelation starts as the
prior ``rho_k = lag1^k`` (``AccumulatorConfig.lag1``: the AR(1) fit of
``learn-distortion``, the parameter ``distortion.lag1``), so a track's first
published box is already widened, and moves to the whitened residuals of the
live tracks' windows pooled (``autocorrelation.shrunk_autocorrelation``: the
posterior mean of a Gaussian linear model of the pooled lagged products, exact
for every mix of track lengths, with a Gaussian prior about the AR(1)) as their
pairs outweigh the prior. It is refreshed at updates 1, 2, 4, 8, ... (while the
data grow fastest) and then every ``correlation_interval`` updates.

The likelihood treats the views as independent; their distortions are not
(``AccumulatorConfig.cross_view``: the correlation of corresponding pixels' x and y
between two views, the same for every pair). The covariance of the estimate is then
the sandwich ``H^-1 (sum_{t,s} J^T W Cov(d_t, d_s) W J) H^-1``, with ``H = sum_t J^T W J``
the information of the stacked frames, ``W`` the views' ``Sigma_x^-1`` and, space and
time separable, ``Cov(d_t, d_s) = rho_|t-s| Sigma_joint``; for n frames of the same
Jacobian that is

    C = VIF(n) (H^-1 + n H^-1 X H^-1),   X = sum_{v != w} J_v^T W_v C_vw W_w J_w,

``C_vw`` the cross-view block of ``Sigma_joint`` (per image axis: the correlation times
both views' standard deviations). Positively correlated views (a short baseline) move
together: the point shifts sideways and its depth is better known than independent
views say; anti-correlated ones change the disparity, and the depth is worse.

The published points may be of other pixels than the likelihood's (``add_shifts``): a caller that
knows a part of each frame's distortion (``shared_distortion``) records it per track, and the
estimate is moved by the linearised step of its views' mean, ``G^-1 sum_v J_v^T W_v d_v`` (``G`` one
frame's information), while the likelihood, the boxes and the predictions stay those of the measured
pixels; a lost track keeps the step of its last update.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .. import compiled
from ..column_table import Column, ColumnTable
from ..compiled import information_kernels, quadratic_kernels
from ..geometry import RefractiveCamera
from ..geometry.small_linalg import inv3
from .autocorrelation import CorrelationEstimate, ar1_autocorrelation, shrunk_autocorrelation, variance_inflation
from .distortion_model import DistortionKind, DistortionModel, uncertainty_threshold
from .distortion_shape import DistortionShape
from .gauss_newton import QuadraticStats, initial_points, levenberg_marquardt, normal_equations, project_views
from .track_estimate import EstimateStatus, TrackEstimate, usable


# Per-track state, one row per storage slot (``_rows`` maps track ids to slots; free slots are
# reused after a fill). Sizes: 'views' V, 'window' the ring length K.
STATE_COLUMNS = (
    # the quadratic form of S per view (gauss_newton.QuadraticStats)
    Column('stats_A', ('views', 2, 2), np.float64, 0.0),
    Column('stats_b', ('views', 2), np.float64, 0.0),
    Column('stats_c', ('views',), np.float64, 0.0),
    Column('stats_n', ('views',), np.float64, 0.0),
    Column('ring', ('window', 'views', 2), np.float64, np.nan),  # the last K frames' pixels (NaN: none)
    Column('points', (3,), np.float64, np.nan),                  # current estimate (NaN: none yet)
    Column('info', (3, 3), np.float64, 0.0),                     # Fisher information at the estimate
    Column('cov', (3, 3), np.float64, 0.0),                      # its inverse
    Column('frames', (), np.int64, 0),                           # frames with a measurement
    Column('status', (), np.int64, 0),                           # EstimateStatus flags
    Column('lost', (), bool, False),                             # the tracker lost it: no more updates
    Column('lost_vif', (), np.float64, 1.0),                     # its variance inflation when it was lost
    Column('lost_scale', (), np.float64, 1.0),                   # ... and the box scale (set_box_scale) then
    Column('step', (3,), np.float64, 0.0),                       # the shift step of its last update (add_shifts)
    # the linearisation of x_flat: at point lin_x value lin_f, Jacobian lin_J (taken at jac_x,
    # lin_age frames ago), visibility lin_vis per view
    Column('lin_x', (3,), np.float64, np.nan),
    Column('jac_x', (3,), np.float64, np.nan),
    Column('lin_f', ('views', 2), np.float64, 0.0),
    Column('lin_J', ('views', 2, 3), np.float64, 0.0),
    Column('lin_vis', ('views',), bool, False),
    Column('lin_age', (), np.int64, 0),
    Column('seed', (3,), np.float64, np.nan),                    # a start for the first solve (birth ML point)
    # add_shifts, per view: the shifts' sum, the frames with one, and all the frames measured
    Column('shift_sum', ('views', 2), np.float64, 0.0),
    Column('shift_n', ('views',), np.float64, 0.0),
    Column('shift_frames', ('views',), np.float64, 0.0),
)


@dataclass(frozen=True)
class AccumulatorConfig:
    """Parameters of :class:`TrackAccumulator` (validated on construction).

    ``lag1``: the AR(1) lag-1 autocorrelation of the distortion, the prior of the
    correlation correction (the settings table's ``distortion.lag1``, whose default
    this repeats: estimation does not import the settings); ``lag1_sd`` its prior
    standard deviation, ``shape_sd`` that of each lag's departure from the AR(1)
    shape (``autocorrelation.shrunk_autocorrelation``). ``cross_view``: the correlation
    (image x, y) of the distortion between views (``distortion.cross_view``; module
    docstring)."""

    tau: float = 0.01
    window: int = 32
    correct_correlation: bool = True
    correlation_interval: int = 30
    initial_iterations: int = 20
    relinearize_interval: int = 30
    relinearize_distance_m: float = 0.03
    capacity: int = 256
    lag1: float = 0.7
    lag1_sd: float = 0.1
    shape_sd: float = 0.05
    cross_view: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        uncertainty_threshold(self.tau)
        if not 0.0 <= self.lag1 < 1.0:
            raise ValueError(f'AccumulatorConfig.lag1 must be in [0, 1), got {self.lag1}')
        for name in ('lag1_sd', 'shape_sd'):
            if not getattr(self, name) > 0:
                raise ValueError(f'AccumulatorConfig.{name} must be > 0, got {getattr(self, name)}')
        if len(self.cross_view) != 2 or not all(-1.0 < c < 1.0 for c in self.cross_view):
            raise ValueError(f'AccumulatorConfig.cross_view must be two correlations in (-1, 1), got {self.cross_view}')
        if not self.relinearize_distance_m > 0:
            raise ValueError(f'AccumulatorConfig.relinearize_distance_m must be > 0, got {self.relinearize_distance_m}')
        for name in ('window', 'correlation_interval', 'initial_iterations', 'relinearize_interval', 'capacity'):
            if int(getattr(self, name)) < 1:
                raise ValueError(f'AccumulatorConfig.{name} must be >= 1, got {getattr(self, name)}')
        if self.window < 4:
            raise ValueError(f'AccumulatorConfig.window must be >= 4, got {self.window}')


# The columns of a TrackBatch (a column added here is carried by FrameEstimates and its readers too).
BATCH_COLUMNS = (
    Column('ids', (), np.int64, -1),
    Column('points', (3,), np.float64, np.nan),       # ML point (rig frame, m)
    Column('box_min', (3,), np.float64, np.nan),      # the uncertainty box (Alterman eq. 33)
    Column('box_max', (3,), np.float64, np.nan),
    Column('covariance', (3, 3), np.float64, np.nan),
    Column('n_frames', (), np.int64, 0),
    Column('status', (), np.int64, int(EstimateStatus.NO_FRAMES)),  # EstimateStatus flags
)


class TrackBatch(ColumnTable):
    """Estimates of several tracks, one row each (the columns of ``BATCH_COLUMNS``): ``ids`` (M,),
    ``points``/``box_min``/``box_max`` (M, 3), ``covariance`` (M, 3, 3), ``n_frames`` (M,), ``status`` (M,)
    ints of :class:`EstimateStatus`. Made from keyword arrays of M rows each (omitted columns: their fill;
    none at all: an empty batch)."""

    def __init__(self, **columns: object) -> None:
        super().__init__(BATCH_COLUMNS, values=columns)

    @property
    def usable(self) -> np.ndarray:
        """Mask (M,): the rows whose estimate is usable (``track_estimate.usable``)."""
        return usable(self.status)

    def estimate(self, k: int) -> TrackEstimate:
        return TrackEstimate(self.points[k], self.box_min[k], self.box_max[k], self.covariance[k],
                             int(self.n_frames[k]), EstimateStatus(int(self.status[k])))


class TrackAccumulator:
    """Online estimates for tracks seen by ``cameras`` (module docstring)."""

    EXTRA_COLUMNS: tuple[Column, ...] = ()  # per-track state a subclass adds to STATE_COLUMNS

    def __init__(self, cameras: Sequence[RefractiveCamera], models: Sequence[DistortionModel],
                 config: AccumulatorConfig = AccumulatorConfig()) -> None:
        if len(cameras) < 2 or len(models) != len(cameras):
            raise ValueError(f'TrackAccumulator needs >= 2 cameras and one model per camera, '
                             f'got {len(cameras)} cameras and {len(models)} models')
        self.cameras = list(cameras)
        self.models = list(models)
        self.config = config
        self._mixture = any(m.kind is DistortionKind.MIXTURE and m.alpha < 1.0 for m in models)
        self._weigh(models)
        self._threshold = uncertainty_threshold(config.tau)
        self._rows: dict[int, int] = {}
        self._sorted_ids = np.zeros(0, dtype=np.int64)
        self._sorted_rows = np.zeros(0, dtype=np.int64)
        self._free: list[int] = []
        self._prior = ar1_autocorrelation(config.lag1, config.window - 1)
        self._rho = self._prior.copy()
        self._box_scale = 1.0
        self._shape: DistortionShape | None = None  # the variance over the image (None: one per view)
        self._shift_reference: np.ndarray | None = None  # add_shifts' reference field (V, 3, 2)
        self._correlation: CorrelationEstimate | None = None
        self._updates = 0
        self._state = ColumnTable(STATE_COLUMNS + self.EXTRA_COLUMNS,
                                  sizes={'views': len(self.cameras), 'window': config.window})
        self._allocate(config.capacity)

    def _weigh(self, models: Sequence[DistortionModel]) -> None:
        """The per-view weights of ``models``: precisions (core, tail), whitening, cross-view terms."""
        self.models = list(models)
        self._precision = np.stack([m.precision for m in models])
        self._tail = np.stack([m.tail_precision for m in models])
        terms = [m.responsibility_terms() for m in models]  # the compiled mixture form's per-view constants
        self._gap = np.stack([np.zeros((2, 2)) if t is None else t[0] for t in terms])
        self._log_odds = np.array([0.0 if t is None else t[1] for t in terms])
        self._mixture_views = np.array([t is not None for t in terms])
        self._inv_chol = np.stack([np.linalg.inv(np.linalg.cholesky(m.covariance)) for m in models])
        self._cross = self._cross_view_weights(self.config.cross_view)

    def set_box_scale(self, scale: float) -> None:
        """Widen the live estimates' covariances (and boxes) by ``scale`` (>= 1, variance) from now on: the
        uncertainty of Sigma_x itself while it is still the unconfirmed prior
        (``online_distortion.DistortionStatistics.gate_covariance``). A landmark lost keeps the scale it had."""
        if not (np.isfinite(scale) and scale >= 1.0):
            raise ValueError(f'set_box_scale: scale must be a finite number >= 1, got {scale!r}')
        self._box_scale = float(scale)

    def set_models(self, models: Sequence[DistortionModel], shape: DistortionShape | None = None) -> None:
        """The distortion statistics changed (``online_distortion``): weigh the frames still in the window
        with ``models`` from now on, and each track's view with the variance ratio ``shape`` gives at its
        flat pixel (``distortion_shape``: ``Sigma_v s_v(x_flat)``; None: ``Sigma_v``); the frames already
        folded keep the weights of their own time.

        That is the likelihood of a sea whose statistics change: each frame with its own ``Sigma_x``
        (re-weighting old calm frames with today's rough statistics would throw their information
        away, and old rough frames with today's calm ones would overstate it). The window's frames are
        the recent ones, whose statistics are still being learnt (``window`` frames, ~1 s), so they take
        the newest estimate, also the first frames of a landmark born while the estimate settles."""
        if len(models) != len(self.cameras) or any(m.kind is not o.kind or m.alpha != o.alpha
                                                   or m.tail_scale != o.tail_scale
                                                   for m, o in zip(models, self.models)):
            raise ValueError('set_models: one model per view, of the same kind, alpha and tail as before')
        if shape is not None and len(shape.ratios) != len(self.cameras):
            raise ValueError(f'set_models: a shape of {len(shape.ratios)} views for {len(self.cameras)}')
        self._weigh(models)
        self._shape = shape

    def _view_weights(self, rows: np.ndarray) -> np.ndarray | None:
        """``1 / s_v(x_flat)`` (M, V) of ``rows`` at their linearisation's flat pixels (None: no shape)."""
        if self._shape is None:
            return None
        flat = np.where(self._state.lin_vis[rows][..., None], self._state.lin_f[rows], np.nan)
        return 1.0 / self._shape.scales(flat)

    # ------------------------------------------------------------ storage
    def _allocate(self, capacity: int) -> None:
        """Grow the storage to ``capacity`` slots (fill values), the new ones free."""
        old = len(self._state)
        self._state.grow(capacity - old)
        self._free.extend(range(capacity - 1, old - 1, -1))

    def _rows_of(self, ids: np.ndarray, *, create: bool) -> np.ndarray:
        """Rows (M,) of track ids (M,); unknown ids get fresh rows when ``create``, else KeyError."""
        known = self._sorted_ids
        pos = np.minimum(np.searchsorted(known, ids), max(len(known) - 1, 0))
        hit = (known[pos] == ids) if len(known) else np.zeros(len(ids), dtype=bool)
        rows = np.where(hit, self._sorted_rows[pos] if len(known) else 0, -1)
        if not hit.all():
            missing = ids[~hit]
            if not create:
                raise KeyError(f'unknown track ids {missing[:5].tolist()}')
            while len(self._free) < len(missing):
                self._allocate(2 * len(self._state))
            fresh = np.array([self._free.pop() for _ in range(len(missing))], dtype=np.int64)
            self._rows.update(zip(missing.tolist(), fresh.tolist()))
            self._state.fill(fresh)
            rows[~hit] = fresh
            self._reindex()
        return rows

    def _reindex(self) -> None:
        ids = np.fromiter(self._rows.keys(), dtype=np.int64, count=len(self._rows))
        rows = np.fromiter(self._rows.values(), dtype=np.int64, count=len(self._rows))
        order = np.argsort(ids)
        self._sorted_ids, self._sorted_rows = ids[order], rows[order]

    def __len__(self) -> int:
        return len(self._rows)

    def known(self, track_ids: Sequence[int]) -> np.ndarray:
        """Mask (M,): which of ``track_ids`` have a row (were ever updated and not dropped)."""
        return np.isin(np.asarray(track_ids, dtype=np.int64), self._sorted_ids)

    def mark_lost(self, track_ids: Sequence[int]) -> None:
        """The tracker lost these tracks: keep their estimates (and boxes, and shift steps), stop updating them."""
        rows = np.array([self._rows[t] for t in track_ids if t in self._rows], dtype=np.int64)
        st = self._state
        fresh = rows[~st.lost[rows]]
        st.lost_vif[fresh] = variance_inflation(self._rho, st.frames[fresh])
        st.lost_scale[fresh] = self._box_scale
        st.lost[rows] = True
        st.status[rows] |= int(EstimateStatus.LOST)

    def revive(self, track_ids: Sequence[int]) -> None:
        """A new track continues these (lost) ones: they take updates again, their statistics kept."""
        for tid in track_ids:
            row = self._rows.get(int(tid))
            if row is not None:
                self._state.lost[row] = False
                self._state.status[row] &= ~int(EstimateStatus.LOST)

    def drop(self, track_ids: Sequence[int]) -> None:
        """Forget these tracks entirely (their rows are reused)."""
        for tid in track_ids:
            row = self._rows.pop(tid, None)
            if row is not None:
                self._free.append(row)
        self._reindex()

    # ------------------------------------------------------------- update
    def update(self, track_ids: Sequence[int], pixels: np.ndarray, starts: np.ndarray | None = None) -> TrackBatch:
        """Add one frame (M, V, 2) for tracks ``track_ids`` (M,) and return their refreshed estimates.

        NaN pixels (a view missed the point) are skipped and flagged; lost
        tracks are ignored. ``starts`` (M, 3), optional: a point near the optimum for
        tracks without an estimate yet (e.g. the birth matcher's ML point), used instead
        of the closed-form start, so their first solve takes one or two LM steps.
        """
        px = np.asarray(pixels, dtype=np.float64)
        ids = np.asarray(list(track_ids), dtype=np.int64)
        if px.shape != (len(ids), len(self.cameras), 2):
            raise ValueError(f'pixels must have shape ({len(ids)}, {len(self.cameras)}, 2), got {px.shape}')
        rows = self._rows_of(ids, create=True)
        if starts is not None:
            st = np.asarray(starts, dtype=np.float64).reshape(len(ids), 3)
            fresh = ~np.isfinite(self._state.points[rows]).all(axis=1)
            self._state.seed[rows[fresh]] = st[fresh]
        live = ~self._state.lost[rows]
        rows, px = rows[live], px[live]
        ok = np.isfinite(px).all(axis=-1)  # (M, V)
        px = np.where(ok[..., None], px, np.nan)
        self._state.status[rows[~ok.all(axis=1)]] |= int(EstimateStatus.NAN_INPUT)
        slot = self._state.frames[rows] % self.config.window
        leaving = self._state.ring[rows, slot]  # (M, V, 2) frame that drops out of the window
        self._state.ring[rows, slot] = px
        self._state.frames[rows] += ok.any(axis=1)
        self._fold(rows, leaving, mixture_fold=self._mixture)
        self._solve(rows)
        self._updates += 1
        if self.config.correct_correlation and self._correlation_due():
            self._refresh_correlation()
        return self._batch(ids[live], rows, updated=True)

    def _fold(self, rows: np.ndarray, px: np.ndarray, *, mixture_fold: bool) -> None:
        """Add frames (M, V, 2) to the quadratic form (mixture: with their current IRLS weight)."""
        ok = np.isfinite(px).all(axis=-1)
        if not ok.any():
            return
        w = self._view_weights(rows)
        if mixture_fold:
            add = self._mixture_stats(rows, px[:, None], w)
        else:
            add = QuadraticStats.from_pixels(px[:, None], self._precision).weighted(w)
        self._state.stats_A[rows] += add.A
        self._state.stats_b[rows] += add.b
        self._state.stats_c[rows] += add.c
        self._state.stats_n[rows] += add.n

    def _core_weights(self, flat: np.ndarray, pixels: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
        """Core responsibilities (M, F, V) of pixels (M, F, V, 2) around flat pixels (M, 1, V, 2); ``weights``
        (M, F, V) the views' precision weights (``_view_weights``; None: 1)."""
        resid = np.nan_to_num(flat - pixels)
        if weights is not None:
            resid = resid * np.sqrt(weights)[..., None]
        return np.stack([m.core_responsibility(resid[:, :, i]) for i, m in enumerate(self.models)], axis=2)

    def _window_stats(self, rows: np.ndarray) -> QuadraticStats:
        st = self._state
        base = QuadraticStats(st.stats_A[rows].copy(), st.stats_b[rows].copy(), st.stats_c[rows].copy(),
                              st.stats_n[rows].copy())
        ring = self._state.ring[rows]  # (M, K, V, 2)
        w = self._view_weights(rows)
        if self._mixture:
            win = self._mixture_stats(rows, ring, w)
        else:
            win = QuadraticStats.from_pixels(ring, self._precision).weighted(w)
        return QuadraticStats(base.A + win.A, base.b + win.b, base.c + win.c, base.n + win.n)

    def _mixture_stats(self, rows: np.ndarray, pixels: np.ndarray, weights: np.ndarray | None) -> QuadraticStats:
        """The form of frames ``pixels`` (M, F, V, 2) of ``rows`` under eq. 40's IRLS weights about their
        predicted flat pixels, each view weighed by ``weights`` (M, V) (None: 1): by the compiled kernel
        (``compiled.quadratic_kernels``) where that runs, else :meth:`_mixture_stats_numpy`."""
        if not compiled.enabled():
            return self._mixture_stats_numpy(rows, pixels, weights)
        w = np.ones((pixels.shape[0], pixels.shape[2])) if weights is None else weights
        a, b, c, n = quadratic_kernels.mixture_stats(pixels, self._predicted_flat(rows), w, self._precision, self._tail,
                                                     self._gap, self._log_odds, self._mixture_views)
        return QuadraticStats(a, b, c, n)

    def _mixture_stats_numpy(self, rows: np.ndarray, pixels: np.ndarray, weights: np.ndarray | None
                             ) -> QuadraticStats:
        """:meth:`_mixture_stats` in numpy (the reference of its kernel)."""
        g = self._core_weights(self._predicted_flat(rows)[:, None], pixels,
                               None if weights is None else weights[:, None])
        return QuadraticStats.from_mixture(pixels, g, self._precision, self._tail).weighted(weights)

    def _predicted_flat(self, rows: np.ndarray) -> np.ndarray:
        """``x_flat`` (M, V, 2) at the current points, from each track's linearisation."""
        d = np.nan_to_num(self._state.points[rows] - self._state.lin_x[rows])
        return self._state.lin_f[rows] + np.einsum('mvij,mj->mvi', self._state.lin_J[rows], d)

    def _relinearize(self, rows: np.ndarray, *, jacobian: bool = True) -> None:
        flat, jac, vis = project_views(self.cameras, self._state.points[rows], jacobian=jacobian)
        if not jacobian:  # keep J, move the linearisation point to where x_flat is exact
            jac = self._state.lin_J[rows]
        self._state.lin_x[rows] = self._state.points[rows]
        self._state.lin_f[rows] = np.nan_to_num(flat)
        self._state.lin_J[rows] = np.nan_to_num(jac)
        self._state.lin_vis[rows] = vis
        if jacobian:
            self._state.lin_age[rows] = 0
            self._state.jac_x[rows] = self._state.points[rows]

    def _linear_step(self, rows: np.ndarray, stats: QuadraticStats) -> None:
        """Exact minimiser of S with x_flat linearised at each track's linearisation point."""
        st = self._state
        info, grad = normal_equations(st.lin_J[rows], stats, st.lin_f[rows], st.lin_vis[rows])
        cov, det = inv3(info)
        ok = np.isfinite(cov).all(axis=(1, 2)) & (np.abs(det) > 1e-300)
        step = -np.einsum('mij,mj->mi', np.where(ok[:, None, None], cov, 0.0), grad)
        self._state.points[rows] = np.where(ok[:, None], self._state.lin_x[rows] + step, self._state.points[rows])
        self._state.info[rows] = info
        self._state.cov[rows] = np.where(ok[:, None, None], cov, np.nan)

    def _solve(self, rows: np.ndarray) -> None:
        st = self._state
        fresh = ~np.isfinite(st.points[rows]).all(axis=1)
        seen = np.isfinite(st.ring[rows]).all(axis=-1).any(axis=1).sum(axis=1) + (st.stats_n[rows] > 0).sum(axis=1)
        new = rows[fresh & (seen >= 2)]
        converged = np.ones(len(new), dtype=bool)
        if len(new):
            seeded = np.isfinite(self._state.seed[new]).all(axis=1)
            start = self._state.seed[new].copy()
            cold = new[~seeded]
            if len(cold):  # no seed: closed-form start, then LM
                x0 = initial_points(self.cameras, np.nanmean(self._state.ring[cold], axis=1))
                self._state.points[cold] = x0
                self._state.lin_x[cold] = x0
                sol = levenberg_marquardt(self.cameras, self._window_stats(cold), x0,
                                          max_iterations=self.config.initial_iterations)
                start[~seeded], converged[~seeded] = sol.points, sol.converged
            # a seed (the birth matcher's ML point of these pixels) is at or next to the optimum:
            # one linearisation there and the exact linearised step replace the LM, which would
            # spend ~3 projections with Jacobians per view confirming it
            self._state.points[new] = start
        old = rows[~fresh]
        redo = np.zeros(len(old), dtype=bool)  # old tracks to relinearise
        jacobian = len(new) > 0
        if len(old):
            # O(views) per frame: solve the linearised problem, relinearise only
            # when the point has moved or the linearisation is old.
            # the IRLS weights of this frame serve the relinearised step below too (one fixed point)
            stats = self._window_stats(old)
            self._linear_step(old, stats)
            self._state.lin_age[old] += 1
            moved = np.linalg.norm(self._state.points[old] - self._state.lin_x[old], axis=-1)
            # the Jacobian is refreshed on schedule, or once the point has left
            # the region where it was computed (it sets the box's shape)
            jac_moved = np.linalg.norm(self._state.points[old] - self._state.jac_x[old], axis=-1)
            old_age = (self._state.lin_age[old] >= self.config.relinearize_interval) | ~(
                jac_moved <= 2.0 * self.config.relinearize_distance_m)
            far = ~(moved <= self.config.relinearize_distance_m)
            half = 0.5 * self.config.relinearize_distance_m
            if old_age.any():
                # one projection call has a large fixed cost: relinearise every
                # track that is half-way due together with the ones that must
                redo = old_age | (self._state.lin_age[old] >= self.config.relinearize_interval // 2) | ~(
                    moved <= half) | ~(jac_moved <= 2.0 * half)
                jacobian = True
            elif far.any() or jacobian:
                # the point moved: refresh the value of x_flat (the Jacobian changes by
                # O(move / range) and is refreshed on the age schedule, or with the new tracks')
                redo = far | ~(moved <= half)
        # one projection per view for everything relinearised this frame (new tracks included)
        again = np.concatenate([new, old[redo]])
        if len(again):
            self._relinearize(again, jacobian=jacobian)
        if len(new):
            self._linear_step(new, self._window_stats(new))
            self._store(new, converged)
        if redo.any():
            self._linear_step(old[redo], stats.take(np.flatnonzero(redo)))
        if len(old):
            self._store(old, np.ones(len(old), dtype=bool))
        self._state.status[rows[seen < 2]] |= int(EstimateStatus.TOO_FEW_VIEWS)

    def _store(self, rows: np.ndarray, converged: np.ndarray) -> None:
        points = self._state.points[rows]
        keep = int(EstimateStatus.NAN_INPUT | EstimateStatus.LOST)
        flags = self._state.status[rows] & keep
        surface = max(cam.interface.offset for cam in self.cameras)
        flags |= np.where(~np.isfinite(points).all(axis=1) | (points[:, 2] <= surface),
                          int(EstimateStatus.BELOW_SURFACE), 0)
        flags |= np.where(~self._state.lin_vis[rows].all(axis=1), int(EstimateStatus.NOT_VISIBLE), 0)
        flags |= np.where(~converged, int(EstimateStatus.NOT_CONVERGED), 0)
        self._state.status[rows] = flags

    def _correlation_due(self) -> bool:
        """Refresh at updates 1, 2, 4, 8, ... below ``correlation_interval``, then every interval."""
        n, every = self._updates, self.config.correlation_interval
        return n % every == 0 or (n < every and n & (n - 1) == 0)

    def _mean_removed(self, rows: np.ndarray) -> np.ndarray:
        """Per track (M,), the share of its 2V whitened pixel means that its fitted point removes:
        ``trace(P S) / 2V`` with ``P`` the fit's projection and ``S`` the components' correlation,
        ``= (3 + trace(G^-1 X)) / 2V`` (``G`` a frame's information, ``X`` its cross-view term);
        3 / 2V for independent views."""
        base = 3.0 / (2.0 * len(self.cameras))
        if self._cross is None:
            return np.full(len(rows), min(base, 1.0))
        jac = self._state.lin_J[rows] * self._state.lin_vis[rows][..., None, None]
        info = np.einsum('mvai,vab,mvbj->mij', jac, self._precision, jac)
        with np.errstate(all='ignore'):  # a point no view sees has no information: the plain share
            inverse, det = inv3(info)
            ratio = np.einsum('mij,mji->m', inverse, self._cross_information(rows))
        ratio = np.where(np.isfinite(ratio) & (np.abs(det) > 0), ratio, 0.0)
        return np.clip(base + ratio / (2.0 * len(self.cameras)), 0.0, 1.0)

    def _cross_information(self, rows: np.ndarray) -> np.ndarray:
        """``X = sum_{v != w} J_v^T W_v C_vw W_w J_w`` (M, 3, 3) of one frame (module docstring)."""
        jac = self._state.lin_J[rows] * self._state.lin_vis[rows][..., None, None]
        return np.einsum('mvai,vwab,mwbj->mij', jac, self._cross, jac)

    def _refresh_correlation(self) -> None:
        """The autocorrelation of the live tracks' whitened window residuals, shrunk towards the prior."""
        rows = np.array([r for r in self._rows.values() if not self._state.lost[r]], dtype=np.int64)
        rows = rows[np.isfinite(self._state.points[rows]).all(axis=1)] if len(rows) else rows
        if len(rows) < 1:
            return
        k = self.config.window
        # the ring in time order, oldest first
        order = (self._state.frames[rows, None] + np.arange(k)[None]) % k
        d = np.take_along_axis(self._window_residuals(rows), order[:, :, None, None], axis=1)
        ic = self._inv_chol  # lower triangular (V, 2, 2)
        white = np.stack([ic[:, 0, 0] * d[..., 0], ic[:, 1, 0] * d[..., 0] + ic[:, 1, 1] * d[..., 1]], axis=-1)
        seq = white.transpose(0, 2, 1, 3).reshape(-1, k, 2)
        seq = np.where((np.abs(seq) < 5.0).all(axis=-1)[..., None], seq, np.nan)
        lengths = np.repeat(np.maximum(self._state.frames[rows], 1), len(self.cameras))
        removed = np.repeat(self._mean_removed(rows), len(self.cameras))
        self._correlation = shrunk_autocorrelation(seq, lengths, prior=self._prior, prior_sd=self.config.lag1_sd,
                                                   shape_sd=self.config.shape_sd, mean_removed=removed)
        self._rho = self._correlation.rho

    def _window_residuals(self, rows: np.ndarray) -> np.ndarray:
        """``x - x_flat(X_hat)`` (M, K, V, 2) of the window's frames, in ring order (NaN: no pixel)."""
        return self._state.ring[rows] - self._predicted_flat(rows)[:, None]

    # ----------------------------------------------------------- results
    def estimates(self, track_ids: Sequence[int] | None = None) -> TrackBatch:
        """Current estimates of ``track_ids`` (all known tracks when None)."""
        ids = np.asarray(list(self._rows) if track_ids is None else list(track_ids), dtype=np.int64)
        return self._batch(ids, self._rows_of(ids, create=False))

    def _cross_view_weights(self, correlation: Sequence[float]) -> np.ndarray | None:
        """``W_v C_vw W_w`` (V, V, 2, 2), zero on the diagonal, of cross-view correlations ``correlation``
        (x, y) between every pair of views (module docstring); None when they are zero."""
        corr = np.asarray(correlation, dtype=np.float64)
        if not corr.any():
            return None
        sd = np.stack([m.sigma for m in self.models])  # (V, 2)
        n = len(self.models)
        out = np.zeros((n, n, 2, 2))
        for v in range(n):
            for w in range(n):
                if v != w:
                    out[v, w] = self._precision[v] @ np.diag(corr * sd[v] * sd[w]) @ self._precision[w]
        return out

    def _batch(self, ids: np.ndarray, rows: np.ndarray, *, updated: bool = False) -> TrackBatch:
        """The estimates of ``rows``; ``updated``: they were just updated (their shift steps are kept for
        when they are lost: a lost track's estimate does not change, whatever the statistics do since)."""
        cov = self._state.cov[rows]
        if self._cross is not None:  # the sandwich of cross-view correlated distortion
            n = self._state.frames[rows].astype(np.float64)[:, None, None]
            cov = cov + n * np.einsum('mij,mjk,mkl->mil', cov, self._cross_information(rows), cov)
        if self.config.correct_correlation:
            vif = np.where(self._state.lost[rows], self._state.lost_vif[rows],
                           variance_inflation(self._rho, self._state.frames[rows]))
            cov = cov * vif[:, None, None]
        cov = cov * np.where(self._state.lost[rows], self._state.lost_scale[rows], self._box_scale)[:, None, None]
        with np.errstate(invalid='ignore'):
            half = np.sqrt(self._threshold * np.maximum(np.einsum('mii->mi', cov), 0.0))
        status = self._state.status[rows].copy()
        status[self._state.frames[rows] == 0] |= int(EstimateStatus.NO_FRAMES)
        status[~np.isfinite(cov).all(axis=(1, 2))] |= int(EstimateStatus.NOT_CONVERGED)
        lost = self._state.lost[rows]
        steps = np.where(lost[:, None], self._state.step[rows], self._shift_steps(rows))
        if updated:
            self._state.step[rows] = steps
        pts = self._state.points[rows] - steps
        return TrackBatch(ids=ids, points=pts, box_min=pts - half, box_max=pts + half, covariance=cov,
                          n_frames=self._state.frames[rows].copy(), status=status)

    def predicted_pixels(self, track_ids: Sequence[int]) -> np.ndarray:
        """``x_flat`` (M, V, 2) of the tracks' current estimates in every view, from each track's
        linearisation (no projection); NaN where a view does not see the point or there is no estimate."""
        ids = np.asarray(list(track_ids), dtype=np.int64)
        rows = self._rows_of(ids, create=False)
        flat = self._predicted_flat(rows)
        ok = self._state.lin_vis[rows] & np.isfinite(self._state.points[rows]).all(axis=1)[:, None]
        return np.where(ok[..., None], flat, np.nan)

    def linearisation(self, track_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The estimates of the measured pixels (no shifts, :meth:`add_shifts`): ``x_flat`` (M, V, 2) as
        :meth:`predicted_pixels`, its Jacobians (M, V, 2, 3) and the points (M, 3); NaN where unknown."""
        ids = np.asarray(list(track_ids), dtype=np.int64)
        flat = self.predicted_pixels(ids)
        rows = self._rows_of(ids, create=False)
        jac = np.where(np.isfinite(flat).all(axis=-1)[..., None, None], self._state.lin_J[rows], np.nan)
        return flat, jac, self._state.points[rows].copy()

    def add_shifts(self, track_ids: Sequence[int], shifts: np.ndarray, measured: np.ndarray) -> None:
        """This frame's ``shifts`` (M, V, 2) of ``track_ids`` (M,), to be taken off their measured pixels in
        the published estimates (``shared_distortion``); ``measured`` (M, V): the views that saw them this
        frame (a NaN shift in a measured view: nothing known to take off, the frame still counts). The
        estimates stay those of the measured pixels, and :meth:`estimates` moves each point by the
        linearised step of its views' shifts, summed with the reference (:meth:`set_shift_reference`) once
        per shift and averaged over all its measured frames. New ids get rows (call before :meth:`update`)."""
        rows = self._rows_of(np.asarray(list(track_ids), dtype=np.int64), create=True)
        d = np.asarray(shifts, dtype=np.float64)
        seen = np.asarray(measured, dtype=bool)
        ok = np.isfinite(d).all(axis=-1) & seen
        np.add.at(self._state.shift_sum, rows, np.where(ok[..., None], d, 0.0))
        np.add.at(self._state.shift_n, rows, ok.astype(np.float64))
        np.add.at(self._state.shift_frames, rows, seen.astype(np.float64))

    def set_shift_reference(self, reference: np.ndarray) -> None:
        """The affine field (V, 3, 2) about the image origin added to every track's mean shift (in the views it
        has shifts in), at its flat pixel: ``shared_distortion``'s ``D(now)``."""
        ref = np.asarray(reference, dtype=np.float64)
        if ref.shape != (len(self.cameras), 3, 2) or not np.isfinite(ref).all():
            raise ValueError(f'set_shift_reference: a finite ({len(self.cameras)}, 3, 2) field, got {ref.shape}')
        self._shift_reference = ref.copy()

    def _shift_steps(self, rows: np.ndarray) -> np.ndarray:
        """The step (M, 3) the views' mean shifts ``d_v`` (over all the measured frames, 0 where none was
        known) move each point by (:meth:`add_shifts`):
        ``G^-1 sum_v J_v^T W_v d_v`` with ``G = sum_v J_v^T W_v J_v`` one frame's information over the views
        that see the point, those without a shift included (``d_v = 0``: a view with shifts in one view only
        would leave ``G`` singular, its step rounding noise; the linearised least squares are linear in the
        pixels); 0 without shifts. By its kernel where that runs,
        else in numpy here (the reference)."""
        st = self._state
        n = st.shift_n[rows]
        steps = np.zeros((len(rows), 3))
        have = (n > 0).any(axis=1) & np.isfinite(st.points[rows]).all(axis=1)
        if not have.any():
            return steps
        r, n = rows[have], n[have]
        seen = st.lin_vis[r] & (n > 0)
        total = st.shift_sum[r]
        ref = self._shift_reference
        if ref is not None:  # D(now) at the flat pixel, once per shift
            total = total + n[..., None] * (ref[None, :, 0] + np.einsum('mvi,vij->mvj', st.lin_f[r], ref[:, 1:]))
        with np.errstate(invalid='ignore'):  # 0 / 0 in a view never measured: not seen, masked below
            mean = total / np.maximum(st.shift_frames[r], n)[..., None]
        if compiled.enabled():  # the same step by its kernel (compiled.information_kernels)
            weights = self._view_weights(r)
            steps[have] = information_kernels.shift_steps(
                st.lin_J[r], self._precision, np.ones(seen.shape) if weights is None else weights, seen, mean,
                visible=st.lin_vis[r])
            return steps
        # G of every view that sees the point (as pixel_steps): a view without a known shift has d = 0
        jac, prec, inverse, singular = self._frame_information(r, st.lin_vis[r])
        grad = np.einsum('mvai,mvab,mvb->mi', jac, prec, np.where(seen[..., None], mean, 0.0))
        with np.errstate(all='ignore'):
            step = np.einsum('mij,mj->mi', inverse, grad)
        steps[have] = np.where((np.isfinite(step).all(axis=1) & ~singular)[:, None], step, 0.0)
        return steps

    def _frame_information(self, rows: np.ndarray, seen: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One frame's linearised least squares of ``rows`` over the views ``seen`` (M, V): the Jacobians
        ``J_v`` (M, V, 2, 3) (0 where not seen), the weights ``W_v`` (M, V, 2, 2) (``Sigma_v^-1`` over the
        view's shape scale), ``G^-1`` (M, 3, 3) of ``G = sum_v J_v^T W_v J_v`` and where ``G`` is singular (M,)."""
        weights = self._view_weights(rows)
        prec = self._precision[None] * (1.0 if weights is None else np.nan_to_num(weights)[..., None, None])
        jac = self._state.lin_J[rows] * seen[..., None, None]
        info = np.einsum('mvai,mvab,mvbj->mij', jac, prec, jac)
        with np.errstate(all='ignore'):
            inverse, det = inv3(info)
        return jac, prec, inverse, ~(np.abs(det) > 0)

    def pixel_steps(self, track_ids: Sequence[int]) -> np.ndarray:
        """Per track (M, V, 3, 2) the operators ``K_v`` by which its estimate moves, ``sum_v K_v d_v``, when all
        its pixels in view ``v`` are moved by ``d_v``: ``K_v = G^-1 J_v^T W_v`` (:meth:`_frame_information`, over
        the views of its current linearisation; the linearised least squares are linear in the pixels); NaN
        for tracks without an estimate (or unknown here). Used to carry an estimate over from one track of a
        feature to another that follows it a fraction of a pixel away (``batch.chunk_merge``)."""
        ids = np.asarray(list(track_ids), dtype=np.int64)
        out = np.full((len(ids), len(self.cameras), 3, 2), np.nan)
        known = self.known(ids)
        if not known.any():
            return out
        rows = self._rows_of(ids[known], create=False)
        have = np.isfinite(self._state.points[rows]).all(axis=1)
        rows = rows[have]
        jac, prec, inverse, singular = self._frame_information(rows, self._state.lin_vis[rows])
        with np.errstate(all='ignore'):
            ops = np.einsum('mij,mvaj,mvab->mvib', inverse, jac, prec)
        ops[singular | ~np.isfinite(ops).all(axis=(1, 2, 3))] = np.nan
        out[np.flatnonzero(known)[have]] = ops
        return out

    def absorbed(self, track_ids: Sequence[int]) -> np.ndarray:
        """``J C J^T`` (M, V, 2, 2) with ``C`` the inverse of the stacked frames' information (no
        correlation or cross-view widening): the part of a frame's distortion its own fit absorbs, for
        independent frames ``Cov(x - x_flat(A_hat)) = Sigma_x - J C J^T`` (``online_distortion``); 0 where
        unknown."""
        rows = self._rows_of(np.asarray(list(track_ids), dtype=np.int64), create=False)
        jac, cov = self._state.lin_J[rows], np.nan_to_num(self._state.cov[rows])
        return np.einsum('mvij,mjk,mvlk->mvil', jac, cov, jac)

    def prediction(self, track_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Where the tracks' points should appear: ``x_flat`` (M, V, 2) of their estimates (as
        :meth:`predicted_pixels`) and its covariance ``J C J^T`` (M, V, 2, 2) from the estimate's
        covariance ``C`` (inflated as the boxes are); NaN where unknown."""
        ids = np.asarray(list(track_ids), dtype=np.int64)
        rows = self._rows_of(ids, create=False)
        cov = self._batch(ids, rows).covariance
        jac = self._state.lin_J[rows]
        return self.predicted_pixels(ids), np.einsum('mvij,mjk,mvlk->mvil', jac, cov, jac)

    @property
    def autocorrelation(self) -> np.ndarray:
        """The autocorrelation ``rho_0..rho_{window-1}`` currently used for the correction."""
        return self._rho.copy()

    @property
    def correlation(self) -> CorrelationEstimate | None:
        """The last refresh of the correlation (prior, data weight, pairs); None before the first."""
        return self._correlation

"""Running ML estimates for many tracks, O(views) work per new frame per track.

Each track keeps (constant memory, however long it lives):
* the quadratic form of S per view (``gauss_newton.QuadraticStats``): for the
  Gaussian model these are exact sufficient statistics of all its frames;
* a ring buffer of its last ``window`` frames. For the mixture (eq. 40) those
  frames are re-weighted by IRLS at every update; a frame leaving the window is
  folded into the quadratic form with its last weight, so an outlier stays
  down-weighted for good. The window also feeds the autocorrelation estimate;
* its current estimate, refreshed by one warm-started Gauss-Newton step per
  new frame (the optimum moves by a fraction of its uncertainty per frame).

A track reported lost stops updating (Alterman Fig. 12: a detected loss keeps
what was estimated before it). The correlation correction of
``continuous_ml`` uses the autocorrelation pooled over the windows of all
live tracks, refreshed every ``correlation_interval`` updates.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..geometry import RefractiveCamera
from .autocorrelation import pooled_autocorrelation, variance_inflation
from .distortion_model import DistortionKind, DistortionModel, uncertainty_threshold
from .gauss_newton import QuadraticStats, initial_points, levenberg_marquardt, project_views
from .track_estimate import EstimateStatus, TrackEstimate


@dataclass(frozen=True)
class AccumulatorConfig:
    """Parameters of :class:`TrackAccumulator` (validated on construction)."""

    tau: float = 0.01
    window: int = 32
    correct_correlation: bool = True
    correlation_interval: int = 15
    initial_iterations: int = 20
    capacity: int = 256

    def __post_init__(self) -> None:
        uncertainty_threshold(self.tau)
        for name in ('window', 'correlation_interval', 'initial_iterations', 'capacity'):
            if int(getattr(self, name)) < 1:
                raise ValueError(f'AccumulatorConfig.{name} must be >= 1, got {getattr(self, name)}')
        if self.window < 4:
            raise ValueError(f'AccumulatorConfig.window must be >= 4, got {self.window}')


@dataclass(frozen=True)
class TrackBatch:
    """Estimates of several tracks: ``ids`` (M,), ``points``/``box_min``/``box_max``
    (M, 3), ``covariance`` (M, 3, 3), ``n_frames`` (M,), ``status`` (M,) ints of
    :class:`EstimateStatus`."""

    ids: np.ndarray
    points: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    covariance: np.ndarray
    n_frames: np.ndarray
    status: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def usable(self) -> np.ndarray:
        benign = int(EstimateStatus.NAN_INPUT | EstimateStatus.LOST)
        return (self.status & ~benign) == 0

    def estimate(self, k: int) -> TrackEstimate:
        return TrackEstimate(self.points[k], self.box_min[k], self.box_max[k], self.covariance[k],
                             int(self.n_frames[k]), EstimateStatus(int(self.status[k])))


class TrackAccumulator:
    """Online estimates for tracks seen by ``cameras`` (module docstring)."""

    def __init__(self, cameras: Sequence[RefractiveCamera], models: Sequence[DistortionModel],
                 config: AccumulatorConfig = AccumulatorConfig()) -> None:
        if len(cameras) < 2 or len(models) != len(cameras):
            raise ValueError(f'TrackAccumulator needs >= 2 cameras and one model per camera, '
                             f'got {len(cameras)} cameras and {len(models)} models')
        self.cameras = list(cameras)
        self.models = list(models)
        self.config = config
        self._mixture = any(m.kind is DistortionKind.MIXTURE and m.alpha < 1.0 for m in models)
        self._precision = np.stack([m.precision for m in models])
        self._inv_chol = np.stack([np.linalg.inv(np.linalg.cholesky(m.covariance)) for m in models])
        self._threshold = uncertainty_threshold(config.tau)
        self._rows: dict[int, int] = {}
        self._free: list[int] = []
        self._rho = np.array([1.0])
        self._updates = 0
        self._allocate(config.capacity)

    # ------------------------------------------------------------ storage
    def _allocate(self, capacity: int) -> None:
        v, k = len(self.cameras), self.config.window
        old = getattr(self, '_cap', 0)
        grow = {
            '_stats_A': (capacity, v, 2, 2), '_stats_b': (capacity, v, 2), '_stats_c': (capacity, v),
            '_stats_n': (capacity, v), '_ring': (capacity, k, v, 2), '_points': (capacity, 3),
            '_info': (capacity, 3, 3), '_frames': (capacity,), '_status': (capacity,), '_lost': (capacity,),
        }
        for name, shape in grow.items():
            fill = np.nan if name in ('_ring', '_points') else 0
            dtype = bool if name == '_lost' else (np.int64 if name in ('_frames', '_status') else float)
            arr = np.full(shape, fill, dtype=dtype)
            if old:
                arr[:old] = getattr(self, name)
            setattr(self, name, arr)
        self._free.extend(range(capacity - 1, old - 1, -1))
        self._cap = capacity

    def _row(self, track_id: int) -> int:
        row = self._rows.get(track_id)
        if row is None:
            if not self._free:
                self._allocate(2 * self._cap)
            row = self._free.pop()
            self._rows[track_id] = row
            self._reset_row(row)
        return row

    def _reset_row(self, row: int) -> None:
        for name in ('_stats_A', '_stats_b', '_stats_c', '_stats_n', '_info', '_frames', '_status'):
            getattr(self, name)[row] = 0
        self._ring[row] = np.nan
        self._points[row] = np.nan
        self._lost[row] = False

    def __len__(self) -> int:
        return len(self._rows)

    def mark_lost(self, track_ids: Sequence[int]) -> None:
        """The tracker lost these tracks: keep their estimates, stop updating them."""
        for tid in track_ids:
            if tid in self._rows:
                row = self._rows[tid]
                self._lost[row] = True
                self._status[row] |= int(EstimateStatus.LOST)

    def drop(self, track_ids: Sequence[int]) -> None:
        """Forget these tracks entirely (their rows are reused)."""
        for tid in track_ids:
            row = self._rows.pop(tid, None)
            if row is not None:
                self._free.append(row)

    # ------------------------------------------------------------- update
    def update(self, track_ids: Sequence[int], pixels: np.ndarray) -> TrackBatch:
        """Add one frame (M, V, 2) for tracks ``track_ids`` (M,) and return their refreshed estimates.

        NaN pixels (a view missed the point) are skipped and flagged; lost
        tracks are ignored.
        """
        px = np.asarray(pixels, dtype=np.float64)
        ids = np.asarray(list(track_ids), dtype=np.int64)
        if px.shape != (len(ids), len(self.cameras), 2):
            raise ValueError(f'pixels must have shape ({len(ids)}, {len(self.cameras)}, 2), got {px.shape}')
        rows = np.array([self._row(int(t)) for t in ids], dtype=np.int64)
        live = ~self._lost[rows]
        rows, px = rows[live], px[live]
        ok = np.isfinite(px).all(axis=-1)  # (M, V)
        px = np.where(ok[..., None], px, np.nan)
        self._status[rows[~ok.all(axis=1)]] |= int(EstimateStatus.NAN_INPUT)
        slot = self._frames[rows] % self.config.window
        leaving = self._ring[rows, slot]  # (M, V, 2) frame that drops out of the window
        self._ring[rows, slot] = px
        self._frames[rows] += ok.any(axis=1)
        self._fold(rows, px if not self._mixture else leaving, mixture_fold=self._mixture)
        self._solve(rows)
        self._updates += 1
        if self.config.correct_correlation and (self._updates % self.config.correlation_interval == 1
                                                or len(self._rho) == 1):
            self._refresh_correlation()
        return self.estimates(ids[live])

    def _fold(self, rows: np.ndarray, px: np.ndarray, *, mixture_fold: bool) -> None:
        """Add frames (M, V, 2) to the quadratic form (mixture: with their current IRLS weight)."""
        ok = np.isfinite(px).all(axis=-1)
        if not ok.any():
            return
        x = np.where(ok[..., None], px, 0.0)
        if mixture_fold:
            flat, _, _ = project_views(self.cameras, self._points[rows], jacobian=False)
            w = np.stack([self.models[i].irls_precision(np.nan_to_num(flat[:, i] - x[:, i]))
                          for i in range(len(self.models))], axis=1)
        else:
            w = np.broadcast_to(self._precision, x.shape[:-1] + (2, 2))
        w = w * ok[..., None, None]
        wx = np.einsum('mvij,mvj->mvi', w, x)
        self._stats_A[rows] += w
        self._stats_b[rows] += wx
        self._stats_c[rows] += np.einsum('mvi,mvi->mv', x, wx)
        self._stats_n[rows] += ok

    def _window_stats(self, rows: np.ndarray) -> QuadraticStats:
        base = QuadraticStats(self._stats_A[rows].copy(), self._stats_b[rows].copy(), self._stats_c[rows].copy(),
                              self._stats_n[rows].copy())
        if not self._mixture:
            return base
        ring = self._ring[rows]  # (M, K, V, 2)
        flat, _, _ = project_views(self.cameras, self._points[rows], jacobian=False)
        resid = np.nan_to_num(flat[:, None] - ring)
        w = np.stack([self.models[i].irls_precision(resid[:, :, i]) for i in range(len(self.models))], axis=2)
        win = QuadraticStats.from_pixels(ring, w)
        return QuadraticStats(base.A + win.A, base.b + win.b, base.c + win.c, base.n + win.n)

    def _solve(self, rows: np.ndarray) -> None:
        fresh = ~np.isfinite(self._points[rows]).all(axis=1)
        seen = (self._stats_n[rows] > 0).sum(axis=1) if not self._mixture else \
            np.isfinite(self._ring[rows]).all(axis=-1).any(axis=1).sum(axis=1) + (self._stats_n[rows] > 0).sum(axis=1)
        if fresh.any():
            new = rows[fresh & (seen >= 2)]
            if len(new):
                start = initial_points(self.cameras, np.nanmean(self._ring[new], axis=1))
                self._points[new] = start
                sol = levenberg_marquardt(self.cameras, self._window_stats(new), start,
                                          max_iterations=self.config.initial_iterations)
                self._store(new, sol.points, sol.information, sol.visible, sol.converged)
        old = rows[~fresh]
        if len(old):
            sol = levenberg_marquardt(self.cameras, self._window_stats(old), self._points[old], max_iterations=1)
            self._store(old, sol.points, sol.information, sol.visible, np.ones(len(old), dtype=bool))
        self._status[rows[seen < 2]] |= int(EstimateStatus.TOO_FEW_VIEWS)

    def _store(self, rows: np.ndarray, points: np.ndarray, info: np.ndarray, visible: np.ndarray,
               converged: np.ndarray) -> None:
        self._points[rows] = points
        self._info[rows] = info
        keep = int(EstimateStatus.NAN_INPUT | EstimateStatus.LOST)
        flags = self._status[rows] & keep
        surface = max(cam.interface.offset for cam in self.cameras)
        flags |= np.where(~np.isfinite(points).all(axis=1) | (points[:, 2] <= surface),
                          int(EstimateStatus.BELOW_SURFACE), 0)
        flags |= np.where(~visible.all(axis=1), int(EstimateStatus.NOT_VISIBLE), 0)
        flags |= np.where(~converged, int(EstimateStatus.NOT_CONVERGED), 0)
        self._status[rows] = flags

    def _refresh_correlation(self) -> None:
        rows = np.array([r for r in self._rows.values() if not self._lost[r]], dtype=np.int64)
        rows = rows[np.isfinite(self._points[rows]).all(axis=1)] if len(rows) else rows
        if len(rows) < 1:
            return
        flat, _, _ = project_views(self.cameras, self._points[rows], jacobian=False)
        k = self.config.window
        # the ring in time order, oldest first
        order = (self._frames[rows, None] + np.arange(k)[None]) % k
        ring = np.take_along_axis(self._ring[rows], order[:, :, None, None], axis=1)
        white = np.einsum('vij,mkvj->mkvi', self._inv_chol, ring - flat[:, None])
        seq = white.transpose(0, 2, 1, 3).reshape(-1, k, 2)
        seq = np.where((np.abs(seq) < 5.0).all(axis=-1)[..., None], seq, np.nan)
        mean_len = float(np.clip(self._frames[rows].mean(), 2.0, None))
        self._rho, _ = pooled_autocorrelation(seq, max_lag=k - 1, variance=1.0, mean_length=mean_len)

    # ----------------------------------------------------------- results
    def estimates(self, track_ids: Sequence[int] | None = None) -> TrackBatch:
        """Current estimates of ``track_ids`` (all known tracks when None)."""
        ids = np.asarray(list(self._rows) if track_ids is None else list(track_ids), dtype=np.int64)
        rows = np.array([self._rows[int(t)] for t in ids], dtype=np.int64)
        info = self._info[rows]
        if self.config.correct_correlation:
            info = info / variance_inflation(self._rho, self._frames[rows])[:, None, None]
        with np.errstate(all='ignore'):
            det_ok = np.abs(np.linalg.det(info)) > 1e-300
            cov = np.where(det_ok[:, None, None], np.linalg.inv(np.where(det_ok[:, None, None], info, np.eye(3))),
                           np.nan)
            half = np.sqrt(self._threshold * np.maximum(np.einsum('mii->mi', cov), 0.0))
        status = self._status[rows].copy()
        status[self._frames[rows] == 0] |= int(EstimateStatus.NO_FRAMES)
        status[~det_ok] |= int(EstimateStatus.NOT_CONVERGED)
        pts = self._points[rows]
        return TrackBatch(ids, pts.copy(), pts - half, pts + half, cov, self._frames[rows].copy(), status)

    @property
    def autocorrelation(self) -> np.ndarray:
        """The pooled autocorrelation ``rho_0..`` currently used for the correction."""
        return self._rho.copy()

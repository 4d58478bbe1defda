"""Running ML estimates of world-fixed points seen by a moving rig (information form, relinearised).

On a static rig every frame of a landmark sees it through the same cameras, so ``x_flat(X)`` is one
function and S(X) (Alterman eq. 31, 40) is exactly summarised by per-view pixel moments
(:class:`~.track_accumulator.TrackAccumulator`). On a moving rig frame ``t`` has its own cameras
(the rig's pose, the water height: the surface tilts in each camera), ``x_flat_t(X)``, and no
finite pixel statistic summarises ``sum_t r_t^T W_t r_t``. The representation here:

* the last ``window`` frames are kept whole: pixels, the frame's camera poses and water height, and a
  linearisation ``x_flat_t(X) ~ f_t + J_t (X - x0_t)`` at a point ``x0_t`` near the estimate. Whenever
  the estimate has moved more than ``relinearize_distance_m`` (and 2 % of its range: the same error at
  any range, :meth:`WorldTrackAccumulator._stale_pairs`) from a frame's ``x0_t``, that frame is
  linearised again at the estimate, all such frames of all landmarks and views in one projection call
  (``geometry.posed_views.project_views_posed``). Young landmarks, whose estimate still moves by
  centimetres, are thus always solved on their exact likelihood;
* a frame leaving the window is folded into the information form ``H += J^T W J``,
  ``b += J^T W (x - f + J x0)`` (3x3 + 3 per landmark: memory bounded however long it lives), with its
  last linearisation (within ``relinearize_distance_m`` of the estimate) and, for the mixture, its
  last IRLS weight. The folded part's error is the curvature of ``x_flat`` over that distance
  (~300 px/m^2 at 1.5 m: < 0.15 px at 3 cm, and it fades as the estimate converges).

The estimate is the exact minimiser of the folded quadratic plus the window's linearised terms
(one 3x3 solve); ``H`` is its information, widened for correlated distortion exactly as on the
static rig (``TrackAccumulator._batch``). The current frame's cameras come with
:meth:`WorldTrackAccumulator.set_cameras`; predictions (``predicted_pixels``, ``prediction``) are
through them, each landmark projected once per frame.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .. import compiled
from ..column_table import Column
from ..compiled import quadratic_kernels
from ..geometry import RefractiveCamera
from ..geometry.posed_views import project_views_posed
from ..geometry.small_linalg import inv3
from .distortion_model import DistortionModel
from .distortion_shape import DistortionShape
from .gauss_newton import JACOBIAN_STEP_M, initial_points
from .track_accumulator import AccumulatorConfig, TrackAccumulator, TrackBatch
from .track_estimate import EstimateStatus

_FRESH_ITERATIONS = 6  # Gauss-Newton steps of a landmark's first solve (each relinearises its frames)
_CONVERGED_M = 1e-4
_JACOBIAN_FRAMES = 8  # frames a landmark's Jacobian through the current cameras is kept (_current_lin)
# a window frame is relinearised once the estimate has moved from where it was linearised farther than
# relinearize_distance_m, than this fraction of its range, and than this many of its own standard
# deviations along the move (_stale_pairs)
_RELINEARIZE_RANGE_FRACTION = 0.02
_RELINEARIZE_SIGMAS = 0.5

WORLD_COLUMNS = (
    # the cameras of each window frame: R_world_cam, t_world_cam, the water height
    Column('slot_R', ('window', 'views', 3, 3), np.float64, 0.0),
    Column('slot_t', ('window', 'views', 3), np.float64, 0.0),
    Column('slot_h', ('window', 'views'), np.float64, 0.0),
    # each window frame's linearisation at slot_x, and its terms J^T W J, J^T W z per view for the
    # core (P) and tail (T) precisions (z = x - f + J x0; the mixture weighs them by g and 1 - g)
    Column('slot_x', ('window', 3), np.float64, np.nan),
    Column('slot_f', ('window', 'views', 2), np.float64, 0.0),
    Column('slot_J', ('window', 'views', 2, 3), np.float64, 0.0),
    Column('slot_vis', ('window', 'views'), bool, False),
    Column('slot_HP', ('window', 'views', 3, 3), np.float64, 0.0),
    Column('slot_bP', ('window', 'views', 3), np.float64, 0.0),
    Column('slot_HT', ('window', 'views', 3, 3), np.float64, 0.0),
    Column('slot_bT', ('window', 'views', 3), np.float64, 0.0),
    # the frames folded out of the window: information and its right-hand side
    Column('fold_H', (3, 3), np.float64, 0.0),
    Column('fold_b', (3,), np.float64, 0.0),
    Column('lin_frame', (), np.int64, -1),  # the frame of the current-camera linearisation lin_*
)


class WorldTrackAccumulator(TrackAccumulator):
    """Online estimates of world-fixed points from frames with their own cameras (module docstring).

    Call :meth:`set_cameras` with each frame's world-frame cameras before its :meth:`update`."""

    EXTRA_COLUMNS = WORLD_COLUMNS

    def __init__(self, cameras: Sequence[RefractiveCamera], models: Sequence[DistortionModel],
                 config: AccumulatorConfig = AccumulatorConfig()) -> None:
        super().__init__(cameras, models, config)
        self._frame = 0
        self._poses = self._pose_arrays(self.cameras)

    @staticmethod
    def _pose_arrays(cameras: Sequence[RefractiveCamera]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.stack([c.R_rig_cam for c in cameras]), np.stack([c.t_rig_cam for c in cameras]),
                np.array([c.interface.offset for c in cameras]))

    def set_cameras(self, cameras: Sequence[RefractiveCamera]) -> None:
        """The cameras (world frame) of the frame about to be added: predictions are through them from now."""
        if len(cameras) != len(self.cameras):
            raise ValueError(f'set_cameras: {len(cameras)} cameras for {len(self.cameras)} views')
        self.cameras = list(cameras)
        self._poses = self._pose_arrays(self.cameras)
        self._frame += 1

    def set_models(self, models: Sequence[DistortionModel], shape: DistortionShape | None = None) -> None:
        """As :meth:`TrackAccumulator.set_models`; the window frames' terms ``J^T W J``, ``J^T W z`` are
        weighed again with the new ``W`` (their linearisations kept: no projection), each frame's view by
        ``shape``'s ratio at its own flat pixel (the rig moves: a landmark crosses the image)."""
        super().set_models(models, shape)
        st = self._state
        live = np.fromiter(self._rows.values(), dtype=np.int64, count=len(self._rows))
        rows, slots = np.nonzero(np.isfinite(st.ring[live]).all(axis=-1).any(axis=-1))
        if len(rows):
            self._slot_terms(live[rows], slots)

    # ------------------------------------------------------ linearisations
    def _current_lin(self, rows: np.ndarray) -> None:
        """Linearise ``x_flat`` through the current cameras at the estimates of ``rows`` not yet done this
        frame. The Jacobian is kept for up to ``_JACOBIAN_FRAMES`` frames while the point stays within
        ``relinearize_distance_m`` (a frame's motion changes it by well under 1 %, and it only scales the
        step from ``x0`` and the frame's information): most frames project values only, a quarter of
        the work of the differenced Jacobian."""
        st = self._state
        due = rows[(st.lin_frame[rows] != self._frame) & np.isfinite(st.points[rows]).all(axis=1)]
        if not len(due):
            return
        keep = (st.lin_frame[due] >= 0) & (st.lin_age[due] < _JACOBIAN_FRAMES) & (
            np.linalg.norm(st.points[due] - st.jac_x[due], axis=1) <= self.config.relinearize_distance_m)
        flat, jac, vis = self._project_current(st.points[due], ~keep)
        st.lin_x[due] = st.points[due]
        st.lin_f[due], st.lin_vis[due] = flat, vis
        st.lin_frame[due] = self._frame
        fresh = due[~keep]
        st.lin_J[fresh], st.jac_x[fresh], st.lin_age[fresh] = jac, st.points[fresh], 0
        st.lin_age[due[keep]] += 1

    def _project_current(self, points: np.ndarray, with_jacobian: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``x_flat`` (N, V, 2) and visibility (N, V) of ``points`` (N, 3) through the current cameras, and the
        Jacobian (K, V, 2, 3) of the K rows ``with_jacobian`` (N,) by forward differences (0 where a shifted
        point does not project): one call for all views and point sets (``project_views_posed``)."""
        pose = (lambda a: np.broadcast_to(a, (len(points),) + a.shape))
        proj = project_views_posed(self.cameras, points, *(pose(a) for a in self._poses),
                                   difference_step_m=JACOBIAN_STEP_M, jacobian_of=with_jacobian)
        assert proj.jacobian is not None
        return np.nan_to_num(proj.pixels), np.nan_to_num(proj.jacobian[with_jacobian]), proj.valid

    def _relinearize_slots(self, rows: np.ndarray, slots: np.ndarray) -> None:
        """Linearise window frames (``rows``, ``slots`` pairs) at their landmark's estimate, through the
        cameras of their own frame (one posed projection for all views), and refresh their terms."""
        if not len(rows):
            return
        st = self._state
        x = st.points[rows]
        proj = project_views_posed(self.cameras, x, st.slot_R[rows, slots], st.slot_t[rows, slots],
                                   st.slot_h[rows, slots], difference_step_m=JACOBIAN_STEP_M)
        assert proj.jacobian is not None
        st.slot_f[rows, slots] = np.nan_to_num(proj.pixels)
        st.slot_J[rows, slots] = np.nan_to_num(proj.jacobian)
        st.slot_vis[rows, slots] = proj.valid & np.isfinite(proj.jacobian).all(axis=(-2, -1))
        st.slot_x[rows, slots] = x
        self._slot_terms(rows, slots)

    def _slot_terms(self, rows: np.ndarray, slots: np.ndarray) -> None:
        """``J^T W J`` and ``J^T W z`` per view of window frames, for the core and tail precisions: by the
        compiled kernel (``compiled.quadratic_kernels.slot_terms``) where that runs, else
        :meth:`_slot_terms_numpy`."""
        if not compiled.enabled():
            self._slot_terms_numpy(rows, slots)
            return
        st = self._state
        if self._shape is None:
            root = np.ones((len(rows), len(self.cameras)))
        else:
            ok = np.isfinite(st.ring[rows, slots]).all(axis=-1) & st.slot_vis[rows, slots]
            root = np.sqrt(self._shape.scales(np.where(ok[..., None], st.slot_f[rows, slots], np.nan)))
        quadratic_kernels.slot_terms(rows, slots, st.ring, st.slot_vis, st.slot_J, st.slot_f, st.slot_x, root,
                                     self._precision, self._tail, st.slot_HP, st.slot_bP, st.slot_HT, st.slot_bT)

    def _slot_terms_numpy(self, rows: np.ndarray, slots: np.ndarray) -> None:
        """:meth:`_slot_terms` in numpy (the reference of its kernel)."""
        st = self._state
        px = st.ring[rows, slots]  # (n, V, 2)
        ok = np.isfinite(px).all(axis=-1) & st.slot_vis[rows, slots]
        jac = st.slot_J[rows, slots] * ok[..., None, None]
        z = np.where(ok[..., None], np.nan_to_num(px) - st.slot_f[rows, slots], 0.0) \
            + np.einsum('nvij,nj->nvi', jac, np.nan_to_num(st.slot_x[rows, slots]))
        if self._shape is not None:  # W / s (s the place's variance ratio): J and z over sqrt(s)
            root = np.sqrt(self._shape.scales(np.where(ok[..., None], st.slot_f[rows, slots], np.nan)))
            jac, z = jac / root[..., None, None], z / root[..., None]
        for prec, h_col, b_col in ((self._precision, 'slot_HP', 'slot_bP'), (self._tail, 'slot_HT', 'slot_bT')):
            # the 2x2 products written out: half the time of einsum or matmul on these small axes
            wj = prec[:, :, 0, None] * jac[:, :, None, 0] + prec[:, :, 1, None] * jac[:, :, None, 1]  # W J
            getattr(st, h_col)[rows, slots] = jac[:, :, 0, :, None] * wj[:, :, 0, None, :] \
                + jac[:, :, 1, :, None] * wj[:, :, 1, None, :]
            getattr(st, b_col)[rows, slots] = wj[:, :, 0] * z[:, :, 0, None] + wj[:, :, 1] * z[:, :, 1, None]

    def _stale_slots(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, slot) pairs of window frames linearised farther than ``relinearize_distance_m`` from the
        estimate (or never)."""
        r, k = np.nonzero(np.isfinite(self._state.ring[rows]).all(axis=-1).any(axis=-1))  # frames with a pixel
        return self._stale_pairs(rows[r], k)

    # ---------------------------------------------------------- the solve
    def _weights(self, rows: np.ndarray) -> np.ndarray:
        """Core weights ``g`` (M, K, V) of the window frames at the current estimates (1: Gaussian)."""
        if not self._mixture:
            return np.ones(self._state.ring[rows].shape[:3])
        st = self._state
        w = None if self._shape is None else 1.0 / self._shape.scales(
            np.where(st.slot_vis[rows][..., None], st.slot_f[rows], np.nan))
        return self._core_weights(np.zeros((len(rows), 1, len(self.cameras), 2)), -self._window_residuals(rows), w)

    def _window_residuals(self, rows: np.ndarray) -> np.ndarray:
        st = self._state
        d = np.nan_to_num(st.points[rows, None] - st.slot_x[rows])  # (M, K, 3)
        flat = st.slot_f[rows] + np.einsum('mkvij,mkj->mkvi', st.slot_J[rows], d)
        return np.where(st.slot_vis[rows][..., None], st.ring[rows] - flat, np.nan)

    def _normal_system(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Information (M, 3, 3) and right-hand side (M, 3): the folded frames' plus the window's terms,
        weighted ``g C + (1 - g) T`` per frame and view (the Gaussian: ``g = 1``)."""
        st = self._state
        h, b = st.fold_H[rows].copy(), st.fold_b[rows].copy()
        if not self._mixture:
            return h + st.slot_HP[rows].sum(axis=(1, 2)), b + st.slot_bP[rows].sum(axis=(1, 2))
        m = len(rows)
        g = self._weights(rows).reshape(m, 1, -1)  # (M, 1, K V): batched products, not broadcast sums
        terms = [getattr(st, name)[rows].reshape(m, g.shape[-1], -1) for name in ('slot_HP', 'slot_HT', 'slot_bP',
                                                                                  'slot_bT')]
        h += (g @ terms[0] + (1.0 - g) @ terms[1]).reshape(m, 3, 3)
        b += (g @ terms[2] + (1.0 - g) @ terms[3]).reshape(m, 3)
        return h, b

    def _step(self, rows: np.ndarray) -> np.ndarray:
        """The exact minimiser of the linearised S for ``rows``; returns how far each point moved (M,)."""
        st = self._state
        info, rhs = self._normal_system(rows)
        cov, det = inv3(info)
        ok = np.isfinite(cov).all(axis=(1, 2)) & (np.abs(det) > 1e-300)
        new = np.einsum('mij,mj->mi', np.where(ok[:, None, None], cov, 0.0), rhs)
        moved = np.where(ok, np.linalg.norm(np.nan_to_num(new - st.points[rows]), axis=1), 0.0)
        st.points[rows] = np.where(ok[:, None], new, st.points[rows])
        st.info[rows] = info
        st.cov[rows] = np.where(ok[:, None, None], cov, np.nan)
        return moved

    def _fold(self, rows: np.ndarray, slots: np.ndarray) -> None:
        """Fold the window frames ``slots`` of ``rows`` (leaving it) into the information form."""
        st = self._state
        has = np.isfinite(st.ring[rows, slots]).all(axis=-1).any(axis=-1)
        rows, slots = rows[has], slots[has]
        if not len(rows):
            return
        self._relinearize_slots(*self._stale_pairs(rows, slots))
        g = np.ones((len(rows), len(self.cameras)))
        if self._mixture:  # the leaving frame's own IRLS weight at the estimate
            d = np.nan_to_num(st.points[rows] - st.slot_x[rows, slots])
            flat = st.slot_f[rows, slots] + np.einsum('nvij,nj->nvi', st.slot_J[rows, slots], d)
            w = None if self._shape is None else 1.0 / self._shape.scales(flat)[:, None]
            g = self._core_weights(flat[:, None], st.ring[rows, slots][:, None], w)[:, 0]
        gg = g[..., None, None]
        st.fold_H[rows] += (gg * st.slot_HP[rows, slots] + (1 - gg) * st.slot_HT[rows, slots]).sum(axis=1)
        st.fold_b[rows] += (g[..., None] * st.slot_bP[rows, slots] + (1 - g[..., None]) * st.slot_bT[rows, slots]
                            ).sum(axis=1)
        st.ring[rows, slots] = np.nan
        st.slot_HP[rows, slots] = st.slot_HT[rows, slots] = 0.0
        st.slot_bP[rows, slots] = st.slot_bT[rows, slots] = 0.0

    def _stale_pairs(self, rows: np.ndarray, slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Those of the (row, slot) pairs linearised too far from the estimate (or never), where there is
        an estimate: farther than ``relinearize_distance_m``, than 2 % of the range
        (``_RELINEARIZE_RANGE_FRACTION``) and than half the estimate's standard deviation along the move
        (``_RELINEARIZE_SIGMAS``).

        A linearisation off by ``d`` at range ``r`` errs by the curvature of ``x_flat`` over the distance and its
        Jacobian by ``d / r`` (what the boxes are made of). The curvature falls as ``1 / r^2``, so both errors
        depend on ``d / r`` alone: ``_RELINEARIZE_RANGE_FRACTION`` (2 %) is the 3 cm of 1.5 m (~300 px/m^2
        there: 0.14 px, and 2 % of the frame's information) at any range. Within half a deviation both are far
        below what the box allows. A far point's estimate wanders by centimetres a frame long after it has
        converged (drift_far, 5 m: 2600 window frames of 276 landmarks were relinearised a frame at every 3 cm,
        25 % of the pipeline's time; 1660 with the deviations, 800 with the range too); a near one's box is
        millimetres, and the distance rules."""
        st = self._state
        keep = self._drifted(rows, st.slot_x[rows, slots]) & np.isfinite(st.points[rows]).all(axis=1)
        return rows[keep], slots[keep]

    def _drifted(self, rows: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """(M,) bool: the estimates of ``rows`` have moved from linearisation points ``x0`` (M, 3) (NaN:
        none) farther than ``relinearize_distance_m``, than ``_RELINEARIZE_RANGE_FRACTION`` of their range
        from the current cameras and than ``_RELINEARIZE_SIGMAS`` of their deviation along the move
        (:meth:`_stale_pairs`)."""
        st = self._state
        x = st.points[rows]
        d = x0 - x
        rng = np.linalg.norm(x - self._poses[1].mean(axis=0), axis=-1)
        far = ~(np.linalg.norm(d, axis=-1) <= np.maximum(self.config.relinearize_distance_m,
                                                          _RELINEARIZE_RANGE_FRACTION * rng))
        sel = np.flatnonzero(far)  # the deviations only of those the distance leaves (most are within it)
        info, ds = st.info[rows[sel]], np.nan_to_num(d[sel])
        known = np.trace(info, axis1=1, axis2=2) > 0  # a landmark's first solve has no information yet
        far[sel] = ~known | ~(((ds[:, :, None] * info).sum(axis=1) * ds).sum(axis=1) <= _RELINEARIZE_SIGMAS ** 2)
        return far

    # ------------------------------------------------------------- update
    def update(self, track_ids: Sequence[int], pixels: np.ndarray, starts: np.ndarray | None = None) -> TrackBatch:
        """Add one frame (M, V, 2), seen through the cameras of the last :meth:`set_cameras`, for landmarks
        ``track_ids`` (M,); their refreshed estimates (as :meth:`TrackAccumulator.update`)."""
        px = np.asarray(pixels, dtype=np.float64)
        ids = np.asarray(list(track_ids), dtype=np.int64)
        if px.shape != (len(ids), len(self.cameras), 2):
            raise ValueError(f'pixels must have shape ({len(ids)}, {len(self.cameras)}, 2), got {px.shape}')
        st = self._state
        rows = self._rows_of(ids, create=True)
        if starts is not None:
            seeds = np.asarray(starts, dtype=np.float64).reshape(len(ids), 3)
            fresh = ~np.isfinite(st.points[rows]).all(axis=1)
            st.seed[rows[fresh]] = seeds[fresh]
        live = ~st.lost[rows]
        rows, px = rows[live], px[live]
        ok = np.isfinite(px).all(axis=-1)
        px = np.where(ok[..., None], px, np.nan)
        st.status[rows[~ok.all(axis=1)]] |= int(EstimateStatus.NAN_INPUT)
        slots = st.frames[rows] % self.config.window
        self._fold(rows, slots)
        self._current_lin(rows)
        st.ring[rows, slots] = px
        st.slot_R[rows, slots], st.slot_t[rows, slots], st.slot_h[rows, slots] = self._poses
        known = np.isfinite(st.points[rows]).all(axis=1)
        st.slot_x[rows, slots] = np.where(known[:, None], st.lin_x[rows], np.nan)
        st.slot_f[rows, slots], st.slot_J[rows, slots] = st.lin_f[rows], st.lin_J[rows]
        st.slot_vis[rows, slots] = st.lin_vis[rows] & known[:, None]
        self._slot_terms(rows, slots)
        st.frames[rows] += ok.any(axis=1)
        self._solve(rows)
        self._updates += 1
        if self.config.correct_correlation and self._correlation_due():
            self._refresh_correlation()
        return self._batch(ids[live], rows, updated=True)

    def _solve(self, rows: np.ndarray) -> None:
        st = self._state
        fresh = ~np.isfinite(st.points[rows]).all(axis=1)
        seen = np.isfinite(st.ring[rows]).all(axis=-1).any(axis=1).sum(axis=1) + \
            (np.abs(st.fold_H[rows]).sum(axis=(1, 2)) > 0)
        new = rows[fresh & (seen >= 2)]
        if len(new):
            seeded = np.isfinite(st.seed[new]).all(axis=1)
            cold = new[~seeded]
            st.points[new[seeded]] = st.seed[new[seeded]]
            if len(cold):  # no seed: the closed-form start through this frame's cameras
                st.points[cold] = initial_points(self.cameras, np.nanmean(st.ring[cold], axis=1))
        old = rows[~fresh]
        # one Gauss-Newton step for every landmark, on frames relinearised where the estimate left them
        # (one projection call per view for all: its fixed cost dominates); new landmarks iterate on.
        # An old landmark's frames its step moved away from are relinearised at its next update.
        done = np.concatenate([old, new])
        moved = np.zeros(len(done))
        todo = np.ones(len(done), bool)
        for _ in range(_FRESH_ITERATIONS):
            sel = done[todo]
            if not len(sel):
                break
            self._relinearize_slots(*self._stale_slots(sel))
            moved[todo] = self._step(sel)
            todo &= (np.arange(len(done)) >= len(old)) & (moved >= _CONVERGED_M)
        if len(done):
            # the current cameras' linearisation follows a point that moved (predictions, boxes' shape)
            far = self._drifted(done, st.lin_x[done])
            st.lin_frame[done[far]] = -1
            self._current_lin(done[far])
            self._store(done, np.concatenate([np.ones(len(old), bool),
                                              moved[len(old):] < 10 * self.config.relinearize_distance_m]))
        st.status[rows[seen < 2]] |= int(EstimateStatus.TOO_FEW_VIEWS)

    # ------------------------------------------------------------ results
    def predicted_pixels(self, track_ids: Sequence[int]) -> np.ndarray:
        """``x_flat`` (M, V, 2) of the estimates through the current frame's cameras (NaN: unknown)."""
        self._current_lin(self._rows_of(np.asarray(list(track_ids), dtype=np.int64), create=False))
        return super().predicted_pixels(track_ids)

    def prediction(self, track_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`TrackAccumulator.prediction`, through the current frame's cameras."""
        self._current_lin(self._rows_of(np.asarray(list(track_ids), dtype=np.int64), create=False))
        return super().prediction(track_ids)

    def flat_jacobians(self, track_ids: Sequence[int]) -> np.ndarray:
        """The Jacobians ``d x_flat / dX`` (M, V, 2, 3) of :meth:`predicted_pixels` (at most
        ``_JACOBIAN_FRAMES`` frames old); NaN where a view does not see the point or there is no estimate."""
        rows = self._rows_of(np.asarray(list(track_ids), dtype=np.int64), create=False)
        self._current_lin(rows)
        st = self._state
        ok = st.lin_vis[rows] & (st.lin_frame[rows] == self._frame)[:, None]
        return np.where(ok[..., None, None], st.lin_J[rows], np.nan)

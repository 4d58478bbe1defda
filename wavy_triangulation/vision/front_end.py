"""The front end: multi-view pixel tracks from image frames (Alterman et al. 2017 §2.3, §7).

Each frame (one grey image per view):

1. every image is checked (``frame_check``); a frame with a bad view moves no
   track and births none; the problem is reported and all state is kept;
2. every live track is followed in every view by pyramidal LK with
   forward-backward checks (``lk_tracker``); one LK loses is searched for by its birth
   template, also under affine warps, around LK's start (``_rescue``, ``redetect.search``);
   then every track is measured: aligned to its birth
   template in every view (no drift) and, in every view after the first, matched
   afresh from the first view's patch (no frozen birth-match bias); the appearance
   check is against the birth template where the alignment left it;
3. *stereo consistency*: the track's current pixels must still fit the track's
   3D point. With ``X`` the ML point of the track's mean pixels so far (refreshed
   every ``refine_every`` frames), ``d2 = sum_v r_v^T ((1 + 1/n) Sigma_v)^-1 r_v``,
   ``r_v = x_v(t) - x_flat_v(X)``, is chi-square with 2V dof for a correct track;
   a track whose ``d2`` exceeds ``stereo_chi2``, or whose last two frames' ``d2`` sum
   exceeds ``stereo_chi2_two_frames`` (chi-square with 4V dof: a jump that one frame
   cannot prove, two usually can), has jumped to another point in some view and is
   aborted (a detected loss is far better than a silent one, paper Figs. 11-12);
4. new tracks are born from the stereo matcher (``stereo_matcher``, ORB features)
   in image cells not covered by live tracks, every ``spawn_every`` frames or when
   fewer than ``respawn_below`` x ``max_tracks`` are alive and matching still gives
   births (``respawn_yield``) every ``respawn_every`` frames, up to ``max_tracks``.

The views are tracked in parallel threads (OpenCV releases the GIL); the flat
projections of the tracks' points are cached between refreshes, so the stereo check
costs one small einsum per frame.

Track ids are stable and never reused. Cost per frame is bounded: LK on at most
``max_tracks`` points, one projection of the track points per view, and the
matcher at most once every ``spawn_every`` frames unless tracks are dying fast.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from ..column_table import Column, ColumnTable
from ..estimation.distortion_model import DistortionModel
from ..estimation.gauss_newton import JACOBIAN_STEP_M
from ..geometry import RefractiveCamera
from ..settings.table import default
from . import birth_worker
from .frame_check import FrameChecker, FrameCheckParams
from .lk_tracker import (AlignmentOperator, Reason, TrackerParams, align, extract_templates, ncc,
                         TrackResult, refine_to_templates, refresh_templates, sample_patches, track)
from .bounded_distortion import BoundedDistortionParams
from .feature_matching import FeatureParams
from .redetect import search, warped
from .template_map import image_map, mapped, template_view, usable
from .stereo_matcher import StereoMatcher, StereoMatcherParams, StereoMatches

STEREO = 100  # loss reason code beyond lk_tracker.Reason: the views no longer agree on one 3D point
CROSS_VIEW = 101  # ... the views' patches do not look alike over the track's frames: not one point
# LK's own failures, which a template search where the point must be may undo (FrontEnd._rescue)
RESCUED_REASONS = (int(Reason.LOST_FLOW), int(Reason.FB), int(Reason.APPEARANCE), int(Reason.STEP))
REASON_NAMES = {**{int(r): r.name.lower() for r in Reason}, STEREO: 'stereo', CROSS_VIEW: 'cross_view'}

# Per-track state, one row per live track in increasing id order (births append); sizes: 'views' V,
# 'patch' the tracker's patch side. A birth gives each column its row (or the fill below).
TRACK_COLUMNS = (
    Column('ids', (), np.int64, -1),
    Column('pixels', ('views', 2), np.float64, np.nan),       # current pixel in every view
    Column('templates', ('views', 'patch', 'patch'), np.float32, 0.0),  # appearance reference (lk_tracker)
    # the view the template was taken in (vision.template_map.template_view; NaN: not known, a static rig
    # never needs it) and the template shown through the rig's motion since then (what the alignment, the
    # appearance check and the rescue compare with) with the map it was shown through; a static rig's
    # ``shown`` is its template
    Column('template_view', ('views', 3, 3), np.float64, np.nan),
    Column('shown', ('views', 'patch', 'patch'), np.float32, 0.0),
    Column('shown_map', ('views', 2, 2), np.float64, np.nan),
    # the shown templates' lk_tracker.AlignmentOperator, computed when one is set ('area': patch^2)
    Column('align_std', ('views', 'area'), np.float32, 0.0),
    Column('align_steps', ('views', 2, 'area'), np.float32, 0.0),
    Column('align_ok', ('views',), bool, False),
    Column('patches', ('views', 'patch', 'patch'), np.float32, 0.0),    # patch at the pixel in the last image
    Column('sum', ('views', 2), np.float64, 0.0),             # sum of the pixels so far (for their mean)
    Column('count', (), np.int64, 1),                         # frames so far (1 at birth)
    Column('alike', (), np.float64, 1.0),                     # sum over the frames of the views' patch NCC
    Column('points', (3,), np.float64, np.nan),               # 3D point (birth ML point, then refined/fed)
    Column('d2', (), np.float64, 0.0),                        # last frame's stereo d2 (0 at birth)
    Column('flat', ('views', 2), np.float64, np.nan),         # flat pixels of the point in every view
    Column('moved', ('views', 2), np.float64, 0.0),           # how far the rig's motion moved them since (move)
)


@dataclass(frozen=True)
class FrontEndParams:
    """Track management (validated on construction)."""

    max_tracks: int = default('max_tracks')
    spawn_every: int = 20
    # below respawn_below x max_tracks alive, match every respawn_every frames while the last match gave at
    # least respawn_yield x max_tracks births: where tracks die within a few frames (strong distortion: sigma
    # ~25 px in the lab tank) only births keep points published (lab_tank, 300 frames: >= 199 published from
    # frame 30 on, against 59 with a match every 5th frame); where they live (pool, paper scenes) the share
    # stays above it, and a scene with few points to track (nothing more to birth) is not matched in vain
    respawn_below: float = 0.5
    respawn_every: int = 1
    respawn_yield: float = 0.02
    cell_px: int = 10               # an image cell with a live track gets no new one
    stereo_chi2: float = 18.5       # chi-square(4) at 0.999: false aborts on correct tracks ~1e-3 per frame
    # chi-square(8) at 0.999 on the sum of the last two frames' d2, as if independent; under the distortion's
    # lag-1 rho the sum is (1 + rho) chi2(4) + (1 - rho) chi2(4): at rho 0.59 it aborts ~4e-3 of correct tracks
    # a frame (its 0.999 quantile is 31.2). The exact threshold left the paper scene's median error no lower
    # (one run, 6.5 % higher: within the run-to-run spread), so this one stays
    stereo_chi2_two_frames: float = 26.1
    refine_every: int = 5
    # a static point's pixel is x_flat(A) plus a distortion of lag-1 correlation ``lag1``: LK starts at
    # x_flat + lag1 (x(t-1) - x_flat) (its expectation given the last frame) and a jump is measured from
    # there, allowed up to max(tracker.max_step_px, step_sigmas * sigma) (sigma: the view's larger axis)
    predict: bool = True
    lag1: float = default('distortion.lag1')  # the settings' distortion.lag1 (learn-distortion's AR(1) fit)
    step_sigmas: float = 5.0
    # refraction warps a patch non-rigidly, so a correct track's forward-backward error grows with the
    # distortion: the limit is max(tracker.fb_threshold_px, fb_sigmas * sigma)
    fb_sigmas: float = 0.6
    # every other view's pixel is measured each frame from the first view's patch (lk_tracker.align), not
    # only followed from its own birth match: a birth's stereo match is off the true correspondence by the
    # two views' different distortions of that frame (~1 px), a bias no number of frames averages out; a
    # fresh match every frame turns it into noise that does (cross_view_shift_px: the most it may move)
    cross_view: bool = True
    cross_view_shift_px: float = 3.0
    cross_view_window: int = 11     # px: small, the two views' patches are warped differently
    # a birth matched onto another point that looks alike (a repeated texture, a chance descriptor match)
    # passes the refractive gate wherever it lies along the epipolar band, for good; but the two views'
    # patches then look alike less than those of one point: a track whose mean NCC between the views'
    # patches, over its first cross_view_min_frames frames and on, is below cross_view_min_ncc is aborted.
    # (rough scene, sigma ~15 px: per-track mean 0.79 at the 5th percentile of correct tracks, median 0.29
    # for those whose right pixel is > 8 px off; a repeated texture, as in the lab tank, is not caught)
    cross_view_min_ncc: float = 0.6
    cross_view_min_frames: int = 3
    # LK from the last frame drifts (its errors add up, ~1 px per landmark on the sigma ~7 px scene): the
    # pixel is then aligned to the track's birth template (lk_tracker.refine_to_templates), at most this far
    anchor_shift_px: float = 3.0
    # a track LK loses in a view (lost flow, forward-backward, appearance, step) is searched for there
    # (vision.redetect.search) by its birth template and that template under affine warps this strong
    # (rescue_warp: refraction deforms a patch every frame), around LK's start x_flat + lag1 (x(t-1) - x_flat),
    # within rescue_sigmas x its innovation sigma, sigma sqrt(1 - lag1^2), each position's NCC less
    # rescue_prior x d2 / 2 (d2: its squared distance from the start in innovation sigmas: a wrong peak lies
    # farther out, median 2.1 sigma against 1.1 for the true one). Found (that score >= rescue_ncc and
    # rescue_margin above any other peak there, inside the window and a local maximum of the NCC) it goes on
    # to the alignment, appearance, cross-view and stereo checks of an LK result. On the rough scene
    # (sigma ~15 px) LK loses ~20 % of the tracks a frame, two thirds from a correct pixel; the search finds
    # a third of those (9 % of its peaks lay elsewhere, before the interior, alignment and stereo checks)
    rescue: bool = True
    rescue_sigmas: float = 3.0
    rescue_ncc: float = 0.7
    rescue_margin: float = 0.1
    rescue_warp: float = 0.3
    rescue_prior: float = 0.02
    # a moving rig turns a point's neighbourhood in the image (FrontEnd.move): its template is shown through
    # the local image map since it was taken, remapped once that map has changed by more than this (an entry
    # of A; 0.03: a 1.7 deg turn or a 3 % scale, 0.2 px at a 15 px patch's corner). 0: never shown turned
    template_map_step: float = 0.03
    # births matched in a background thread and adopted a few frames later (the live node: keeps the
    # matcher's ~100 ms off the frame that triggers it); off = every frame deterministic (replay)
    async_births: bool = False
    # where asynchronous births are matched: 'process' (a low-priority worker process, no GIL
    # shared with the frame loop: the live node) or 'thread'
    birth_worker: str = 'process'
    # the appearance reference is the birth template for good (no refresh) and must keep NCC >= 0.6 to it:
    # a refreshed template lets a track slide onto the texture next to its point, a few px a frame (on a
    # sigma ~8 px scene 4.4 % of tracks drifted > 1.5 % of the range; 1.2 % so); a lost point is found
    # again by re-detection at its prediction (pipeline)
    tracker: TrackerParams = field(default_factory=lambda: TrackerParams(win_size=11, max_level=4, template_refresh=0,
                                                                         min_template_ncc=0.6))
    # births: ORB (binary, 3.5x faster than SIFT here at the same >= 99 % precision after the gates;
    # AKAZE is not in this OpenCV build); keypoints of the first pyramid levels only (size <= 48 px). The
    # local consistency filter takes the distortion as correlated over 60 px (bounded_distortion): births
    # with their right pixel > 5 px off the truth fell from 9.3 to 6.1 % (lab tank, sigma ~26 px), 4.0 to 3.0
    # % (rough, ~15 px), 0.7 to 0.5 % (paper) for 1-4 % fewer births; measured spatial correlation of the
    # distortion at 40-80 px: 0.72-0.78 on those scenes, i.e. l_c ~100 px (60 leaves a margin: a smaller l_c
    # is a looser bound)
    matcher: StereoMatcherParams = field(default_factory=lambda: StereoMatcherParams(
        features=FeatureParams(detector='orb', max_size_px=48.0),
        consistency=BoundedDistortionParams(correlation_length_px=60.0)))
    frame_check: FrameCheckParams = field(default_factory=FrameCheckParams)

    def __post_init__(self) -> None:
        for name in ('max_tracks', 'spawn_every', 'respawn_every', 'cell_px', 'refine_every', 'cross_view_min_frames'):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f'FrontEndParams.{name} must be an integer >= 1, got {v!r}')
        if self.birth_worker not in ('process', 'thread'):
            raise ValueError(f"FrontEndParams.birth_worker must be 'process' or 'thread', got {self.birth_worker!r}")
        for name in ('respawn_below', 'respawn_yield'):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f'FrontEndParams.{name} must be in [0, 1], got {getattr(self, name)!r}')
        if not 0.0 <= self.lag1 < 1.0:
            raise ValueError(f'FrontEndParams.lag1 must be in [0, 1), got {self.lag1!r}')
        for name, lo, hi in (('rescue_ncc', -1.0, 1.0), ('rescue_margin', 0.0, 2.0), ('rescue_warp', 0.0, 0.99),
                             ('rescue_prior', 0.0, 1.0), ('template_map_step', 0.0, 1.0)):
            if not lo <= getattr(self, name) <= hi:
                raise ValueError(f'FrontEndParams.{name} must be in [{lo}, {hi}], got {getattr(self, name)!r}')
        for name in ('stereo_chi2', 'stereo_chi2_two_frames', 'step_sigmas', 'fb_sigmas', 'rescue_sigmas'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f'FrontEndParams.{name} must be positive, got {v!r}')


@dataclass
class FrontEndFrame:
    """What one frame did: live ``ids`` (N,) with ``pixels`` (N, V, 2) after it, the ids
    ``born`` and ``lost`` (with ``lost_reasons`` names), ``problems`` (one line each) and
    ``timings_ms`` (check, tracking, stereo, matching); ``measured`` is False when the frame
    was rejected (a bad view): nothing moved, ``pixels`` are the previous frame's. ``templates``
    (N, V, s, s): the live tracks' appearance templates; ``lost_templates`` (L, V, s, s) those of
    the ``lost`` tracks (what a re-detection of their point is compared with) and
    ``lost_template_views`` (L, V, 3, 3) the views they were taken in (``vision.template_map``; NaN: not
    known)."""

    index: int
    ids: np.ndarray
    pixels: np.ndarray
    born: np.ndarray
    lost: np.ndarray
    lost_reasons: list[str]
    problems: list[str]
    timings_ms: dict[str, float]
    measured: bool = True
    templates: np.ndarray | None = None
    lost_templates: np.ndarray | None = None
    lost_template_views: np.ndarray | None = None
    rescued: int = 0  # tracks LK lost this frame that the template search where they must be found (rescue)


class FrontEnd:
    """Stateful per-rig front end; feed it frames in time order with :meth:`process`."""

    def __init__(self, cameras: Sequence[RefractiveCamera], models: Sequence[DistortionModel],
                 params: FrontEndParams = FrontEndParams(), matcher: StereoMatcher | None = None,
                 first_id: int = 0) -> None:
        if len(cameras) < 2 or len(models) != len(cameras):
            raise ValueError(f'the front end needs >= 2 cameras and one distortion model each, '
                             f'got {len(cameras)} and {len(models)}')
        self.cameras, self.models, self.params = list(cameras), list(models), params
        self.matcher = matcher if matcher is not None else \
            StereoMatcher(cameras, np.stack([m.covariance for m in models[:2]]), params.matcher)
        self._weigh(models)
        self._lost_templates: tuple[np.ndarray, np.ndarray] | None = None  # (templates, their views)
        self._rescued = 0  # tracks of the last frame LK lost and the template search found (_rescue)
        self._checker = FrameChecker(len(cameras), params.frame_check)
        self._next_id = int(first_id)  # a rebuilt front end continues the ids: they are never reused
        self._sizes = [(c.lens.width, c.lens.height) for c in cameras]
        # OpenCV's LK releases the GIL: one thread per view is 20 % faster on 2 cores than its own
        # parallel loop over points (bench/frontend_speed.py); results do not depend on it
        self._pool = ThreadPoolExecutor(max_workers=len(cameras), thread_name_prefix='lk')
        self._tracks = ColumnTable(TRACK_COLUMNS, sizes={'views': len(cameras), 'patch': params.tracker.patch_size,
                                                         'area': params.tracker.patch_size ** 2})
        self._birth_executor: ThreadPoolExecutor | None = None
        self._births: tuple = None  # type: ignore[assignment]  # (future, images it was matched on)
        if params.async_births and params.birth_worker == 'process':
            birth_worker.warm_up()
        self.reset()

    def _weigh(self, models: Sequence[DistortionModel]) -> None:
        self.models = list(models)
        self._precision = np.stack([np.linalg.inv(m.covariance) for m in models])  # (V, 2, 2)
        self._sigma_max = np.array([np.sqrt(np.linalg.eigvalsh(m.covariance).max()) for m in models])

    def set_distortion(self, models: Sequence[DistortionModel], lag1: float) -> None:
        """The distortion statistics changed (``estimation.online_distortion``): the gates (stereo check,
        step and forward-backward limits, rescue window, the births' refractive gate) and the prediction's
        lag-1 use ``models`` and ``lag1`` from the next frame on. The view's, not its places' (the shape over
        the image, ``estimation.distortion_shape``): the stereo check at each place's variance raised the
        paper scene's median error by ~4 % (its central tracks, the most, lived shorter)."""
        if len(models) != len(self.cameras):
            raise ValueError(f'set_distortion: {len(models)} models for {len(self.cameras)} views')
        if not 0.0 <= lag1 < 1.0:
            raise ValueError(f'set_distortion: lag1 must be in [0, 1), got {lag1!r}')
        self._weigh(models)
        self.params = replace(self.params, lag1=float(lag1))
        self.matcher.gate = replace(self.matcher.gate, covariances=np.stack([m.covariance for m in models[:2]]))

    @property
    def ids(self) -> np.ndarray:
        """The live tracks' ids (N,), increasing."""
        return self._tracks.ids

    @property
    def pixels(self) -> np.ndarray:
        """The live tracks' current pixels (N, V, 2), in the order of ``ids`` (the stored array)."""
        return self._tracks.pixels

    @property
    def points(self) -> np.ndarray:
        """The live tracks' current 3D points (N, 3), in the order of ``ids`` (birth ML point, then refreshed)."""
        return self._tracks.points.copy()

    @property
    def flat(self) -> np.ndarray:
        """The live tracks' landmarks' flat pixels (N, V, 2) as last fed (NaN: none yet), in the order of ``ids``."""
        return self._tracks.flat

    @property
    def pool(self) -> ThreadPoolExecutor:
        """The front end's view threads (idle between frames' tracking: a caller may lend them work)."""
        return self._pool

    @property
    def templates(self) -> np.ndarray:
        """The live tracks' appearance templates (N, V, s, s), in the order of ``ids``."""
        return self._tracks.templates

    @property
    def template_views(self) -> np.ndarray:
        """The views (N, V, 3, 3) the live tracks' templates were taken in (``vision.template_map``; NaN: not
        known), in the order of ``ids``."""
        return self._tracks.template_view

    @property
    def next_id(self) -> int:
        """The id the next new track will get."""
        return self._next_id

    def close(self) -> None:
        """Stop the tracking threads (also on leaving a ``with`` block); the state stays readable."""
        self._pool.shutdown(wait=True)
        if self._birth_executor is not None:
            self._birth_executor.shutdown(wait=True)

    def __enter__(self) -> 'FrontEnd':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget every track and image (ids keep counting up)."""
        self._tracks.reset()
        self._previous: list[np.ndarray] | None = None
        self._estimates_fed = False  # set_estimates() supplies the points: no refinement of our own
        self._ahead: tuple | None = None  # (images, LK futures) from begin_tracking
        self._since_spawn = self.params.spawn_every
        self._last_yield = self.params.max_tracks  # births of the last match (before any: as if plenty)
        self._births = None  # a match still running belongs to the old tracks' frames: dropped
        self._index = -1
        self._checker.reset()

    # ------------------------------------------------------------------ per frame
    def process(self, images: Sequence[np.ndarray | None]) -> FrontEndFrame:
        """Advance every track by one frame and birth new ones (module docstring)."""
        out = self.follow(images)
        return self.births(images, out) if out.measured else out

    def follow(self, images: Sequence[np.ndarray | None]) -> FrontEndFrame:
        """The first half of :meth:`process`: check the images and follow every track into them (no
        births yet: a caller may add tracks of its own, :meth:`add_tracks`, before :meth:`births`)."""
        self._index += 1
        t0 = time.perf_counter()
        n_views = len(self.cameras)
        empty = np.zeros(0, np.int64)
        if len(images) != n_views:
            return self._report(empty, empty, [], [f'got {len(images)} images for {n_views} cameras'], {},
                                measured=False)
        problems = []
        for v, img in enumerate(images):
            why = self._checker.check(v, img, self._sizes[v])
            if why is not None:
                problems.append(f'camera {v}: {why}')
        timings = {'check': 1e3 * (time.perf_counter() - t0)}
        if problems:
            return self._report(empty, empty, [], problems, timings, measured=False)
        lost, reasons = self._track(images, timings)
        out = self._report(empty, lost, reasons, problems, timings)
        out.rescued = self._rescued
        return out

    def births(self, images: Sequence[np.ndarray], tracked: FrontEndFrame) -> FrontEndFrame:
        """The second half of :meth:`process`: birth new tracks in the cells no live track covers, after
        :meth:`follow` gave ``tracked`` for these ``images``; the frame with them."""
        timings = dict(tracked.timings_ms)
        born = self._spawn(images, timings)
        self._previous = list(images)
        out = self._report(born, tracked.lost, tracked.lost_reasons, tracked.problems, timings)
        out.lost_templates, out.lost_template_views = tracked.lost_templates, tracked.lost_template_views
        return out

    def _track(self, images: Sequence[np.ndarray], timings: dict[str, float]) -> tuple[np.ndarray, list[str]]:
        t0 = time.perf_counter()
        n = len(self.ids)
        self._rescued = 0
        if n == 0 or self._previous is None:
            timings['tracking'] = 0.0
            return np.zeros(0, np.int64), []
        reason = np.zeros(n, np.int64)
        new = np.empty_like(self.pixels)
        ahead, self._ahead = self._ahead, None
        if ahead is not None and len(ahead[0]) == len(images) and all(a is b for a, b in zip(ahead[0], images)):
            done = [f.result() for f in ahead[1]]  # begun by begin_tracking(images)
        else:
            done = list(self._pool.map(lambda job: _track_and_align(*job), self._track_jobs(images)))
        results, aligned = [d[0] for d in done], [d[1] for d in done]
        tr = self._tracks
        patches = np.empty_like(tr.patches)
        view_ok = np.ones((n, len(images)), bool)
        for v, res in enumerate(results):
            new[:, v] = res.points
            patches[:, v] = res.patches if res.patches is not None else 0.0
            view_ok[:, v] = res.ok
            reason = np.where((reason == 0) & ~res.ok, res.reason.astype(np.int64), reason)
        back = self._rescue(images, new, patches, view_ok, np.isin(reason, RESCUED_REASONS)) \
            if self.params.rescue else np.zeros(n, bool)
        reason[back] = 0
        self._rescued = int(back.sum())
        # the appearance against the birth template, where the alignment to it left the track (rescued ones too)
        low = self._anchor(images, new, reason == 0, aligned) < self.params.tracker.min_template_ncc
        if self.params.cross_view:
            self._cross_view(images, new, reason == 0)
        reason[low] = int(Reason.APPEARANCE)
        alike = self._alike(images, new, reason == 0)
        mean_alike = (self._tracks.alike + alike) / (self._tracks.count + 1)
        unlike = (reason == 0) & (self._tracks.count + 1 >= self.params.cross_view_min_frames) \
            & (mean_alike < self.params.cross_view_min_ncc)
        reason[unlike] = CROSS_VIEW
        self._tracks.alike += alike
        timings['tracking'] = 1e3 * (time.perf_counter() - t0)
        t0 = time.perf_counter()
        ok = reason == 0
        d2 = self._stereo_d2(new)
        bad = ok & ~((d2 <= self.params.stereo_chi2) & (d2 + tr.d2 <= self.params.stereo_chi2_two_frames))
        tr.d2 = d2
        reason[bad] = STEREO
        ok &= ~bad
        lost = tr.ids[~ok]
        self._lost_templates = tr.templates[~ok].copy(), tr.template_view[~ok].copy()
        names = [REASON_NAMES.get(int(r), str(int(r))) for r in reason[~ok]]
        tr.pixels = np.where(ok[:, None, None], new, tr.pixels)
        tr.patches = patches  # the kept tracks' patches at their new pixels
        tr.keep(ok)
        tr.sum += tr.pixels
        tr.count += 1
        tr.moved[:] = 0.0  # the pixels are of the new frame now
        every = self.params.tracker.template_refresh
        for v, img in enumerate(images):
            tr.templates[:, v] = refresh_templates(tr.templates[:, v], img, tr.pixels[:, v], tr.count - 1, every)
        if every > 0:  # a refreshed template is seen as it is now
            tr.shown[:], tr.template_view[:], tr.shown_map[:] = tr.templates, np.nan, np.nan
            self._set_aligners(np.arange(len(tr)))
        if not self._estimates_fed and self._index % self.params.refine_every == 0:
            self._refine(np.arange(len(tr)))
        timings['stereo'] = 1e3 * (time.perf_counter() - t0)
        return lost, names

    def _rescue(self, images: Sequence[np.ndarray], new: np.ndarray, patches: np.ndarray, view_ok: np.ndarray,
                rows: np.ndarray) -> np.ndarray:
        """Search the ``rows`` (N,) LK failed on by their birth templates where LK started (FrontEndParams:
        rescue), in the views it failed in (``view_ok`` (N, V)): a view is searched only while every view
        before it was found. Found pixels go into ``new`` (N, V, 2), their patches into ``patches`` (N, V, s,
        s). Returns (N,) bool: the rows found in every view LK failed in."""
        idx = np.flatnonzero(rows & (~view_ok & self._tracks.align_ok).any(axis=1))
        found = np.zeros(len(new), bool)
        if not len(idx):
            return found
        tr, p = self._tracks, self.params
        guess = self._prediction()[idx]
        good = np.ones(len(idx), bool)
        for v, img in enumerate(images):
            todo = np.flatnonzero(good & ~view_ok[idx, v])
            if not len(todo):
                continue
            radius = np.full(len(todo), p.rescue_sigmas * self._sigma_max[v] * np.sqrt(1.0 - p.lag1 ** 2))
            tpl = tr.shown[idx[todo], v]
            if p.rescue_warp > 0:
                tpl = np.concatenate([tpl[:, None], warped(tpl, p.rescue_warp)], axis=1)
            px, score, runner = search(img, guess[todo, v], tpl, radius, prior_sigma=radius / p.rescue_sigmas,
                                       prior_weight=p.rescue_prior, interior=True, pool=self._pool)
            hit = np.isfinite(px).all(axis=1) & (score >= p.rescue_ncc) & (score - runner >= p.rescue_margin)
            good[todo[~hit]] = False
            rows_v = idx[todo[hit]]
            new[rows_v, v] = px[hit]
            patches[rows_v, v] = sample_patches(img, px[hit], p.tracker.patch_size)
        found[idx[good]] = True
        return found

    def _anchor(self, images: Sequence[np.ndarray], pixels: np.ndarray, rows: np.ndarray,
                aligned: Sequence['_Aligned | None'] = ()) -> np.ndarray:
        """Align ``pixels`` (N, V, 2) (in place) at ``rows`` (N,) to the tracks' birth templates, every view;
        per track (N,) the lowest NCC over the views with its template there (1 outside ``rows``).

        ``aligned``, per view (optional): that alignment already made in the view's thread from the pixels LK
        gave (``_track_and_align``); it is used for the rows whose pixel is still that one (each row's
        alignment is its own), the others (rescued) are aligned here."""
        similarity = np.ones(len(pixels), np.float32)
        idx = np.flatnonzero(rows)
        if not len(idx):
            return similarity
        tr, p = self._tracks, self.params

        def one(v: int) -> np.ndarray:
            pts, ok = pixels[idx, v].copy(), np.zeros(len(idx), bool)
            sim = np.ones(len(idx), np.float32)
            if p.anchor_shift_px > 0:
                pre = aligned[v] if v < len(aligned) else None
                todo = np.ones(len(idx), bool)
                if pre is not None:
                    same = np.all(pre.start[idx] == pts, axis=1)
                    pts[same], ok[same], sim[same] = pre.points[idx[same]], pre.ok[idx[same]], pre.ncc[idx[same]]
                    todo = ~same
                if todo.any():
                    rest = idx[todo]
                    op = AlignmentOperator(tr.align_std[rest, v], tr.align_steps[rest, v], tr.align_ok[rest, v])
                    pts[todo], ok[todo], sim[todo] = refine_to_templates(
                        images[v], pixels[rest, v], op, max_shift_px=p.anchor_shift_px)
                pixels[idx[ok], v] = pts[ok]
            if not ok.all():  # not aligned: the NCC where LK left it
                sim[~ok] = ncc(sample_patches(images[v], pixels[idx[~ok], v], p.tracker.patch_size),
                               tr.shown[idx[~ok], v])
            return sim

        similarity[idx] = np.min([one(v) for v in range(len(images))], axis=0)
        return similarity

    def _set_aligners(self, rows: np.ndarray, views: Sequence[int] | None = None) -> None:
        tr = self._tracks
        for v in range(len(self.cameras)) if views is None else views:
            op = AlignmentOperator.of(tr.shown[rows, v])
            tr.align_std[rows, v], tr.align_steps[rows, v], tr.align_ok[rows, v] = \
                op.standardised, op.steps, op.textured

    def _alike(self, images: Sequence[np.ndarray], pixels: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Per track (N,), the lowest NCC of the first view's patch at ``pixels`` (N, V, 2) with every other
        view's (0 outside ``rows``)."""
        out = np.zeros(len(pixels))
        idx = np.flatnonzero(rows)
        if len(idx):
            size = self.params.tracker.patch_size
            first = sample_patches(images[0], pixels[idx, 0], size)
            out[idx] = np.min([ncc(first, sample_patches(images[v], pixels[idx, v], size))
                               for v in range(1, len(images))], axis=0)
        return out

    def _cross_view(self, images: Sequence[np.ndarray], pixels: np.ndarray, rows: np.ndarray) -> None:
        """Re-measure views 1.. of ``pixels`` (N, V, 2) (in place) at the ``rows`` (N,) tracked in every view:
        the first view's patch aligned into each (``lk_tracker.align``, from the tracked pixel)."""
        idx = np.flatnonzero(rows)
        if not len(idx):
            return
        p = self.params
        jobs = [(images[0], images[v], pixels[idx, 0], pixels[idx, v], p.tracker) for v in range(1, len(images))]
        for v, (pts, ok) in enumerate(self._pool.map(lambda job: align(*job, max_shift_px=p.cross_view_shift_px,
                                                                       win_size=p.cross_view_window),
                                                     jobs), start=1):
            pixels[idx[ok], v] = pts[ok]

    def _prediction(self) -> np.ndarray:
        """E[x(t) | x(t-1)] (N, V, 2) for the live tracks: a static point under AR(1) distortion about x_flat,
        ``x_flat + lag1 (x(t-1) - x_flat)``; the last pixel where there is no estimate yet."""
        tr = self._tracks
        # a moving rig: the last pixel's distortion is measured from where the point was (flat - moved)
        return np.where(np.isfinite(tr.flat), tr.flat + self.params.lag1 * (tr.pixels - tr.flat + tr.moved),
                        tr.pixels + tr.moved)

    def _track_jobs(self, images: Sequence[np.ndarray]) -> list[tuple]:
        tr, p = self._tracks, self.params
        jobs = []
        prediction = self._prediction() if p.predict else None
        for v, img in enumerate(images):
            guess, limit = None, None
            fb = max(p.tracker.fb_threshold_px, p.fb_sigmas * self._sigma_max[v])
            if prediction is not None:
                guess = prediction[:, v]
                limit = max(p.tracker.max_step_px, p.step_sigmas * self._sigma_max[v])
            # (no template check in LK: it is made after the alignment, _anchor)
            op = AlignmentOperator(tr.align_std[:, v].copy(), tr.align_steps[:, v].copy(), tr.align_ok[:, v].copy()) \
                if p.anchor_shift_px > 0 else None
            jobs.append(((self._previous[v], img, tr.pixels[:, v], p.tracker, None, tr.patches[:, v],
                          guess, limit, fb), op, p.anchor_shift_px))
        return jobs

    def begin_tracking(self, images: Sequence[np.ndarray]) -> None:
        """Start following the live tracks into the next frame's ``images`` now, in the view threads.

        LK needs only the previous images and the tracks' pixels, both final once a frame has been
        processed, so a caller holding the next frame (a bag replay) can run it while it does other
        work (the estimator); the next :meth:`process` with these same image objects then uses the
        result, which is identical to tracking them there. Anything else (other images, a reset)
        discards it."""
        self._ahead = None
        if self._previous is None or not len(self.ids) or len(images) != len(self.cameras):
            return
        if any(not isinstance(im, np.ndarray) for im in images):
            return
        futures = [self._pool.submit(_track_and_align, *job) for job in self._track_jobs(images)]
        self._ahead = (list(images), futures)

    def move(self, cameras: Sequence[RefractiveCamera], flat: np.ndarray, jacobians: np.ndarray | None = None
             ) -> None:
        """The rig moved: the next frame is seen through ``cameras`` (world frame, the same lenses), in
        which the live tracks' points project to ``flat`` (N, V, 2) in the order of ``ids`` (NaN: not
        known). The prediction of the next pixel follows the motion, ``x_flat' + lag1 (x - x_flat)``;
        births, the stereo check and the track checks use the new cameras. ``jacobians`` (N, V, 2, 3),
        optional: those flat projections' Jacobians (NaN: not known); a track's template is then shown as
        these cameras see its point (``vision.template_map``: the rig's turn turns it in the image). Call
        before the frame's :meth:`follow` (and before a :meth:`begin_tracking` of it)."""
        flat = np.asarray(flat, dtype=np.float64)
        if len(cameras) != len(self.cameras) or flat.shape != self._tracks.pixels.shape:
            raise ValueError(f'move: {len(cameras)} cameras and flat pixels {flat.shape} for {len(self.cameras)} '
                             f'views and {self._tracks.pixels.shape[0]} tracks')
        self.cameras = list(cameras)
        self.matcher.cameras = tuple(cameras[:2])
        self._ahead = None  # a look-ahead tracked without the motion
        tr = self._tracks
        ok = np.isfinite(flat).all(axis=(1, 2))
        had = ok & np.isfinite(tr.flat).all(axis=(1, 2))
        tr.moved[had] += flat[had] - tr.flat[had]
        tr.flat[ok] = flat[ok]
        if jacobians is not None:
            self._show_templates(np.asarray(jacobians, dtype=np.float64).reshape(flat.shape[:2] + (2, 3)))

    def _show_templates(self, jacobians: np.ndarray) -> None:
        """Show the templates through the local image map ``A = |X - c| J G`` (``vision.template_map``) of
        the tracks' points (their estimates), from the view each was taken in to the cameras of ``jacobians``
        (N, V, 2, 3): remapped from the template itself (no resampling piles up) once ``A`` is more than
        ``template_map_step`` off the map shown. A template of unknown view (a birth) is taken to be of these
        cameras."""
        tr, step = self._tracks, self.params.template_map_step
        centres = np.stack([cam.t_rig_cam for cam in self.cameras])  # (V, 3), world
        points = np.broadcast_to(tr.points[:, None], jacobians.shape[:2] + (3,))
        now = usable(jacobians) & np.isfinite(points).all(axis=-1)
        fresh = now & ~np.isfinite(tr.template_view).all(axis=(-2, -1))
        if fresh.any():
            tr.template_view[fresh] = template_view(jacobians[fresh], points[fresh],
                                                    np.broadcast_to(centres, points.shape)[fresh])
            tr.shown_map[fresh] = np.eye(2)
        if step <= 0:
            return
        a = image_map(jacobians, points, tr.template_view)
        shown = np.where(np.isfinite(tr.shown_map), tr.shown_map, np.eye(2))
        due = now & ~fresh & np.isfinite(a).all(axis=(-2, -1)) & (np.abs(a - shown).max(axis=(-2, -1)) > step)
        for v in range(len(self.cameras)):
            rows = np.flatnonzero(due[:, v])
            if len(rows):
                tr.shown[rows, v] = mapped(tr.templates[rows, v], a[rows, v])
                tr.shown_map[rows, v] = a[rows, v]
                self._set_aligners(rows, [v])

    def set_estimates(self, ids: np.ndarray, points: np.ndarray, flat: np.ndarray) -> None:
        """Take tracks' 3D ``points`` (M, 3) and their flat pixels (M, V, 2) from an estimator.

        The pipeline feeds the track accumulator's ML points (all frames, long-tail model) and
        their ``x_flat`` from its linearisation back after every frame: the stereo check then
        uses them and the front end stops refining points itself (it would repeat projections the
        accumulator has made). Rows with a non-finite point or flat pixels, and unknown ids,
        keep their own."""
        ids = np.asarray(ids, dtype=np.int64)
        self._estimates_fed = True
        if not len(ids) or not len(self.ids):
            return
        # matched by sorting, not assuming the table's order: any order of ids is correct
        order = np.argsort(self.ids, kind='stable')
        pos = order[np.minimum(np.searchsorted(self.ids[order], ids), len(order) - 1)]
        ok = (self.ids[pos] == ids) & np.isfinite(points).all(axis=1) & np.isfinite(flat).all(axis=(1, 2))
        self._tracks.points[pos[ok]] = points[ok]
        self._tracks.flat[pos[ok]] = flat[ok]

    def _stereo_d2(self, pixels: np.ndarray) -> np.ndarray:
        """Mahalanobis distance (N,) of ``pixels`` (N, V, 2) to the tracks' points' flat projections.

        The flat projections are cached (column ``flat``): the points only move when refined."""
        inflate = 1.0 / (1.0 + 1.0 / np.maximum(self._tracks.count, 1))
        r = pixels - self._tracks.flat  # (N, V, 2)
        d2 = np.einsum('nvi,vij,nvj->n', r, self._precision, r) * inflate
        return np.where(np.isfinite(d2), d2, np.inf)

    def _project(self, points: np.ndarray) -> np.ndarray:
        """Flat pixels (N, V, 2) of ``points`` (N, 3) in every view; NaN where not visible."""
        out = np.full((len(points), len(self.cameras), 2), np.nan)
        for v, cam in enumerate(self.cameras):
            proj = cam.project(points)
            out[:, v] = np.where(proj.valid[:, None], proj.pixels, np.nan)
        return out

    def _refine(self, rows: np.ndarray) -> None:
        """One Gauss-Newton step of the tracks' points towards the ML point of their mean pixels.

        ``H = sum_v J_v^T P_v J_v``, ``dX = H^-1 sum_v J_v^T P_v (mean_v - x_flat_v(X))``
        (Alterman eq. 31 with the frames collapsed into their mean), vectorised over tracks. One
        step per refresh is enough: the mean moves little between refreshes, so the point keeps
        up; the cached flat pixels move by the same linearisation, ``J dX``.
        """
        if rows.size == 0:
            return
        tr = self._tracks
        mean = tr.sum[rows] / tr.count[rows, None, None]  # (T, V, 2)
        x = tr.points[rows]
        h = np.zeros((len(rows), 3, 3))
        g = np.zeros((len(rows), 3))
        flat, jac = [], []
        for v, cam in enumerate(self.cameras):
            proj = cam.project(x, jacobian=True, difference_step_m=JACOBIAN_STEP_M)
            r = mean[:, v] - proj.pixels
            ok = proj.valid & np.isfinite(r).all(axis=1)
            j = np.where(ok[:, None, None], proj.jacobian, 0.0)
            pj = np.einsum('ij,tjk->tik', self._precision[v], j)
            h += np.einsum('tji,tjk->tik', j, pj)
            g += np.einsum('tji,tj->ti', pj, np.where(ok[:, None], r, 0.0))
            flat.append(np.where(proj.valid[:, None], proj.pixels, np.nan))
            jac.append(j)
        good = np.linalg.det(h) > 1e-12
        step = np.zeros_like(x)
        step[good] = np.linalg.solve(h[good], g[good][..., None])[..., 0]
        moved = np.isfinite(x + step).all(axis=1)
        tr.points[rows[moved]] = (x + step)[moved]
        tr.flat[rows] = np.stack([f + np.einsum('tij,tj->ti', j, np.where(moved[:, None], step, 0.0))
                                  for f, j in zip(flat, jac)], axis=1)

    def _spawn(self, images: Sequence[np.ndarray], timings: dict[str, float]) -> np.ndarray:
        p = self.params
        self._since_spawn += 1
        t0 = time.perf_counter()
        born = np.zeros(0, np.int64)
        if self._births is not None and self._births[0].done():  # asynchronous births have come back
            future, then = self._births
            self._births = None
            born = self._adopt(future.result(), then, images)
            self._last_yield = len(born)
        free = p.max_tracks - len(self.ids)
        due = self._since_spawn >= p.spawn_every or len(self.ids) < p.respawn_below * p.max_tracks \
            and self._since_spawn >= p.respawn_every and self._last_yield >= p.respawn_yield * p.max_tracks
        if free > 0 and due and self._births is None:
            self._since_spawn = 0
            masks = [self._free_mask(v) for v in range(len(self.cameras))]
            if p.async_births and p.birth_worker == 'process':
                job = birth_worker.submit(self.matcher, images[0], images[1], masks[0], masks[1])
                self._births = (job, list(images))
            elif p.async_births:
                job = self._birth_pool().submit(self.matcher.match, images[0], images[1], left_mask=masks[0],
                                                right_mask=masks[1])
                self._births = (job, list(images))
            else:
                m = self.matcher.match(images[0], images[1], left_mask=masks[0], right_mask=masks[1])
                new = self._adopt(m, None, images)
                self._last_yield = len(new)
                born = np.concatenate([born, new])
        timings['matching'] = 1e3 * (time.perf_counter() - t0)
        return born

    def _birth_pool(self) -> ThreadPoolExecutor:
        if self._birth_executor is None:
            self._birth_executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix='births')
        return self._birth_executor

    def _adopt(self, m: StereoMatches, then: list[np.ndarray] | None, images: Sequence[np.ndarray]) -> np.ndarray:
        """New tracks from matches ``m``, one per free cell, best (lowest chi2) first.

        Matched on ``then`` (asynchronous births, some frames ago): the pixels are first
        tracked from those images to the current ones (one LK hop per view, with its checks)."""
        p = self.params
        left, right, points = np.asarray(m.left), np.asarray(m.right), np.asarray(m.points)
        if then is not None and len(left):
            moved = list(self._pool.map(lambda job: track(*job), [(then[v], images[v], px, p.tracker)
                                                                    for v, px in enumerate((left, right))]))
            ok = moved[0].ok & moved[1].ok
            left, right, points = moved[0].points[ok], moved[1].points[ok], points[ok]
            chi2 = np.asarray(m.chi2)[ok]
        else:
            chi2 = np.asarray(m.chi2)
        free = p.max_tracks - len(self.ids)
        if len(left):
            order = np.argsort(chi2)
            cells = (left[order, 1] // p.cell_px).astype(np.int64) * 10_000 + (left[order, 0] // p.cell_px)
            taken = self._occupied_cells(0)
            fresh = ~np.isin(cells, taken)
            order, cells = order[fresh], cells[fresh]
            _, first = np.unique(cells, return_index=True)
            pick = order[np.sort(first)][:max(free, 0)]
            left, right, points = left[pick], right[pick], points[pick]
        px = np.stack([left, right], axis=1) if len(left) else np.zeros((0, 2, 2))
        if len(self.cameras) > 2 and len(left):  # further views: their flat projection, refined by the tracker
            px = np.concatenate([px, np.stack([cam.project(points).pixels for cam in self.cameras[2:]], axis=1)],
                                axis=1)
        return self.add_tracks(images, px, points.reshape(-1, 3))

    def _occupied_cells(self, view: int) -> np.ndarray:
        c = self.params.cell_px
        px = self.pixels[:, view]
        px = px[np.isfinite(px).all(axis=1)]
        return (px[:, 1] // c).astype(np.int64) * 10_000 + (px[:, 0] // c).astype(np.int64)

    def remove_tracks(self, ids: np.ndarray) -> None:
        """Stop the tracks ``ids`` without reporting them lost (a caller withdrew them, e.g. a birth that
        duplicates a known point)."""
        self._tracks.keep(~np.isin(self._tracks.ids, np.asarray(ids, np.int64)))

    def add_tracks(self, images: Sequence[np.ndarray], pixels: np.ndarray, points: np.ndarray,
                   templates: np.ndarray | None = None, template_views: np.ndarray | None = None) -> np.ndarray:
        """Start tracks at ``pixels`` (K, V, 2) of ``images`` with 3D ``points`` (K, 3); their new ids (K,).

        What a birth does; public so that tracks can also be seeded from elsewhere (a benchmark,
        a re-initialisation from known points). ``templates`` (K, V, s, s), optional: their appearance
        references (a re-detected point keeps its birth template: one taken at the re-detected pixel would
        move the point by that detection's error); default: the patches at ``pixels``. ``template_views``
        (K, V, 3, 3), optional: the views they were taken in (``vision.template_map``; NaN: not known), shown
        as they are until the next :meth:`move`."""
        k = len(pixels)
        ids = np.arange(self._next_id, self._next_id + k, dtype=np.int64)
        self._next_id += k
        size = self.params.tracker.patch_size
        here = np.stack([extract_templates(images[v], pixels[:, v], size) for v in range(len(self.cameras))],
                        axis=1) if k else self._tracks.templates[:0]
        tpl = here if templates is None else np.asarray(templates, np.float32).reshape(here.shape)
        # the patches are sampled alike, at the birth pixels; count and d2 start at their fills;
        # fed by an estimator, the flat pixels of new tracks come with this frame's estimates (fill: NaN)
        ops = [AlignmentOperator.of(tpl[:, v]) for v in range(len(self.cameras))]
        alike = np.min([ncc(here[:, 0], here[:, v]) for v in range(1, len(self.cameras))], axis=0) if k \
            else np.zeros(0)
        view = np.full((k, len(self.cameras), 3, 3), np.nan) if template_views is None else \
            np.asarray(template_views, np.float64).reshape(k, len(self.cameras), 3, 3)
        born = dict(ids=ids, pixels=pixels, templates=tpl, shown=tpl, template_view=view, patches=here, sum=pixels, points=points, alike=alike,
                    align_std=np.stack([o.standardised for o in ops], axis=1),
                    align_steps=np.stack([o.steps for o in ops], axis=1),
                    align_ok=np.stack([o.textured for o in ops], axis=1))
        if not self._estimates_fed:
            born['flat'] = self._project(points)
        self._tracks.append(**born)
        if self._previous is None:
            self._previous = list(images)
        return ids

    def _free_mask(self, view: int) -> np.ndarray:
        """uint8 mask (H, W): 255 where a new feature may be detected (cells without a live track)."""
        w, h = self._sizes[view]
        c = self.params.cell_px
        occupied = np.zeros(((h + c - 1) // c, (w + c - 1) // c), np.uint8)
        px = self.pixels[:, view]
        px = px[np.isfinite(px).all(axis=1)]
        if len(px):
            i = np.clip((px[:, 1] // c).astype(int), 0, occupied.shape[0] - 1)
            j = np.clip((px[:, 0] // c).astype(int), 0, occupied.shape[1] - 1)
            occupied[i, j] = 1
        mask = cv2.resize(((1 - occupied) * 255).astype(np.uint8), (occupied.shape[1] * c, occupied.shape[0] * c),
                          interpolation=cv2.INTER_NEAREST)
        return np.ascontiguousarray(mask[:h, :w])

    def _report(self, born: np.ndarray, lost: np.ndarray, reasons: list[str], problems: list[str],
                timings: dict[str, float], *, measured: bool = True) -> FrontEndFrame:
        tr = self._tracks
        lost_tpl, self._lost_templates = self._lost_templates, None
        if lost_tpl is None or len(lost_tpl[0]) != len(lost):  # (births(): set from the tracked frame)
            lost_tpl = (np.zeros((len(lost),) + tr.templates.shape[1:], np.float32),
                        np.full((len(lost),) + tr.template_view.shape[1:], np.nan))
        return FrontEndFrame(index=self._index, ids=self.ids.copy(), pixels=self.pixels.copy(), born=born, lost=lost,
                             lost_reasons=reasons, problems=problems, timings_ms=timings, measured=measured,
                             templates=tr.templates.copy(), lost_templates=lost_tpl[0],
                             lost_template_views=lost_tpl[1])


@dataclass(frozen=True)
class _Aligned:
    """One view's alignment to the templates (``refine_to_templates``) of the pixels LK gave, ``start`` (N, 2):
    ``points`` (N, 2), ``ok`` (N,), ``ncc`` (N,) (rows LK lost: not aligned, NaN start)."""

    start: np.ndarray
    points: np.ndarray
    ok: np.ndarray
    ncc: np.ndarray


def _track_and_align(job: tuple, op: AlignmentOperator | None, max_shift_px: float
                     ) -> tuple[TrackResult, _Aligned | None]:
    """One view's LK (``track(*job)``) and, in the same thread, the alignment of what it tracked to the
    templates of ``op`` (``FrontEnd._anchor`` uses it): both only need this view's image and tracks."""
    res = track(*job)
    if op is None:
        return res, None
    start = np.where(res.ok[:, None], res.points, np.nan)
    rows = np.flatnonzero(res.ok)
    pts, ok = start.copy(), np.zeros(len(start), bool)
    sim = np.full(len(start), -1.0, np.float32)
    if len(rows):
        pts[rows], ok[rows], sim[rows] = refine_to_templates(job[1], res.points[rows], op.take(rows),
                                                             max_shift_px=max_shift_px)
    return res, _Aligned(start, pts, ok, sim)

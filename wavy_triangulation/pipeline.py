"""Frames in, estimates out: the one pipeline the node, the bag replay and the tests drive (no ROS).

Per stereo frame (``StereoFrame``: stamps, grey images, the cameras' current lenses from
CameraInfo, the water-surface height from pressure):

1. the refractive cameras are (re)built from the rig parameters and the lenses; a
   change of a lens or of the water height by more than ``depth_tolerance_m`` rebuilds
   them and restarts the tracks (reported), because every track's statistics are in the
   old cameras' pixels;
2. the front end (``vision.front_end``) tracks, aborts and births pixel tracks;
3. the track accumulator (``estimation.track_accumulator``, the continuous ML estimator
   of Alterman eq. 31-33 with the long-tail mixture of eq. 40 and the temporal
   correlation correction) adds the frame to every live track and returns its ML point,
   uncertainty box and covariance; lost tracks are dropped;
4. estimates of live tracks with at least ``min_frames`` frames and a usable status are
   returned (``FrameEstimates``), with the problems met on the way (one line each).

Time order is what the temporal model assumes, so stamps are checked first: a duplicate
stamp, or one less than ``time_jump_s`` behind the previous frame, is dropped (``skipped``:
nothing changes, nothing to publish); a jump back by more than that (a looped bag) restarts
the tracks; more than ``max_gap_s`` without a measured frame ends them (their pixels are
stale). A frame that brings no new measurement -- a view rejected by the frame check (black,
frozen, wrong size) or undecodable -- changes no estimate and no ``n_frames``: the current
estimates are returned as they are (``measured`` False). Nothing already estimated is lost
on a bad frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from .estimation.chi_square import chi2_quantile
from .frames.pose_buffer import RigPose
from .frames.stereo_frame import StereoFrame
from .errors import GeometryError
from .stage_clock import StageClock
from .estimation.track_accumulator import BATCH_COLUMNS, AccumulatorConfig, TrackAccumulator, TrackBatch
from .estimation.world_accumulator import WorldTrackAccumulator
from .estimation.landmark_table import LandmarkCounts, LandmarkParams, LandmarkTable
from .estimation.reassociation import ReassociationParams, innovation_d2, reassociate
from .estimation.distortion_model import DistortionModel
from .estimation.distortion_shape import SHAPE_CELLS, DistortionShape
from .estimation.online_distortion import DistortionStatistics, OnlineDistortion, OnlineDistortionParams
from .estimation.shared_distortion import SharedDistortion, SharedDistortionParams
from .estimation.track_estimate import EstimateStatus
from .geometry import LensModel
from .geometry import RefractiveCamera
from .rig import RigConfig, world_cameras
from .settings.table import default
from .vision.front_end import FrontEnd, FrontEndParams
from .vision.local_distortion import LocalDistortion
from .vision.lk_tracker import ncc, sample_patches
from .vision.redetect import search, taken, warped
from .vision.template_map import image_map, mapped


@dataclass(frozen=True)
class PipelineParams:
    """Pipeline settings (validated on construction)."""

    front_end: FrontEndParams = field(default_factory=FrontEndParams)
    accumulator: AccumulatorConfig = field(default_factory=AccumulatorConfig)
    min_frames: int = default('min_frames')  # publish a track's estimate from this many frames on
    depth_tolerance_m: float = 0.005  # water-height change that rebuilds the cameras
    time_jump_s: float = default('time_jump')  # stamps this far back restart the tracks; less: dropped
    max_gap_s: float = default('max_frame_gap')  # this long without a measured frame ends the tracks
    landmarks: LandmarkParams = field(default_factory=LandmarkParams)
    reassociation: ReassociationParams = field(default_factory=ReassociationParams)
    # lost landmarks searched for at their prediction per frame (vision.redetect), most recently tried last
    redetect_per_frame: int = 120
    redetect_min_frames: int = 6   # only landmarks this mature are searched for: a young one's window is wide
    redetect_sigmas: float = 3.0    # search half-size: this many sigma of distortion plus the estimate's spread
    redetect_ncc: float = 0.8       # smallest NCC of the found patch, in every view
    # ... and by this much above any other peak in the window (unambiguous). With the landmarks' several looks
    # (landmark_table) 0.1 was as safe as 0.2 with the birth template alone: wrong re-associations 0.22 % on
    # the paper scene (0.05: 1.4 %), and the rough scene's error at frame 300 fell from 9 % to 4.7 % (with the
    # shared distortion removed as well: 1.8 %). The birth template is also searched for under 8 affine warps
    # this strong (vision.redetect.warped; 0: not): twice the re-detections on the rough scene, where
    # refraction shears a patch by tens of percent, with the margin at 0.08
    redetect_margin: float = 0.08
    redetect_warp: float = 0.2
    # a birth where a lost landmark must be, looking like it, is withdrawn (one id per point) only while that
    # landmark's re-detection has failed fewer times than this: in strong distortion (sigma ~15 px) it mostly
    # fails, and withdrawing every birth there lost more points than it kept apart (rough scene: 12 000
    # births withdrawn for 200 re-detections; with 10: >= 172 published from frame 30 on, was 50; on the
    # paper scene, where re-detection mostly succeeds, 3 cut the median landmark age from 0.92 to 0.82 of
    # the sequence, 10 to 0.88)
    redetect_misses: int = 10
    local_radius_px: float = 60.0   # the tracks this near predict a lost point's distortion now (local_distortion)
    # each frame's distortion shared by a whole view, removed before accumulating (shared_distortion)
    shared: SharedDistortionParams = field(default_factory=SharedDistortionParams)
    # Sigma_x and the lag-1 followed online (estimation.online_distortion); the settings' distortion.online,
    # distortion.forgetting, distortion.online_shape (false: shape_cells (1, 1))
    online: OnlineDistortionParams = field(default_factory=lambda: OnlineDistortionParams(
        enabled=default('distortion.online'), forgetting_s=default('distortion.forgetting'),
        shape_cells=SHAPE_CELLS if default('distortion.online_shape') else (1, 1)))

    def __post_init__(self) -> None:
        for name in ('min_frames', 'redetect_misses'):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f'PipelineParams.{name} must be an integer >= 1, got {v!r}')
        if not (np.isfinite(self.depth_tolerance_m) and self.depth_tolerance_m > 0):
            raise ValueError(f'PipelineParams.depth_tolerance_m must be > 0, got {self.depth_tolerance_m!r}')
        for name in ('time_jump_s', 'max_gap_s'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f'PipelineParams.{name} must be > 0 s, got {v!r}')
        if not 0.0 <= self.redetect_warp < 1.0:
            raise ValueError(f'PipelineParams.redetect_warp must be in [0, 1), got {self.redetect_warp!r}')


_BATCH_NAMES = frozenset(c.name for c in BATCH_COLUMNS)
SCALE_EVERY = 10  # frames between measurements of the local distortion's error scale


@dataclass
class FrameEstimates:
    """What one frame produced: the estimates of its tracks, ``batch`` (a ``TrackBatch``), and
    which of its rows are published, ``published`` (mask (M,); None: every row).

    The published rows' columns read as attributes: ``ids`` (P,), ``points``, ``box_min``,
    ``box_max`` (P, 3) in the rig frame (m), ``covariance`` (P, 3, 3), ``n_frames`` (P,),
    ``status`` (P,) -- every column of the batch; ``len()`` is P. Also ``tracks_alive``,
    ``problems`` (one line each), ``timings_ms`` per stage, every live track's ``track_ids`` (N,)
    and current ``track_pixels`` (N, V, 2) (published or not). ``batch`` and ``published`` are
    set once, when the frame is made."""

    stamp_ns: int
    batch: TrackBatch = field(default_factory=TrackBatch)
    published: np.ndarray | None = None
    tracks_alive: int = 0
    problems: list[str] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    track_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    track_pixels: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    measured: bool = True   # this frame's pixels were added to the estimates
    skipped: bool = False   # the frame was dropped (duplicate or out-of-order stamp): nothing to publish
    landmarks: LandmarkCounts = field(default_factory=LandmarkCounts)
    pose: RigPose | None = None  # the rig's pose in the world used for this frame (a pose source; its first camera's)
    distortion: DistortionStatistics | None = None  # the online distortion estimate after this frame

    @classmethod
    def empty(cls, stamp_ns: int, problems: list[str] | None = None) -> 'FrameEstimates':
        return cls(stamp_ns, problems=list(problems or []))

    @classmethod
    def from_arrays(cls, stamp_ns: int, ids: np.ndarray, points: np.ndarray, box_min: np.ndarray,
                    box_max: np.ndarray, covariance: np.ndarray, n_frames: np.ndarray) -> 'FrameEstimates':
        """Every row published: ``ids`` (M,), ``points``, ``box_min``, ``box_max`` (M, 3), ``covariance``
        (M, 3, 3), ``n_frames`` (M,) made elsewhere (a message template, a test)."""
        batch = TrackBatch(ids=ids, points=points, box_min=box_min, box_max=box_max, covariance=covariance,
                           n_frames=n_frames, status=np.full(len(ids), int(EstimateStatus.OK)))
        return cls(stamp_ns, batch)

    @cached_property
    def estimates(self) -> TrackBatch:
        """The published rows of ``batch`` (selected once, on first use)."""
        return self.batch if self.published is None else self.batch.take(self.published)

    def __getattr__(self, name: str) -> np.ndarray:
        # reached only for names that are not fields: the published rows' columns
        if name in _BATCH_NAMES:
            return getattr(self.estimates, name)
        raise AttributeError(f'{type(self).__name__} has no attribute {name!r}')

    def __setattr__(self, name: str, value: object) -> None:
        # a column assigned here would shadow the batch's, unchecked and out of step with len()
        if name in _BATCH_NAMES:
            raise AttributeError(f'FrameEstimates.{name} is a column of its batch: make the frame with it '
                                 '(FrameEstimates.from_arrays, or a TrackBatch)')
        if name in ('batch', 'published') and name in self.__dict__:
            raise AttributeError(f'FrameEstimates.{name} is set once, when the frame is made')
        object.__setattr__(self, name, value)

    def __len__(self) -> int:
        return len(self.estimates)


def published_rows(batch: TrackBatch, *, min_frames: int) -> np.ndarray:
    """The rows of ``batch`` the pipeline publishes (mask (M,)): usable estimates
    (``track_estimate.usable``) from at least ``min_frames`` frames. A batch holds live landmarks and
    the stale ones still published (``LOST`` set: their last estimate, unchanged)."""
    return batch.usable & (batch.n_frames >= min_frames)


class _LazyFields:
    """This frame's local distortion per view (``vision.local_distortion``), measured on first use from the
    live tracks' ``pixels`` and ``flat`` pixels (N, V, 2), as they were when made. ``scales``: the error scale
    per view measured on an earlier frame (None: measure it now; it follows the sea, slowly)."""

    def __init__(self, pixels: np.ndarray, flat: np.ndarray, radius: float,
                 scales: list[float] | None = None) -> None:
        self._pixels, self._flat, self._radius, self._scales = pixels.copy(), flat.copy(), radius, scales
        self._views: list[LocalDistortion] | None = None

    @property
    def measured(self) -> bool:
        return self._views is not None

    def views(self) -> list[LocalDistortion]:
        if self._views is None:
            self._views = [LocalDistortion.measure(
                self._pixels[:, v], self._flat[:, v], radius=self._radius,
                sigma=None if self._scales is None else self._scales[v]) for v in range(self._pixels.shape[1])]
        return self._views


class Pipeline:
    """Stateful: feed frames in time order with :meth:`process`; :meth:`reset` restarts the tracks."""

    def __init__(self, rig: RigConfig, params: PipelineParams = PipelineParams()) -> None:
        if len(rig.cameras) < 2:
            raise ValueError(f'the pipeline needs at least two cameras, the rig has {len(rig.cameras)}')
        self.rig, self.params = rig, params
        self.models = [c.distortion for c in rig.cameras]
        self.front_end: FrontEnd | None = None
        self.accumulator: TrackAccumulator | None = None
        self._lenses: dict[str, LensModel] | None = None
        self._surface: float | None = None
        self._last_stamp: int | None = None
        self._last_measured: int | None = None
        self.frames = 0
        self.landmarks = LandmarkTable(len(rig.cameras), params.front_end.tracker.patch_size, params.landmarks)
        self.shared = SharedDistortion(len(rig.cameras), params.shared)
        self._tried: dict[int, int] = {}  # landmark id -> frame its re-detection was last tried
        self._misses: dict[int, int] = {}  # landmark id -> re-detections tried and failed since last measured
        self._scales: tuple[int, list[float]] | None = None  # (frame, per view) of the local distortion's scale
        self._moving = False  # the cameras are placed in the world per frame (a pose source)
        self._base: list[RefractiveCamera] = []  # the cameras in the rig frame (a moving rig's)
        self._epoch: int | None = None  # the pose source's discontinuity count the landmarks were made in
        self._posed_stamp: int | None = None  # the frame whose world cameras the estimators hold
        self._pose: RigPose | None = None  # the rig's pose of the frame in hand (a moving rig)
        # the parameter file's shape over the image (ratios (V, ny, nx), 1 for a camera without; None: no camera
        # has one), the prior of the online shape or, not followed, the shape in use throughout
        nx, ny = SHAPE_CELLS
        self._file_shape = None if not any(c.distortion_shape for c in rig.cameras) else np.stack([
            np.reshape(c.distortion_shape, (ny, nx)) if c.distortion_shape else np.ones((ny, nx))
            for c in rig.cameras])
        self._fixed_shape: DistortionShape | None = None  # that shape once the image sizes are known
        follow = params.online.shape_cells == SHAPE_CELLS
        self.online = OnlineDistortion(np.stack([m.covariance for m in self.models]), params.accumulator.lag1,
                                       params.online, prior_shape=self._file_shape if follow else None
                                       ) if params.online.enabled else None
        self._in_use = self.online.current if self.online is not None else None  # what the estimators weigh with
        self._gate_in_use = self._gate_stats(self._in_use) if self._in_use is not None else None  # the front end's
        self._residuals: tuple[int, np.ndarray, np.ndarray] | None = None  # (stamp, landmarks, their residuals)

    def reset(self) -> None:
        """Forget every track and landmark (the cameras are kept)."""
        if self.front_end is not None:
            self.front_end.reset()
        if self.front_end is not None and self.accumulator is not None:
            self.accumulator = self._new_accumulator(self.front_end.cameras)
        self._posed_stamp = None
        self.landmarks.reset()
        self.shared.reset()
        self._forget_searches()
        self._scales = None
        self._last_stamp = self._last_measured = None
        self._residuals = None  # the distortion statistics stay: they are the sea's, not the tracks'

    @property
    def tracks_alive(self) -> int:
        """Live tracks now."""
        return 0 if self.front_end is None else len(self.front_end.ids)

    def end_stale_tracks(self) -> int:
        """End every live track because the input stopped: the pixels the tracker would resume from
        are stale. Their landmarks stay (a static point is still there: new tracks may continue them).
        Returns how many tracks ended."""
        n = self.tracks_alive
        if self.front_end is not None and n:
            fe = self.front_end
            self._lose(fe.ids.copy(), fe.templates.copy(), ['stale'] * n, LandmarkCounts(), fe.template_views.copy())
            fe.reset()
        self._last_stamp = self._last_measured = None
        return n

    def close(self) -> None:
        if self.front_end is not None:
            self.front_end.close()

    def __enter__(self) -> 'Pipeline':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _cameras_for(self, frame: StereoFrame, problems: list[str]) -> bool:
        names = [c.name for c in self.rig.cameras]
        missing = [n for n in names if n not in frame.lenses]
        refused = [f'camera {n}: its CameraInfo was refused ({frame.lens_problems[n]})' for n in missing
                   if n in frame.lens_problems]
        never = [n for n in missing if n not in frame.lens_problems]
        if refused:
            problems.append('; '.join(refused) + ': frame skipped')
        if never:
            problems.append(f'no CameraInfo yet for camera(s) {", ".join(never)}: frame skipped')
        if missing:
            return False
        surface = frame.surface_height if frame.surface_height is not None else self.rig.water.surface_height
        lenses = {n: frame.lenses[n] for n in names}
        moving = frame.pose_required  # a moving rig's water height changes its world cameras, not its model
        same = self._lenses is not None and all(lenses[n] == self._lenses[n] for n in names) \
            and moving == self._moving and (moving or abs(surface - self._surface) <= self.params.depth_tolerance_m)
        if same:
            return True
        if self._lenses is not None:
            what = 'a pose source came or went' if moving != self._moving else \
                f'lens or water height {self._surface:.3f} -> {surface:.3f} m'
            problems.append(f'camera model changed ({what}): tracks restarted')
        cams = self.rig.build_cameras(lenses, surface_height=None if moving else surface)
        first_id = 0
        if self.front_end is not None:
            self.front_end.close()
            first_id = self.front_end.next_id
        self._moving, self._base, self._posed_stamp = moving, [cams[n] for n in names], None
        self.front_end = FrontEnd(self._base, self.models, self.params.front_end, first_id=first_id)
        self._shape_images(np.array([[c.lens.width, c.lens.height] for c in self._base], dtype=float))
        self.accumulator = self._new_accumulator(self.front_end.cameras)
        self.landmarks.reset()  # their statistics were in the old cameras' pixels
        self.shared.reset()
        self._forget_searches()
        self._scales = None
        self._lenses, self._surface = lenses, surface
        return True

    def _learn_distortion(self, landmarks: np.ndarray, pixels: np.ndarray, stamp: int, problems: list[str]) -> None:
        """Add this frame's residuals ``x - x_flat(A_hat)`` of the mature ``landmarks`` (N,) at ``pixels``
        (N, V, 2, as tracked: the raw distortion is what Sigma_x describes) to the online statistics, and give
        the estimators the new ones once they differ from those in use (``online_distortion``)."""
        online, acc = self.online, self.accumulator
        assert online is not None and acc is not None
        last, self._residuals = self._residuals, None
        rows = self.landmarks.frames_of(landmarks) >= online.params.min_frames
        mature = landmarks[rows]
        if not len(mature):
            return
        flat = acc.predicted_pixels(mature)
        resid = pixels[rows] - flat
        self._residuals = (stamp, mature, resid)
        if last is None or stamp <= last[0]:
            return
        prev = np.full(resid.shape, np.nan)
        hit = np.isin(mature, last[1])
        if hit.any():
            order = np.argsort(last[1])
            prev[hit] = last[2][order[np.searchsorted(last[1], mature[hit], sorter=order)]]
        stats, lines = online.update(resid, acc.absorbed(mature), prev, (stamp - last[0]) / 1e9, flat=flat)
        if stats.shape is None and self._fixed_shape is not None:  # the shape is not followed: the file's stays
            stats = replace(stats, shape=self._fixed_shape)
        problems += [f'distortion: {line}' for line in lines]
        assert self._in_use is not None and self._gate_in_use is not None
        tol = online.params.tolerance
        if stats.differs(self._in_use, tol):  # the likelihood, the boxes and re-detection
            self._in_use = stats
            self.models = self._with(stats)
            acc.set_models(self.models, stats.shape)
        gate = self._gate_stats(stats)
        if gate.differs(self._gate_in_use, tol):  # the front end's gates and prediction
            assert self.front_end is not None
            self._gate_in_use = gate
            self.front_end.set_distortion(self._with(gate), float(np.mean(gate.lag1)))

    def _shape_images(self, sizes: np.ndarray) -> None:
        """The cameras' image ``sizes`` (V, 2) are known: the shape over the image is the online one (kept while
        the sizes are) or the parameter file's held fixed, for the accumulator made next; the front end is
        given the statistics learnt so far (they are the sea's, not the cameras')."""
        fe = self.front_end
        assert fe is not None
        if self.online is not None:
            self.online.set_image_sizes(sizes)
        followed = self.online is not None and self.online.current.shape is not None
        self._fixed_shape = DistortionShape(self._file_shape, sizes) \
            if self._file_shape is not None and not followed else None
        if self.online is not None:
            assert self._in_use is not None and self._gate_in_use is not None
            self._in_use = replace(self._in_use, shape=self.online.current.shape or self._fixed_shape)
            fe.set_distortion(self._with(self._gate_in_use), float(np.mean(self._gate_in_use.lag1)))

    def _gate_stats(self, stats: DistortionStatistics) -> DistortionStatistics:
        """``stats`` with the gates' covariance (``DistortionStatistics.gate_covariance``: wider while the prior
        still weighs)."""
        assert self.online is not None
        return DistortionStatistics(covariance=stats.gate_covariance(self.online.params.prior_spread),
                                    lag1=stats.lag1, residuals=stats.residuals, sudden=stats.sudden)

    def _with(self, stats: DistortionStatistics) -> list[DistortionModel]:
        """The distortion models of the views with the covariances of ``stats``."""
        return [replace(m, covariance=stats.covariance[v]) for v, m in enumerate(self.models)]

    def _new_accumulator(self, cameras: list[RefractiveCamera]) -> TrackAccumulator:
        kind = WorldTrackAccumulator if self._moving else TrackAccumulator
        acc = kind(cameras, self.models, self.params.accumulator)
        if self.online is not None:
            acc.set_box_scale(self._box_scale(self.online.current))
        shape = self._in_use.shape if self._in_use is not None else self._fixed_shape
        if shape is not None:
            acc.set_models(self.models, shape)
        return acc

    def _box_scale(self, stats: DistortionStatistics) -> float:
        """How much wider (variance) the boxes are than ``stats`` alone make them: ``prior_spread^share``, the
        uncertainty of a Sigma_x still resting on the prior (the widest view's), as the gates'."""
        assert self.online is not None
        share = stats.prior_share if len(stats.prior_share) else np.zeros(1)
        return float(self.online.params.prior_spread ** np.max(share))

    def _world_cameras(self, frame: StereoFrame) -> list[RefractiveCamera]:
        """A moving rig's cameras in the world at ``frame`` (its poses and world water height)."""
        assert frame.poses is not None
        height = frame.surface_height if frame.surface_height is not None else self.rig.water.surface_height
        return world_cameras(self._base, frame.poses, surface_height=height, water=self.rig.water)

    def _pose_to(self, cameras: list[RefractiveCamera], stamp: int) -> None:
        """The estimators and the front end see the next frame (``stamp``) through ``cameras``: the live
        tracks' predictions follow the rig's motion (``FrontEnd.move``)."""
        fe, acc = self.front_end, self.accumulator
        assert fe is not None and isinstance(acc, WorldTrackAccumulator)
        if self._posed_stamp == stamp:
            return
        acc.set_cameras(cameras)
        landmarks = self.landmarks.of_tracks(fe.ids)
        flat = np.full(fe.pixels.shape, np.nan)
        jac = np.full(fe.pixels.shape + (3,), np.nan)
        known = acc.known(landmarks)
        if known.any():
            flat[known] = acc.predicted_pixels(landmarks[known])
            jac[known] = acc.flat_jacobians(landmarks[known])
        fe.move(cameras, flat, jac)
        self._posed_stamp = stamp

    def _placed(self, frame: StereoFrame, problems: list[str]) -> bool:
        """A moving rig: place the cameras of ``frame`` in the world (False, with the line: they cannot be);
        a pose of a new epoch (the source jumped: an odometry reset) restarts the landmarks first."""
        assert frame.poses is not None
        epoch = frame.poses[0].epoch
        if self._epoch is not None and epoch != self._epoch:
            problems.append(f'the rig pose source jumped (epoch {self._epoch} -> {epoch}): landmarks restarted '
                            'in the new world frame')
            self.reset()
        self._epoch, self._pose = epoch, frame.poses[0]
        try:
            self._pose_to(self._world_cameras(frame), frame.stamp_ns)
        except GeometryError as exc:
            problems.append(f'cannot place the cameras in the world: {exc}: frame skipped')
            return False
        return True

    def _continues(self, frame: StereoFrame, nxt: StereoFrame) -> bool:
        """Will ``nxt`` be tracked from ``frame`` by the same front end (no restart, no rebuild)?"""
        if nxt.stamp_ns <= frame.stamp_ns or any(im is None for im in nxt.images) or self._surface is None:
            return False
        names = [c.name for c in self.rig.cameras]
        if any(nxt.lenses.get(n) != frame.lenses.get(n) for n in names) or nxt.pose_required != self._moving:
            return False
        if self._moving:
            return nxt.poses is not None and nxt.poses[0].epoch == self._epoch
        surface = nxt.surface_height if nxt.surface_height is not None else self.rig.water.surface_height
        return abs(surface - self._surface) <= self.params.depth_tolerance_m

    def _in_order(self, stamp: int, problems: list[str]) -> bool:
        """Check ``stamp`` against the previous frame's (module docstring); False: drop the frame."""
        last, jump = self._last_stamp, int(self.params.time_jump_s * 1e9)
        if last is not None and stamp == last:
            problems.append(f'duplicate frame stamp {stamp / 1e9:.3f} s: frame dropped')
            return False
        if last is not None and last - jump < stamp < last:
            problems.append(f'frame at {stamp / 1e9:.3f} s is {(last - stamp) / 1e6:.1f} ms older than the previous '
                            'one: frame dropped')
            return False
        if last is not None and stamp < last:
            problems.append(f'stamp {stamp / 1e9:.3f} s is {(last - stamp) / 1e9:.3f} s before the previous frame '
                            f'({last / 1e9:.3f} s; a looped bag?): tracks restarted')
            self.reset()
            return True
        measured = self._last_measured
        if measured is not None and stamp - measured > self.params.max_gap_s * 1e9 and self.tracks_alive:
            n = self.end_stale_tracks()
            problems.append(f'no measured frame for {(stamp - measured) / 1e9:.3f} s (max_gap {self.params.max_gap_s:g}'
                            f' s): {n} stale tracks ended')
        return True

    def _unchanged(self, stamp: int, problems: list[str], timings: dict[str, float] | None = None
                   ) -> FrameEstimates:
        """The current estimates, exactly as they were (a frame that brought no measurement): the live
        landmarks and the stale ones of the last measured frame."""
        if self.front_end is None or self.accumulator is None or self._last_measured is None:
            est = FrameEstimates.empty(stamp, problems)
        else:
            tracks = self.front_end.ids
            live = self.landmarks.of_tracks(tracks)
            known = self.accumulator.known(live)
            batch = self._with_stale(self.accumulator.estimates(live[known]), self._last_measured)
            est = self._published(stamp, batch, problems, timings or {}, live, self.front_end.pixels,
                                  self._counts(self._last_measured, LandmarkCounts()))
        est.measured = False
        return est

    def _with_stale(self, batch: TrackBatch, stamp: int) -> TrackBatch:
        """``batch`` followed by the stale landmarks' estimates at ``stamp`` (as they were)."""
        assert self.accumulator is not None
        stale = self.landmarks.stale(stamp)
        if not len(stale):
            return batch
        more = self.accumulator.estimates(stale)
        out = TrackBatch(**{c.name: getattr(batch, c.name) for c in BATCH_COLUMNS})
        out.append(**{c.name: getattr(more, c.name) for c in BATCH_COLUMNS})
        return out

    def _published(self, stamp: int, batch: TrackBatch, problems: list[str], timings: dict[str, float],
                   track_ids: np.ndarray, track_pixels: np.ndarray, counts: LandmarkCounts) -> FrameEstimates:
        mask = published_rows(batch, min_frames=self.params.min_frames)
        if mask.any():
            ages = (stamp - self.landmarks.first_ns(batch.ids[mask])) / 1e9
            counts.median_age_s = float(np.median(ages))
        return FrameEstimates(stamp, batch, mask, len(track_ids), problems, timings, track_ids, track_pixels,
                              landmarks=counts)

    def _counts(self, stamp: int, counts: LandmarkCounts) -> LandmarkCounts:
        counts.live, counts.stale, counts.dormant = self.landmarks.counts(stamp)
        return counts

    def _lose(self, tracks: np.ndarray, templates: np.ndarray, reasons: list[str], counts: LandmarkCounts,
              template_views: np.ndarray | None = None) -> int:
        """Lost ``tracks``: their landmarks stay (stale, then dormant), except those still on probation,
        which are evicted (landmark_table: a birth that fails over its first frames is never published).
        Returns how many of them were established (past probation)."""
        assert self.accumulator is not None
        lm = self.landmarks.lose(tracks, templates, template_views)
        doomed = np.zeros(0, np.int64)
        for r in reasons:
            counts.lost[r] = counts.lost.get(r, 0) + 1
        if len(lm):
            self.accumulator.mark_lost(lm.tolist())
            doomed = lm[self.landmarks.on_probation(lm, self.params.min_frames)]
            if len(doomed):
                self.landmarks.evict(doomed)
                self.accumulator.drop(doomed.tolist())
                self._forget_searches(doomed)
                counts.rejected += len(doomed)
        return len(lm) - len(doomed)

    def _adopt_births(self, born: np.ndarray, out_ids: np.ndarray, pixels: np.ndarray, templates: np.ndarray,
                      stamp: int, counts: LandmarkCounts, fields: '_LazyFields') -> None:
        """Born tracks start new landmarks, unless they are where a known, lost landmark must be now (inside
        its innovation gate, ``reassociation.innovation_d2``) and look like it (NCC >= ``min_ncc`` in every
        view): such a birth is most likely that point again.
        With ``landmarks.reassociate`` it continues the landmark when the appearance says so unambiguously
        (``reassociation``); the other such births are withdrawn and their landmarks are re-detected first
        next frame (a second id for one physical point would split its accumulation)."""
        fe, acc = self.front_end, self.accumulator
        assert fe is not None and acc is not None
        if not len(born):
            return
        rows = np.flatnonzero(np.isin(out_ids, born))
        tracks = out_ids[rows]
        matched = np.zeros(len(rows), bool)
        withdrawn = np.zeros(len(rows), bool)
        # the landmarks re-detection looks for (a birth withdrawn for another would leave both untracked)
        cands = self._mature(self.landmarks.dormant(stamp), self.params.redetect_min_frames)
        # ... unless re-detection has kept failing for it: withdrawing births there would only lose the point
        cands = cands[[self._misses.get(int(i), 0) < self.params.redetect_misses for i in cands]] \
            if len(cands) else cands
        if len(cands):
            flat, spread = acc.prediction(cands)
            centre, cov = self._expected(flat, spread, fields)
            gated = innovation_d2(pixels[rows], centre, cov) <= chi2_quantile(self.params.reassociation.gate,
                                                                        2 * len(self.models))
            bi, li = np.nonzero(gated)  # ... and looks like it (if not: a new point, or one changed beyond recognition)
            alike = self._alike(templates[rows][bi], self._looks_now(cands[li]))
            gated[bi, li] = (alike >= self.params.reassociation.min_ncc).all(axis=1)
            if self.params.landmarks.reassociate:
                bi, li = reassociate(pixels[rows], templates[rows], centre, cov, self.landmarks.templates(cands),
                                     self.params.reassociation)
                if len(bi):
                    self.landmarks.attach(tracks[bi], cands[li])
                    acc.revive(cands[li].tolist())
                    for lm in cands[li].tolist():
                        self._misses.pop(lm, None)
                    matched[bi] = True
                    counts.reassociated += len(bi)
            withdrawn = gated.any(axis=1) & ~matched
            if withdrawn.any():
                fe.remove_tracks(tracks[withdrawn])
                for lm in cands[gated[withdrawn].any(axis=0)]:
                    self._tried[int(lm)] = -1  # first in the next re-detection round
                counts.withdrawn += int(withdrawn.sum())
        fresh = tracks[~matched & ~withdrawn]
        self.landmarks.start(fresh, stamp)
        counts.born += len(fresh)

    def _take_looks(self, images: list[np.ndarray], landmarks: np.ndarray, pixels: np.ndarray) -> None:
        """The measured landmarks due for a later look (``LandmarkTable.looks_due``) take their patches at
        ``pixels`` (N, V, 2) in ``images``."""
        due = self.landmarks.looks_due(landmarks)
        if not due.any():
            return
        size = self.params.front_end.tracker.patch_size
        patches = np.stack([sample_patches(images[v], pixels[due, v], size) for v in range(len(images))], axis=1)
        self.landmarks.add_looks(landmarks[due], patches)

    def _record_shared(self, landmarks: np.ndarray, pixels: np.ndarray, stamp: int) -> None:
        """This frame's shared distortion (``shared_distortion``, fitted to the mature landmarks) at the live
        ``landmarks`` (N,) seen at ``pixels`` (N, V, 2), recorded in the accumulator before the frame is
        added: their published points are of the pixels without it, their likelihood of the measured ones."""
        acc = self.accumulator
        assert acc is not None
        if not self.params.shared.enabled:
            return
        corrected = not (self._moving and self._pose is not None
                         and not self.shared.rig_at(self._pose.translation, stamp))
        known = acc.known(landmarks.tolist())
        n, views = pixels.shape[:2]
        flat, jac, points = np.full((n, views, 2), np.nan), np.full((n, views, 2, 3), np.nan), np.full((n, 3), np.nan)
        if known.any():
            flat[known], jac[known], points[known] = acc.linearisation(landmarks[known].tolist())
        shifts, _ = self.shared.shifts(landmarks, pixels, flat, jac, points, self.landmarks.frames_of(landmarks),
                                       corrected=corrected)
        acc.add_shifts(landmarks.tolist(), shifts, np.isfinite(pixels).all(axis=-1))
        acc.set_shift_reference(self.shared.reference)

    @staticmethod
    def _alike(patches: np.ndarray, looks: np.ndarray) -> np.ndarray:
        """NCC (K, V) of ``patches`` (K, V, s, s) with the best of the matching landmarks' ``looks``
        (K, V, L, s, s) (flat looks, not taken yet, count as -1)."""
        k, views, n = looks.shape[:3]
        a = np.broadcast_to(patches[:, :, None], looks.shape).reshape(-1, *looks.shape[3:])
        b = looks.reshape(-1, *looks.shape[3:])
        score = ncc(a, b).reshape(k, views, n)
        return np.where(taken(looks), score, -1.0).max(axis=2)

    def _forget_searches(self, ids: np.ndarray | None = None) -> None:
        """Drop the re-detection bookkeeping (last try, failures) of landmarks ``ids`` (default: all)."""
        if ids is None:
            self._tried.clear()
            self._misses.clear()
            return
        for lm_id in ids.tolist():
            self._tried.pop(lm_id, None)
            self._misses.pop(lm_id, None)

    def _mature(self, ids: np.ndarray, min_frames: int | None = None) -> np.ndarray:
        """The landmarks of ``ids`` with a usable estimate from at least ``min_frames`` frames (default: the
        pipeline's)."""
        assert self.accumulator is not None
        ids = ids[self.accumulator.known(ids)]
        if not len(ids):
            return ids
        est = self.accumulator.estimates(ids)
        return ids[est.usable & (est.n_frames >= (self.params.min_frames if min_frames is None else min_frames))]

    def _expected(self, flat: np.ndarray, spread: np.ndarray, fields: '_LazyFields'
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Where landmarks must be seen now and how sure that is: centres (L, V, 2) and innovation
        covariances (L, V, 2, 2). Near live tracks, ``x_flat`` plus the local distortion of this frame with
        its measured error scale (``local_distortion``); elsewhere ``x_flat`` with ``Sigma_x``; plus the
        landmark's own spread ``J C J^T`` (``spread``)."""
        centre, cov = flat.copy(), spread + np.stack([m.covariance for m in self.models])[None]
        for v, f in enumerate(fields.views()):
            if not np.isfinite(f.sigma):
                continue
            pred, _ = f.predict(flat[:, v])
            near = np.isfinite(pred).all(axis=1)
            centre[near, v] += pred[near]
            cov[near, v] = spread[near, v] + max(f.sigma, 0.5) ** 2 * np.eye(2)
        return centre, cov

    def _redetect(self, images: list[np.ndarray], stamp: int, counts: LandmarkCounts,
                  fields: '_LazyFields') -> None:
        """Search for lost landmarks where they must be now (``_expected``, ``vision.redetect``); those found
        in every view, inside the innovation gate and not on a live track's pixel get a new track that
        continues them."""
        p, fe, acc = self.params, self.front_end, self.accumulator
        assert fe is not None and acc is not None
        budget = min(p.redetect_per_frame, fe.params.max_tracks - len(fe.ids))
        if budget <= 0:
            return
        cands = self._mature(self.landmarks.dormant(stamp), p.redetect_min_frames)
        if not len(cands):
            return
        tried = np.array([self._tried.get(int(i), -1) for i in cands])
        sel = cands[np.argsort(tried, kind='stable')[:budget]]
        self._tried.update((int(i), self.frames) for i in sel)
        flat, spread = acc.prediction(sel)
        centre, cov = self._expected(flat, spread, fields)
        looks = self._looks_now(sel)
        # the birth templates as taken (a found landmark's new track keeps them, with their views)
        tpl, tpl_view = self.landmarks.templates(sel), self.landmarks.template_views(sel)
        if p.redetect_warp > 0:
            bank = [warped(looks[:, v, 0], p.redetect_warp) for v in range(tpl.shape[1])]
            looks = np.concatenate([looks, np.stack(bank, axis=1)], axis=2)
        views = len(self.models)
        px = np.full((len(sel), views, 2), np.nan)
        score = np.full((len(sel), views), -1.0)
        runner = np.full((len(sel), views), -1.0)
        todo = np.ones(len(sel), bool)
        for v in range(views):  # a view searched only where every view before it found the landmark
            radius = p.redetect_sigmas * np.sqrt(np.maximum(np.linalg.eigvalsh(cov[todo, v]).max(-1), 0))
            px[todo, v], score[todo, v], runner[todo, v] = search(images[v], centre[todo, v], looks[todo, v],
                                                                  radius, pool=fe.pool)
            todo &= (score[:, v] >= p.redetect_ncc) & (score[:, v] - runner[:, v] >= p.redetect_margin)
        r = px - centre
        d2 = np.einsum('lvi,lvij,lvj->l', r, np.linalg.inv(cov), r)
        ok = np.isfinite(d2) & (d2 <= chi2_quantile(p.reassociation.gate, 2 * views)) & (score >= p.redetect_ncc).all(1) \
            & (score - runner >= p.redetect_margin).all(1)
        if ok.any() and len(fe.ids):  # not a point a live track already follows
            live = fe.pixels
            near = (np.linalg.norm(px[ok][:, None] - live[None], axis=-1) < 0.5 * fe.params.cell_px).all(-1).any(1)
            ok[np.flatnonzero(ok)[near]] = False
        for lm in sel[~ok].tolist():
            self._misses[lm] = self._misses.get(lm, 0) + 1
        if not ok.any():
            return
        found = sel[ok]
        tracks = fe.add_tracks(images, px[ok], acc.estimates(found).points, templates=tpl[ok],
                               template_views=tpl_view[ok])
        self.landmarks.attach(tracks, found)
        acc.revive(found.tolist())
        for lm in found.tolist():
            self._misses.pop(lm, None)
        counts.redetected += len(found)

    def _looks_now(self, landmark_ids: np.ndarray) -> np.ndarray:
        """The looks of ``landmark_ids`` (``LandmarkTable.appearance``: (L, V, looks, s, s)), the birth
        template shown as the current cameras see the point on a moving rig (``vision.template_map``: the rig
        may have turned since it was taken; as taken where a view is not known)."""
        looks = self.landmarks.appearance(landmark_ids)
        acc = self.accumulator
        if not isinstance(acc, WorldTrackAccumulator) or not len(landmark_ids):
            return looks
        points = acc.estimates(landmark_ids).points[:, None]
        a = image_map(acc.flat_jacobians(landmark_ids), points, self.landmarks.template_views(landmark_ids))
        ok = np.isfinite(a).all(axis=(-2, -1))
        looks[:, :, 0][ok] = mapped(looks[:, :, 0][ok], a[ok])
        return looks

    def process(self, frame: StereoFrame, lookahead: StereoFrame | None = None) -> FrameEstimates:
        """One paired frame -> the estimates of the live tracks (module docstring).

        ``lookahead``, optional: the frame that will be processed next (a bag replay has it). Its
        tracking starts in the view threads once this frame's estimates are made (it needs their
        predictions), while the caller writes this frame's outputs and reads the next; the
        results are identical to processing the frames one after the other."""
        est = self._process(frame, lookahead)
        if frame.poses:
            est.pose = frame.poses[0]
        if self.online is not None:
            est.distortion = self.online.current
        return est

    def _process(self, frame: StereoFrame, lookahead: StereoFrame | None) -> FrameEstimates:
        self.frames += 1
        problems = list(frame.problems)
        stamp = frame.stamp_ns
        if not self._in_order(stamp, problems):
            est = FrameEstimates.empty(stamp, problems)
            est.measured, est.skipped = False, True
            return est
        try:
            ready = self._cameras_for(frame, problems)
        except GeometryError as exc:  # e.g. a water height from pressure below a camera
            problems.append(f'cannot build the cameras: {exc}')
            ready = False
        if not ready:  # no cameras, no measurement
            est = FrameEstimates.empty(stamp, problems)
            est.measured = False
            return est
        if any(im is None for im in frame.images):  # undecodable: the reader already said why
            if not frame.problems:
                problems.append('a camera image is missing from this frame: frame skipped')
            return self._unchanged(stamp, problems)
        if self._moving and (frame.poses is None or not self._placed(frame, problems)):
            return self._unchanged(stamp, problems)  # no pose (the assembler said why): no measurement
        self._last_stamp = stamp
        assert self.front_end is not None and self.accumulator is not None
        fe, clock = self.front_end, StageClock()
        with clock('follow'):
            out = fe.follow(frame.images)
        problems += out.problems
        if not out.measured:  # a view was rejected: no new measurement, nothing changes
            return self._unchanged(stamp, problems, out.timings_ms)
        self._last_measured = stamp
        counts = LandmarkCounts(rescued=out.rescued)
        with clock('landmarks'):
            # a mass loss is of established tracks (past probation): births that fail young are the check working
            established = len(out.ids) - int(self.landmarks.on_probation(self.landmarks.of_tracks(out.ids),
                                                                         self.params.min_frames).sum())
            lost_established = self._lose(out.lost, out.lost_templates, out.lost_reasons, counts,
                                          out.lost_template_views)
        before = established + lost_established
        images = list(frame.images)
        # measured if something asks; the error scale again every SCALE_EVERY measured frames
        fresh = self._scales is None or self.frames - self._scales[0] >= SCALE_EVERY
        fields = _LazyFields(fe.pixels, fe.flat, self.params.local_radius_px, None if fresh else self._scales[1])
        with clock('redetection'):
            self._redetect(images, stamp, counts, fields)  # before the births: a found landmark's cell is taken
        with clock('births'):
            out = fe.births(images, out)
        with clock('adopt_births'):
            self._adopt_births(out.born, out.ids, out.pixels, out.templates, stamp, counts, fields)
        if fresh and fields.measured and all(np.isfinite(f.sigma) for f in fields.views()):
            self._scales = (self.frames, [f.sigma for f in fields.views()])
        track_ids, pixels = fe.ids.copy(), fe.pixels.copy()
        lm = self.landmarks.of_tracks(track_ids)
        if self.online is not None:  # set before the update: the boxes of this frame and of the unmeasured
            # frames after it are all of one scale
            self.accumulator.set_box_scale(self._box_scale(self.online.current))
        # the front end's points (the birth matcher's ML points) start new landmarks' first solve
        if len(lm):
            with clock('shared_distortion'):
                self._record_shared(lm, pixels, stamp)
        with clock('accumulator'):
            batch = self.accumulator.update(lm, pixels, starts=fe.points) if len(lm) else TrackBatch()
        if len(lm):
            with clock('feedback'):
                # the front end's stereo check and prediction follow the landmarks' estimates (and it stops refining)
                fe.set_estimates(track_ids, batch.points, self.accumulator.predicted_pixels(lm))
                self.landmarks.measured(lm, stamp, fe.templates, fe.template_views)
                self._take_looks(images, lm, pixels)
            if self.online is not None:
                with clock('online_distortion'):
                    self._learn_distortion(lm, pixels, stamp, problems)
        with clock('landmarks'):
            evicted = self.landmarks.expire(stamp, reassociable_frames=self.params.redetect_min_frames)
            if len(evicted):
                self.accumulator.drop(evicted.tolist())
                self._forget_searches(evicted)
        counts.evicted += len(evicted)
        if before >= 20 and lost_established > self.params.landmarks.mass_loss_fraction * before:
            counts.mass_loss = True
            why = ', '.join(f'{k} {v}' for k, v in sorted(counts.lost.items(), key=lambda kv: -kv[1]))
            problems.append(f'{lost_established} of {before} established tracks lost in one frame (all losses: {why})')
        # 'front_end' and 'estimation': the frame's two halves (the front end's own stages are in out.timings_ms)
        timings = {**out.timings_ms, **clock.ms, 'front_end': clock.total('follow', 'births'),
                   'estimation': clock.total('landmarks', 'adopt_births', 'shared_distortion', 'accumulator',
                                             'feedback', 'online_distortion', 'redetection')}
        est = self._published(stamp, self._with_stale(batch, stamp), problems, timings, lm, pixels,
                              self._counts(stamp, counts))
        if len(est):
            self.landmarks.mark_published(est.ids)
        # the next frame's tracking starts from the final tracks (re-detections in, predictions updated)
        if lookahead is not None and self._continues(frame, lookahead):
            if self._moving:  # ... through the next frame's cameras
                try:
                    self._pose_to(self._world_cameras(lookahead), lookahead.stamp_ns)
                except GeometryError:  # said when that frame is processed
                    return est
            fe.begin_tracking(lookahead.images)
        return est

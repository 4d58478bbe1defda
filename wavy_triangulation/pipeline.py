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

import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .frames.stereo_frame import StereoFrame
from .errors import GeometryError
from .estimation.track_accumulator import BATCH_COLUMNS, AccumulatorConfig, TrackAccumulator, TrackBatch
from .estimation.track_estimate import EstimateStatus
from .geometry import LensModel
from .rig import RigConfig
from .settings.table import default
from .vision.front_end import FrontEnd, FrontEndParams


@dataclass(frozen=True)
class PipelineParams:
    """Pipeline settings (validated on construction)."""

    front_end: FrontEndParams = field(default_factory=FrontEndParams)
    accumulator: AccumulatorConfig = field(default_factory=AccumulatorConfig)
    min_frames: int = default('min_frames')  # publish a track's estimate from this many frames on
    depth_tolerance_m: float = 0.005  # water-height change that rebuilds the cameras
    time_jump_s: float = default('time_jump')  # stamps this far back restart the tracks; less: dropped
    max_gap_s: float = default('max_frame_gap')  # this long without a measured frame ends the tracks

    def __post_init__(self) -> None:
        if not isinstance(self.min_frames, (int, np.integer)) or self.min_frames < 1:
            raise ValueError(f'PipelineParams.min_frames must be an integer >= 1, got {self.min_frames!r}')
        if not (np.isfinite(self.depth_tolerance_m) and self.depth_tolerance_m > 0):
            raise ValueError(f'PipelineParams.depth_tolerance_m must be > 0, got {self.depth_tolerance_m!r}')
        for name in ('time_jump_s', 'max_gap_s'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f'PipelineParams.{name} must be > 0 s, got {v!r}')


_BATCH_NAMES = frozenset(c.name for c in BATCH_COLUMNS)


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
    (``track_estimate.usable``) of live tracks (not LOST) from at least ``min_frames`` frames."""
    live = (batch.status & int(EstimateStatus.LOST)) == 0
    return batch.usable & live & (batch.n_frames >= min_frames)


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

    def reset(self) -> None:
        """Forget every track (the cameras are kept)."""
        if self.front_end is not None:
            self.front_end.reset()
        if self.front_end is not None and self.accumulator is not None:
            self.accumulator = TrackAccumulator(self.front_end.cameras, self.models, self.params.accumulator)
        self._last_stamp = self._last_measured = None

    @property
    def tracks_alive(self) -> int:
        """Live tracks now."""
        return 0 if self.front_end is None else len(self.front_end.ids)

    def end_stale_tracks(self) -> int:
        """End every live track because the input stopped: the pixels the tracker would resume from
        are stale. Returns how many tracks ended."""
        n = self.tracks_alive
        self.reset()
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
        same = self._lenses is not None and all(lenses[n] == self._lenses[n] for n in names) \
            and abs(surface - self._surface) <= self.params.depth_tolerance_m
        if same:
            return True
        if self._lenses is not None:
            problems.append(f'camera model changed (lens or water height {self._surface:.3f} -> {surface:.3f} m): '
                            'tracks restarted')
        cams = self.rig.build_cameras(lenses, surface_height=surface)
        first_id = 0
        if self.front_end is not None:
            self.front_end.close()
            first_id = self.front_end.next_id
        self.front_end = FrontEnd([cams[n] for n in names], self.models, self.params.front_end, first_id=first_id)
        self.accumulator = TrackAccumulator(self.front_end.cameras, self.models, self.params.accumulator)
        self._lenses, self._surface = lenses, surface
        return True

    def _continues(self, frame: StereoFrame, nxt: StereoFrame) -> bool:
        """Will ``nxt`` be tracked from ``frame`` by the same front end (no restart, no rebuild)?"""
        if nxt.stamp_ns <= frame.stamp_ns or any(im is None for im in nxt.images) or self._surface is None:
            return False
        names = [c.name for c in self.rig.cameras]
        if any(nxt.lenses.get(n) != frame.lenses.get(n) for n in names):
            return False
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
        """The current estimates, exactly as they were (a frame that brought no measurement)."""
        if self.front_end is None or self.accumulator is None or not len(self.front_end.ids):
            est = FrameEstimates.empty(stamp, problems)
        else:
            ids = self.front_end.ids
            known = self.accumulator.known(ids)
            est = self._published(stamp, self.accumulator.estimates(ids[known]), problems,
                                  timings or {}, ids, self.front_end.pixels)
        est.measured = False
        return est

    def _published(self, stamp: int, batch: TrackBatch, problems: list[str], timings: dict[str, float],
                   track_ids: np.ndarray, track_pixels: np.ndarray) -> FrameEstimates:
        return FrameEstimates(stamp, batch, published_rows(batch, min_frames=self.params.min_frames),
                              len(track_ids), problems, timings, track_ids, track_pixels)

    def process(self, frame: StereoFrame, lookahead: StereoFrame | None = None) -> FrameEstimates:
        """One paired frame -> the estimates of the live tracks (module docstring).

        ``lookahead``, optional: the frame that will be processed next (a bag replay has it). Its
        tracking starts in the view threads while this frame's estimates are computed; the
        results are identical to processing the frames one after the other."""
        t0 = time.perf_counter()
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
        self._last_stamp = stamp
        assert self.front_end is not None and self.accumulator is not None
        out = self.front_end.process(frame.images)
        problems += out.problems
        if not out.measured:  # a view was rejected: no new measurement, nothing changes
            return self._unchanged(stamp, problems, out.timings_ms)
        self._last_measured = stamp
        t1 = time.perf_counter()
        if lookahead is not None and self._continues(frame, lookahead):
            self.front_end.begin_tracking(lookahead.images)
        if len(out.lost):
            self.accumulator.drop(out.lost.tolist())
        # the front end's points (the birth matcher's ML points) start new tracks' first solve
        batch = self.accumulator.update(out.ids, out.pixels, starts=self.front_end.points) if len(out.ids) else None
        if batch is not None:  # the front end's stereo check follows the estimates (and stops refining its own)
            self.front_end.set_estimates(batch.ids, batch.points, self.accumulator.predicted_pixels(batch.ids))
        t2 = time.perf_counter()
        timings = {**out.timings_ms, 'front_end': 1e3 * (t1 - t0), 'estimation': 1e3 * (t2 - t1)}
        if batch is None:
            est = FrameEstimates.empty(stamp, problems)
            est.timings_ms = timings
            est.track_ids, est.track_pixels = out.ids, out.pixels
            return est
        return self._published(stamp, batch, problems, timings, out.ids, out.pixels)

"""A bag's frames through the pipeline, in order, as (frame, estimates) pairs: the loop of ``replay`` and of
each task of ``replay-batch`` (no ROS, no output: the caller writes what it wants).

The bag is read and its images decoded a few frames ahead in a thread (``prefetch``: OpenCV's png decoder
releases the GIL), and each frame is processed with the next one as its look-ahead (its tracking starts
once this frame's estimates are made, while this frame is written; the results are those of frames
processed one by one).

``start_ns`` / ``end_ns`` (optional) keep the frames stamped in ``[start_ns, end_ns]``: the bag is read
from ``start_ns`` on, with the last CameraInfo, pressure and pose message before it (a bag may carry its
CameraInfo once, at the start: ``bag.stereo_frames``), and reading stops after ``end_ns``. A bag that
breaks off raises ``BagReadError`` after the frame in hand has been yielded.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

from .bag.reader import BagReadError
from .bag.stereo_frames import stereo_frames
from .frames import InputReport, StereoFrame
from .pipeline import FrameEstimates, Pipeline
from .prefetch import prefetch
from .settings.settings import Settings
from .stage_clock import StageClock


@dataclass(frozen=True)
class TimeRange:
    """Frames stamped in ``[start_ns, end_ns]`` (None: unbounded on that side)."""

    start_ns: int | None = None
    end_ns: int | None = None

    def __post_init__(self) -> None:
        if self.start_ns is not None and self.end_ns is not None and self.end_ns < self.start_ns:
            raise ValueError(f'time range ends ({self.end_ns} ns) before it starts ({self.start_ns} ns)')

    def holds(self, stamp_ns: int) -> bool:
        return (self.start_ns is None or stamp_ns >= self.start_ns) and (self.end_ns is None or stamp_ns <= self.end_ns)


def replay_estimates(bag: str | Path, settings: Settings, pipeline: Pipeline, *,
                     span: TimeRange = TimeRange(), report: InputReport | None = None,
                     stopped: Callable[[], bool] = lambda: False
                     ) -> Iterator[tuple[StereoFrame, FrameEstimates, dict[str, float]]]:
    """Each frame of ``bag`` in ``span`` with ``pipeline``'s estimates of it and the loop's own stage times
    (ms: ``input_wait``, ``pipeline``), until the bag ends or ``stopped()`` (module docstring)."""
    pairing = settings.pairing
    frames_in = stereo_frames(bag, settings.rig, slop_ns=pairing.slop_ns, queue_size=pairing.queue_size,
                              jump_ns=pairing.jump_ns, pressure_topic=settings.pressure_topic,
                              **settings.pose_topics, pose=settings.pose, report=report,
                              images_from_ns=span.start_ns, images_to_ns=span.end_ns)
    # reading and png decoding overlap the pipeline; closed (its thread joined) on any exit
    with closing(prefetch((f for f in frames_in if span.holds(f.stamp_ns)), depth=4)) as ahead:
        following = next(ahead, None)
        while following is not None and not stopped():
            frame, clock = following, StageClock()
            try:
                with clock('input_wait'):
                    following, broken = next(ahead, None), None
            except BagReadError as exc:  # a bag that breaks off: this frame is still processed
                following, broken = None, exc
            with clock('pipeline'):  # the next frame's tracking starts at its end, while this one is written
                est = pipeline.process(frame, lookahead=following)
            yield frame, est, clock.ms
            if broken is not None:
                raise broken

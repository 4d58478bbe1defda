"""One task of a batch: replay one time chunk of one bag into a chunk file (runs in a worker; no Ray here).

The chunk's frames go through the same loop and pipeline as ``replay`` (``replay_loop``). Every frame
published by this chunk (stamped from its ``publish_ns``) is appended to ``frames.pkl`` as its
``FrameEstimates``, pickled (``chunk_merge`` encodes them once, for the whole bag, as ``replay`` does); the
last frame before ``publish_ns`` (the previous chunk's last, seen here at the end of the overlap) is kept as
the **handover** in ``handover.pkl`` (a :class:`Handover`), with every overlap frame's track pixels and the
landmarks' pixel step operators (``TrackAccumulator.pixel_steps``): ``chunk_merge`` continues there the
previous chunk's landmarks this one found again. A bag of one chunk gives its frames to a ``sink`` instead
(its output bag, no files).

A bag that breaks off ends the chunk there (said in ``ChunkResult.error``); any other failure is the task's
exception, which the runner turns into the bag's one-line reason.
"""
from __future__ import annotations

import pickle
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from ..bag.reader import BagReadError
from ..errors import WavyError
from ..frames import InputReport
from ..pipeline import FrameEstimates, Pipeline
from ..problem_log import problem_kind
from ..replay_loop import TimeRange, replay_estimates
from ..settings.settings import load_settings
from .plan import ChunkSpan

FRAMES_FILE, HANDOVER_FILE = 'frames.pkl', 'handover.pkl'
PROGRESS_EVERY = 10  # frames between two progress reports


@dataclass
class OverlapFrame:
    """One frame of a chunk's overlap: its ``stamp_ns``, the live landmarks' ``ids`` (N,), their track
    ``pixels`` (N, V, 2) and pixel step operators ``steps`` (N, V, 3, 2) float32 (NaN: no estimate)."""

    stamp_ns: int
    ids: np.ndarray
    pixels: np.ndarray
    steps: np.ndarray


@dataclass
class Handover:
    """What a chunk saw of its predecessor's frames: the ``frame`` at the boundary (the predecessor's last,
    as this chunk estimated it) and every measured ``overlap`` frame up to it, in order."""

    frame: FrameEstimates
    overlap: list[OverlapFrame] = field(default_factory=list)


@dataclass
class ChunkResult:
    """What a chunk did: frames replayed (from its publish time: the overlap's are the previous chunk's),
    measured, published (estimates), its problems' kinds with counts and first line, the wall time, ``error`` when the bag broke off and ``failure`` when
    the chunk could not be replayed at all."""

    index: int
    frames: int = 0
    published_frames: int = 0
    measured: int = 0
    estimates: int = 0
    seconds: float = 0.0
    problems: dict[str, tuple[int, str]] = field(default_factory=dict)
    error: str | None = None    # the bag broke off: the chunk ends there
    failure: str | None = None  # the chunk could not be replayed (one line): the bag fails


def run_chunk(bag: Path, params: Path, node: str | None, span: ChunkSpan, folder: Path | None,
              progress: Callable[[int], None] = lambda n: None, *,
              sink: Callable[[FrameEstimates], None] | None = None) -> ChunkResult:
    """Replay ``span`` of ``bag`` with the parameter file ``params`` into ``folder`` (module docstring);
    ``progress(n)`` is called with the frames done since its last call. ``sink``: each published frame
    is given to it instead (a bag in one chunk written straight into its output bag; ``folder`` None)."""
    import cv2  # one core per task: the pipeline's own threads overlap its stages
    cv2.setNumThreads(1)
    settings = load_settings(params, node_name=node)
    result, t0, pending = ChunkResult(span.index), time.perf_counter(), 0
    handover: FrameEstimates | None = None
    overlap: list[OverlapFrame] = []
    seen = InputReport()
    with ExitStack() as stack:
        pipeline = stack.enter_context(Pipeline(settings.rig, settings.pipeline))
        if sink is None:
            assert folder is not None, 'a chunk without a sink writes into its folder'
            folder.mkdir(parents=True, exist_ok=True)
            out = stack.enter_context((folder / FRAMES_FILE).open('wb'))
            sink = partial(pickle.dump, file=out, protocol=pickle.HIGHEST_PROTOCOL)
        try:
            for frame, est, _ in replay_estimates(bag, settings, pipeline, report=seen,
                                                  span=TimeRange(span.start_ns, span.end_ns)):
                if span.publish_ns is not None and frame.stamp_ns < span.publish_ns:
                    if not est.skipped:  # as the previous chunk writes its last frame, measured or not
                        handover = est
                    if est.measured and not est.skipped and pipeline.accumulator is not None:
                        steps = pipeline.accumulator.pixel_steps(est.track_ids).astype(np.float32)
                        overlap.append(OverlapFrame(est.stamp_ns, est.track_ids.copy(), est.track_pixels.copy(),
                                                    steps))
                    continue  # the overlap: the previous chunk's frames, counted there
                result.frames += 1
                pending += 1
                if pending >= PROGRESS_EVERY:
                    progress(pending)
                    pending = 0
                for line in est.problems:
                    _count(result, line)
                if est.skipped:
                    continue
                result.published_frames += 1
                result.measured += est.measured
                result.estimates += len(est)
                sink(est)
        except BagReadError as exc:
            result.error = f'input ended early: {exc}'
    for line in seen.problems:
        _count(result, line)
    if handover is not None and folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        with (folder / HANDOVER_FILE).open('wb') as fh:
            pickle.dump(Handover(handover, overlap), fh, protocol=pickle.HIGHEST_PROTOCOL)
    progress(pending)
    result.seconds = time.perf_counter() - t0
    return result


def run_chunk_safely(bag: Path, params: Path, node: str | None, span: ChunkSpan, folder: Path | None,
                     progress: Callable[[int], None] = lambda n: None, *,
                     sink: Callable[[FrameEstimates], None] | None = None) -> ChunkResult:
    """:func:`run_chunk`, any exception turned into ``ChunkResult.failure`` (one line: a bag that fails
    never stops the others)."""
    try:
        return run_chunk(bag, params, node, span, folder, progress, sink=sink)
    except WavyError as exc:
        return ChunkResult(span.index, failure=str(exc))
    except Exception as exc:  # a bug or a corrupt input met deep inside: said in one line, the batch goes on
        return ChunkResult(span.index, failure=f'{type(exc).__name__}: {exc}'.splitlines()[0])


def _count(result: ChunkResult, line: str) -> None:
    kind = problem_kind(line)
    n, first = result.problems.get(kind, (0, line))
    result.problems[kind] = (n + 1, first)

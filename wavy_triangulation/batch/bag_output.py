"""One bag's output of a batch: ``OUT/<name>/bag`` (a rosbag2 MCAP bag, the topics and bytes ``replay``
writes), its outcome and state. A bag of one chunk is replayed straight into it (``write_whole``, in the
chunk's task, as ``replay`` does); a bag of several chunks is merged from their files
(``write_bag``, a task of its own once every chunk is done).

A chunk that failed fails the bag (its reason, one line; nothing is written). A bag that broke off
keeps what was replayed (the bag stays in ``bag.partial`` when an earlier output is there) and fails
with the reason. The chunk folders are removed once the bag is written (they are the batch's own).
"""
from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

from ..bag.output_dir import remove_our_bag
from ..bag.writer import BagWriter
from ..errors import WavyError
from ..bag.output_frames import output_encoder, write_frame
from ..outputs.topics import INPUT_BAG_KEY, PARAMS_KEY
from ..pipeline import FrameEstimates
from ..settings.settings import Settings, load_settings
from .chunk_merge import MergeStats, merged_frames
from .chunk_task import ChunkResult, run_chunk_safely
from .plan import BagJob
from .summary import DONE, FAILED, BagOutcome, save_state

BAG_DIR = 'bag'
FLUSH_EVERY = 50  # frames between two MCAP chunk flushes (a killed batch leaves a readable bag)
CHUNKS_MARK = '.wavy_triangulation_chunks'  # in a folder of chunk files: the batch may remove it


def chunk_folder(scratch: Path, job: BagJob, index: int) -> Path:
    """Where chunk ``index`` of ``job`` writes (under the batch's scratch folder, marked as its own)."""
    folder = scratch / f'{job.name}-{job.key[:12]}'
    folder.mkdir(parents=True, exist_ok=True)
    (folder / CHUNKS_MARK).touch()
    return folder / str(index)


def remove_chunks(scratch: Path, job: BagJob) -> None:
    """The chunk files of ``job`` (only a folder the batch marked as its own)."""
    folder = scratch / f'{job.name}-{job.key[:12]}'
    if (folder / CHUNKS_MARK).is_file():
        shutil.rmtree(folder, ignore_errors=True)
    try:
        scratch.rmdir()  # only when empty: the last bag's
    except OSError:
        pass


def failed_outcome(job: BagJob, reason: str) -> BagOutcome:
    """``job`` failed before any chunk result, for ``reason`` (one line)."""
    return BagOutcome(job.name, str(job.path.resolve()), job.key, FAILED, chunks=len(job.chunks), reason=reason)


class _FrameSink:
    """Frames into ``out`` as ``replay`` writes them, the MCAP chunk flushed every ``FLUSH_EVERY`` frames (a
    killed batch leaves the bag readable up to there); ``written`` counts them."""

    def __init__(self, out: BagWriter, settings: Settings) -> None:
        self.out, self.written = out, 0
        self.encoder, self.cameras = output_encoder(settings), [c.name for c in settings.rig.cameras]

    def __call__(self, est: FrameEstimates) -> None:
        write_frame(self.out, est, self.encoder, self.cameras)
        self.written += 1
        if self.written % FLUSH_EVERY == 0:
            self.out.flush()


def _outcome(job: BagJob, results: list[ChunkResult]) -> BagOutcome:
    """The bag's outcome from its chunks' results: frames, task seconds, problems added up."""
    outcome = BagOutcome(job.name, str(job.path.resolve()), job.key, DONE, chunks=len(job.chunks),
                         frames=sum(r.frames for r in results), seconds=sum(r.seconds for r in results),
                         published_frames=sum(r.published_frames for r in results),
                         estimates=sum(r.estimates for r in results))
    for r in results:
        for kind, (n, first) in r.problems.items():
            have = outcome.problems.get(kind, [0, first])
            outcome.problems[kind] = [have[0] + n, have[1]]
    return outcome


def _why_failed(job: BagJob, outcome: BagOutcome, results: list[ChunkResult]) -> str | None:
    """The bag's one-line reason to fail: a chunk that failed, no frame with estimates, a bag broken off."""
    failures = [r.failure for r in results if r.failure]
    broken = next((r.error for r in results if r.error), None)
    if failures:
        return failures[0]
    if not any(r.published_frames for r in results):
        return broken or ('no stereo frame with estimates: ' + ('; '.join(f for _, f in outcome.problems.values())
                                                                 or 'no frame paired') + f' (replay {job.path} says more)')
    return broken


def write_whole(job: BagJob, *, params: Path, node: str | None, output: Path,
                progress: Callable[[int], None] = lambda n: None) -> BagOutcome:
    """A bag of one chunk replayed straight into its output bag, as ``replay`` writes it (no chunk files)."""
    settings = load_settings(params, node_name=node)
    try:
        writer = _writer(job, params, output)
        existed = writer.plan.final.exists()
        with writer as out:
            sink = _FrameSink(out, settings)
            result = run_chunk_safely(job.path, params, node, job.chunks[0], None, progress, sink=sink)
            outcome = _outcome(job, [result])
            reason = _why_failed(job, outcome, [result])
            if reason:
                out.incomplete()
    except WavyError as exc:
        outcome = failed_outcome(job, str(exc))
        save_state(output / job.name, outcome)
        return outcome
    if reason and not sink.written and (writer.location == writer.plan.staging or not existed):
        remove_our_bag(writer.location)  # an empty bag of this run's: nothing to keep
    else:
        outcome.output = str(writer.location)
    if reason:
        outcome.status, outcome.reason = FAILED, reason
    save_state(output / job.name, outcome)
    return outcome


def write_bag(job: BagJob, results: list[ChunkResult], *, params: Path, node: str | None, output: Path,
              scratch: Path) -> BagOutcome:
    """Merge ``job``'s chunk files (``results`` in chunk order) into its output bag (module docstring)."""
    outcome = _outcome(job, results)
    reason = _why_failed(job, outcome, results)
    try:  # a bag broken off keeps what its chunks replayed
        if not any(r.failure for r in results) and any(r.published_frames for r in results):
            _write(job, outcome, params=params, node=node, output=output, scratch=scratch,
                   broken=any(r.error for r in results))
    except WavyError as exc:
        reason = str(exc)
    finally:
        remove_chunks(scratch, job)
    if reason:
        outcome.status, outcome.reason = FAILED, reason
    save_state(output / job.name, outcome)
    return outcome


def _writer(job: BagJob, params: Path, output: Path) -> BagWriter:
    return BagWriter(output / job.name / BAG_DIR, overwrite=True, inputs=[job.path], command='replay-batch',
                     custom_data={INPUT_BAG_KEY: str(job.path.resolve()), PARAMS_KEY: str(params.resolve())})


def _write(job: BagJob, outcome: BagOutcome, *, params: Path, node: str | None, output: Path, scratch: Path,
           broken: bool) -> None:
    settings = load_settings(params, node_name=node)
    folders = [chunk_folder(scratch, job, k) for k in range(len(job.chunks))]
    stats = MergeStats()
    writer = _writer(job, params, output)
    with writer as out:
        sink = _FrameSink(out, settings)
        for est in merged_frames(folders, stats=stats):
            sink(est)
        if broken:
            out.incomplete()
    outcome.published_frames, outcome.estimates = stats.frames, stats.estimates
    outcome.continued = list(stats.continued)
    outcome.output = str(writer.location)

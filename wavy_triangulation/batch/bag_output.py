"""One bag's output of a batch, once its chunks are replayed: the merged frames into ``OUT/<name>/bag``
(a rosbag2 MCAP bag, the topics and bytes ``replay`` writes), its outcome, report and state.

A chunk that failed fails the bag (its reason, one line; nothing is written). A bag that broke off
keeps what was replayed (the bag stays in ``bag.partial`` when an earlier output is there) and fails
with the reason. The chunk folders are removed once the bag is written (they are the batch's own).
"""
from __future__ import annotations

import shutil
from pathlib import Path

from ..bag.writer import BagWriter
from ..errors import WavyError
from ..bag.output_frames import output_encoder, write_frame
from ..outputs.topics import INPUT_BAG_KEY, PARAMS_KEY
from ..settings.settings import load_settings
from .chunk_merge import MergeStats, merged_frames
from .chunk_task import ChunkResult
from .plan import BagJob
from .summary import DONE, FAILED, BagOutcome, save_state

BAG_DIR = 'bag'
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


def write_bag(job: BagJob, results: list[ChunkResult], *, params: Path, node: str | None, output: Path,
              scratch: Path) -> BagOutcome:
    """Merge ``job``'s chunk files (``results`` in chunk order) into its output bag (module docstring)."""
    outcome = BagOutcome(job.name, str(job.path.resolve()), job.key, DONE, chunks=len(job.chunks),
                         frames=sum(r.frames for r in results), seconds=sum(r.seconds for r in results))
    for r in results:
        for kind, (n, first) in r.problems.items():
            have = outcome.problems.get(kind, [0, first])
            outcome.problems[kind] = [have[0] + n, have[1]]
    failures = [r.failure for r in results if r.failure]
    broken = next((r.error for r in results if r.error), None)
    try:
        if failures:
            raise _Failed(failures[0])
        if not any(r.published_frames for r in results):
            raise _Failed(broken or 'no stereo frame with estimates: '
                          + ('; '.join(f for _, f in outcome.problems.values()) or 'no frame paired')
                          + f' (replay {job.path} says more)')
        _write(job, outcome, params=params, node=node, output=output, scratch=scratch, broken=broken)
        if broken:
            raise _Failed(broken)
    except _Failed as why:
        outcome.status, outcome.reason = FAILED, str(why)
    except WavyError as exc:
        outcome.status, outcome.reason = FAILED, str(exc)
    finally:
        remove_chunks(scratch, job)
    save_state(output / job.name, outcome)
    return outcome


class _Failed(Exception):
    pass


def _write(job: BagJob, outcome: BagOutcome, *, params: Path, node: str | None, output: Path, scratch: Path,
           broken: str | None) -> None:
    settings = load_settings(params, node_name=node)
    encoder, cameras = output_encoder(settings), [c.name for c in settings.rig.cameras]
    folders = [chunk_folder(scratch, job, k) for k in range(len(job.chunks))]
    stats = MergeStats()
    writer = BagWriter(output / job.name / BAG_DIR, overwrite=True, inputs=[job.path], command='replay-batch',
                       custom_data={INPUT_BAG_KEY: str(job.path.resolve()), PARAMS_KEY: str(params.resolve())})
    with writer as out:
        for n, est in enumerate(merged_frames(folders, min_frames=settings.pipeline.min_frames, stats=stats)):
            write_frame(out, est, encoder, cameras)
            if n % 50 == 49:
                out.flush()
        if broken:
            out.incomplete()
    outcome.published_frames, outcome.estimates = stats.frames, stats.estimates
    outcome.continued = list(stats.continued or [])
    outcome.output = str(writer.location)

"""``replay-batch`` on Ray: one task per bag (a bag of several chunks: one per chunk and a merge task);
resumable.

Ray, not a scheduler of ours: a local instance with ``workers`` CPUs (default: all cores), or an
existing cluster (``address``; its nodes need this package installed and must see the bags, the
parameter file and the output directory at the same paths, as for any file-based Ray job). Each task
takes one CPU (``cv2`` single-threaded; the pipeline's own threads overlap its stages within it).

A bag whose ``OUT/<name>/batch.json`` says done with the same content key (``plan.content_key``), its
output bag still there, is skipped. A failing bag (its chunk's exception, a worker that died) is listed
with its one-line reason; the others go on. One progress bar counts the frames of every bag, reported
by the tasks to a small actor and polled here.
"""
from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import ray

from ..progress import ProgressBar
from ..settings.settings import load_settings
from .bag_output import BAG_DIR, chunk_folder, failed_outcome, write_bag, write_whole
from .chunk_task import ChunkResult, run_chunk_safely
from .errors import BatchError
from .plan import BagJob, ChunkSpan, find_bags, plan_jobs
from .summary import DONE, FAILED, SKIPPED, BagOutcome, load_state, save_state, write_reports

SCRATCH = '.chunks'  # OUT/.chunks/: the chunks' files until their bag is written
POLL_S = 0.25
# A Ray worker imports numpy before this package can set OPENBLAS_NUM_THREADS, but Ray starts the
# workers of 1-CPU tasks with OMP_NUM_THREADS=1, which OpenBLAS reads too: BLAS is single-threaded as in
# ``replay`` (wavy_triangulation/__init__.py), so a bag replays to the same bytes in a task (tested). A
# runtime_env setting it would start a pool of workers of its own, one at a time (seconds lost per batch).


@dataclass(frozen=True)
class BatchOptions:
    """How to run a batch: ``output`` directory, parameter file ``params`` (its ``node``), local
    ``workers`` (None: all cores) or a cluster's ``address``, chunking (``chunk_s`` 0: one task per bag;
    ``overlap_s`` replayed before each later chunk), no progress bar when ``quiet``."""

    output: Path
    params: Path
    node: str | None = None
    workers: int | None = None
    address: str | None = None
    chunk_s: float = 300.0
    overlap_s: float = 3.0
    quiet: bool = False

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise BatchError(f'--workers must be >= 1, got {self.workers}')
        if self.workers is not None and self.address is not None:
            raise BatchError('--workers sizes a local Ray instance; with --ray-address the cluster has its own')


@dataclass
class BatchResult:
    """Every bag's outcome (in the order given), the batch's wall time and the summary's text."""

    outcomes: list[BagOutcome]
    wall_s: float
    summary: str

    @property
    def failed(self) -> list[BagOutcome]:
        return [o for o in self.outcomes if o.status == FAILED]

    @property
    def frames(self) -> int:
        return sum(o.frames for o in self.outcomes if o.status == DONE)


@ray.remote(num_cpus=0)
class _Progress:
    """Frames done, added to by the chunk tasks."""

    def __init__(self) -> None:
        self.done = 0

    def add(self, n: int) -> None:
        self.done += n

    def total(self) -> int:
        return self.done


@ray.remote(num_cpus=1, max_retries=0)
def _chunk(bag: Path, params: Path, node: str | None, span: ChunkSpan, folder: Path,
           progress: 'ray.actor.ActorHandle') -> ChunkResult:
    return run_chunk_safely(bag, params, node, span, folder,
                            lambda n: progress.add.remote(n) if n else None)  # type: ignore[attr-defined]


@ray.remote(num_cpus=1, max_retries=0)
def _whole(job: BagJob, params: Path, node: str | None, output: Path,
           progress: 'ray.actor.ActorHandle') -> BagOutcome:
    return write_whole(job, params=params, node=node, output=output,
                       progress=lambda n: progress.add.remote(n) if n else None)  # type: ignore[attr-defined]


@ray.remote(num_cpus=1, max_retries=0)
def _merge(job: BagJob, params: Path, node: str | None, output: Path, scratch: Path,
           *results: ChunkResult) -> BagOutcome:
    return write_bag(job, list(results), params=params, node=node, output=output, scratch=scratch)


def run_batch(paths: list[str | Path], options: BatchOptions, *, stream: TextIO | None = None,
              stopped: Callable[[], bool] = lambda: False) -> BatchResult:
    """Replay every bag at or under ``paths`` into ``options.output`` (module docstring); ``stopped()``
    true: the bags not finished are cancelled (their state is not saved: a re-run does them)."""
    stream = sys.stderr if stream is None else stream
    params = options.params.resolve()
    settings = load_settings(params, node_name=options.node)  # checked once, before any task
    output = options.output.resolve()
    jobs = plan_jobs(find_bags(paths), params, node=options.node, chunk_s=options.chunk_s,
                     overlap_s=options.overlap_s, image_topic=settings.rig.cameras[0].image_topic)
    for job in jobs:
        if output == job.path.resolve() or output.is_relative_to(job.path.resolve()):
            raise BatchError(f'--output {output} is inside the input bag {job.path}')
    _prepare_output(output)
    outcomes: dict[str, BagOutcome] = {}
    todo = []
    for job in jobs:
        if job.invalid is not None:
            outcomes[job.name] = failed_outcome(job, job.invalid)
            save_state(output / job.name, outcomes[job.name])
            continue
        before = load_state(output / job.name)
        if before is not None and before.key == job.key and before.status == DONE \
                and (output / job.name / BAG_DIR).is_dir():
            before.status = SKIPPED
            outcomes[job.name] = before
        else:
            todo.append(job)
    skipped = sum(o.status == SKIPPED for o in outcomes.values())
    if skipped:
        print(f'replay-batch: {skipped} of {len(jobs)} bags already done with these parameters, skipped',
              file=stream, flush=True)
    start = time.perf_counter()
    if todo:
        with _ray(options):
            outcomes.update(_run(todo, params, options, output, stream=stream, stopped=stopped))
    wall = time.perf_counter() - start
    ordered = [outcomes[j.name] for j in jobs if j.name in outcomes]
    return BatchResult(ordered, wall, write_reports(output, ordered, wall_s=wall))


def _prepare_output(output: Path) -> None:
    try:
        output.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BatchError(f'--output {output}: cannot create it: {exc.strerror}') from None
    if (output / 'metadata.yaml').exists():
        raise BatchError(f'--output {output} is a bag: give the directory the bags\' outputs go into')


def _run(todo: list[BagJob], params: Path, options: BatchOptions, output: Path, *, stream: TextIO,
         stopped: Callable[[], bool]) -> dict[str, BagOutcome]:
    scratch = output / SCRATCH
    progress = _Progress.remote()  # type: ignore[attr-defined]
    merges = {}
    for job in todo:
        if len(job.chunks) == 1:  # one task writes its output bag
            merges[_whole.remote(job, params, options.node, output, progress)] = job  # type: ignore[attr-defined]
            continue
        chunks = [_chunk.remote(job.path, params, options.node, span, chunk_folder(scratch, job, span.index),
                                progress) for span in job.chunks]  # type: ignore[attr-defined]
        merges[_merge.remote(job, params, options.node, output, scratch, *chunks)] = job  # type: ignore[attr-defined]
    outcomes: dict[str, BagOutcome] = {}
    total = sum(j.frames for j in todo)
    with ProgressBar(total or 1, 'replay-batch', enabled=not options.quiet and total > 0, stream=stream) as bar:
        pending = list(merges)
        while pending:
            if stopped():
                for ref in pending:
                    ray.cancel(ref, force=True)
                break
            ready, pending = ray.wait(pending, num_returns=len(pending), timeout=POLL_S)
            for ref in ready:
                job = merges[ref]
                outcomes[job.name] = _outcome(ref, job, output)
            done = ray.get(progress.total.remote())
            bar.update(min(done, total) - bar.done)
    return outcomes


def _outcome(ref: 'ray.ObjectRef', job: BagJob, output: Path) -> BagOutcome:
    """The merge task's outcome, or the bag failed with the task's one-line reason (a worker that died)."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayError as exc:
        cause = getattr(exc, 'cause', None) or exc
        line = (str(cause).strip().splitlines() or [''])[0]
        outcome = failed_outcome(job, f'{type(cause).__name__}: {line}'.rstrip(': '))
        save_state(output / job.name, outcome)
        return outcome


class _ray:
    """Connected to Ray for the ``with`` block: a new local instance (shut down after), an existing
    cluster (disconnected after) or the caller's connection (left as it is)."""

    def __init__(self, options: BatchOptions) -> None:
        self.options, self.ours = options, False

    def __enter__(self) -> '_ray':
        if ray.is_initialized():
            return self
        os.environ.setdefault('RAY_USAGE_STATS_ENABLED', '0')
        quiet = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
        try:
            if self.options.address is not None:
                ray.init(address=self.options.address, logging_level=logging.ERROR, log_to_driver=False)
            else:
                ray.init(num_cpus=self.options.workers or os.cpu_count() or 1, **quiet)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = self.options.address or 'a local instance'
            raise BatchError(f'cannot start Ray ({where}): {str(exc).strip().splitlines()[0]}') from None
        self.ours = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self.ours:
            ray.shutdown()


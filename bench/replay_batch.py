"""``replay-batch`` at scale: throughput on 2 local workers against one replay given one core, and the
accuracy of a chunked long bag against its unchunked replay (issue 18).

Scenes (rendered once into ``bench/out/cache``, ~12 min of 2 cores the first time): 8 pool bags of 75
frames at 640x480, each its own sea (``waves.seed`` 100..107), and one pool bag of 600 frames (20 s).

* **single**: ``replay`` of 2 of the 8 bags, each in its own process pinned to one core
  (``taskset``-like ``os.sched_setaffinity``), before the batch and again after it (the machine's load
  drifts); its rate is the one it prints (frames over the replay's time, the imports excluded: a Ray
  worker imports once for all its tasks too). Printed beside it (not the target): **side by side**, two
  other bags replayed at once, each pinned to its own core (what one replay per core by hand gives, with
  the machine as loaded as under the batch; a single replay's other core is idle), before and after.
* **batch**: ``run_batch`` of the 8 bags on a local Ray of 2 CPUs, started before the clock (a cluster
  exists before its jobs); total throughput = frames of every bag over the batch's wall time (planning,
  every task, merging and writing every output bag). Target: >= 0.9 x 2 x single.
* **chunked**: the 600-frame bag replayed in 2 chunks of 10 s with 3 s of overlap (and in 4 chunks of
  5 s, reported too), and unchunked; at the last frame the median relative error of the published
  points against the truth (and box coverage). Target: the 2-chunk median <= 1.1 x the unchunked one.
  A landmark the next chunk finds again is continued (its estimate carried over the tracks' pixel gap
  and joined with the previous chunk's: ``batch/chunk_merge.py``); the others are as young as their
  chunk and its overlap. Also printed: the landmarks continued per boundary and the box coverage at the
  end of the continued ones alone (their truth is the first chunk's birth), the lowest box coverage of a
  frame after the boundary (chunked and unchunked), and the time to read the last
  tenth of the long bag as a late chunk does (from its start time) against reading the bag up to there.

Prints a table, writes ``bench/out/replay_batch/`` (the outputs, replaced each run, and
``error_over_time.png``: each run's median error and box coverage per frame) and the JSON line.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _long_scenes import scene_bag  # noqa: E402
from _report import emit  # noqa: E402

from wavy_triangulation.report.ground_truth import error_table, true_points  # noqa: E402
from wavy_triangulation.report.output_bag import read_output_bag  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
OUT = REPO / 'bench' / 'out' / 'replay_batch'
BAGS, FRAMES, LONG = 8, 75, 600
WORKERS = 2
CHUNK_S, OVERLAP_S = 10.0, 3.0  # the target's chunking: 2 chunks, the overlap under a third of one
SHORT_CHUNK_S = 5.0  # and 4 chunks, reported beside it
_RATE = re.compile(r'replayed (\d+) frames in ([\d.]+) s')


def _replay_on(bag: Path, out: Path, core: int) -> subprocess.Popen:
    exe = Path(sys.executable).with_name('wavy-triangulation')
    return subprocess.Popen([str(exe), 'replay', str(bag), '--params', str(PARAMS), '--output', str(out), '--quiet'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: os.sched_setaffinity(0, {core}))


def _rate_of(run: subprocess.Popen) -> tuple[int, float]:
    stdout, stderr = run.communicate()
    assert run.returncode == 0, stderr
    found = _RATE.search(stdout)
    assert found, stdout
    return int(found.group(1)), float(found.group(2))


def single_core_replay(bag: Path, out: Path) -> tuple[int, float]:
    """(frames, seconds) as ``replay`` prints them, its process pinned to one core (the other idle)."""
    return _rate_of(_replay_on(bag, out, sorted(os.sched_getaffinity(0))[0]))


def side_by_side_replays(bags: list[Path], out: Path) -> list[tuple[int, float]]:
    """(frames, seconds) of one ``replay`` per core at once, each pinned to its core: what a user gets from
    one replay per core by hand (``taskset``), the machine as loaded as under the batch."""
    cores = sorted(os.sched_getaffinity(0))[:len(bags)]
    runs = [_replay_on(b, out / f'{b.name}_{c}', c) for b, c in zip(bags, cores)]
    return [_rate_of(r) for r in runs]


def worst_frame_coverage(output_bag: Path, truth: Path, after_s: float) -> float:
    """The lowest box coverage of a frame (with >= 20 points with a truth) from ``after_s`` s on."""
    frames = read_output_bag(output_bag)
    table = error_table(frames, true_points(frames, truth))
    worst = 1.0
    for stamp in frames.stamps_ns[frames.stamps_ns >= frames.stamps_ns[0] + int(after_s * 1e9)]:
        at = table.stamps_ns == stamp
        if at.sum() >= 20:
            worst = min(worst, float(table.inside[at].mean()))
    return worst


def error_at_end(output_bag: Path, truth: Path, boundary_s: float | None = None) -> tuple[float, float, int, float]:
    """(median relative error, box coverage, estimates) of the last frame's published points, and the box
    coverage there of the ids already published before ``boundary_s`` (s from the start: the first chunk's,
    continued; NaN without a boundary or none)."""
    frames = read_output_bag(output_bag)
    table = error_table(frames, true_points(frames, truth))
    last = table.stamps_ns == frames.stamps_ns[-1]
    old = np.nan
    if boundary_s is not None:
        early = np.isin(table.ids, table.ids[table.stamps_ns < frames.stamps_ns[0] + int(boundary_s * 1e9)])
        old = float(table.inside[last & early].mean()) if (last & early).any() else np.nan
    return float(np.median(table.relative[last])), float(table.inside[last].mean()), int(last.sum()), old


def plot(runs: dict[str, tuple[Path, list[float]]], truth: Path, path: Path) -> None:
    """Median relative error and box coverage per frame of each run (name -> (output bag, chunk boundaries
    in s)), the boundaries marked: ``path`` (png)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (ax_e, ax_c) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for (name, (bag, bounds)), colour in zip(runs.items(), ('k', 'tab:blue', 'tab:orange')):
        frames = read_output_bag(bag)
        table = error_table(frames, true_points(frames, truth))
        t = (frames.stamps_ns - frames.stamps_ns[0]) / 1e9
        med = np.full(len(t), np.nan)
        cov = np.full(len(t), np.nan)
        for k, stamp in enumerate(frames.stamps_ns):
            at = table.stamps_ns == stamp
            if at.sum() >= 10:
                med[k], cov[k] = np.median(table.relative[at]), table.inside[at].mean()
        ax_e.plot(t, med, color=colour, label=name, lw=1)
        ax_c.plot(t, cov, color=colour, lw=1)
        for b in bounds:
            ax_e.axvline(b, color=colour, ls=':', lw=0.8)
            ax_c.axvline(b, color=colour, ls=':', lw=0.8)
    ax_e.set_yscale('log')
    ax_e.set_ylabel('median relative error')
    ax_e.legend()
    ax_c.set_ylabel('box coverage')
    ax_c.set_xlabel('time in the bag (s); dotted: chunk boundaries')
    ax_c.set_ylim(0.5, 1.01)
    fig.suptitle('replay-batch: a 600-frame pool bag unchunked and in chunks (landmarks continued at each boundary)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def late_chunk_read(bag: Path) -> tuple[float, float]:
    """Seconds to read the last tenth of ``bag``'s messages as a late chunk does (``read_messages`` from its
    start time, the last CameraInfo and pressure before it kept) and by reading the whole bag to skip to it
    (best of 3 each; nothing decoded past the CDR)."""
    from wavy_triangulation.bag.reader import read_messages
    from wavy_triangulation.settings.settings import load_settings
    rig = load_settings(PARAMS).rig
    topics = [t for c in rig.cameras for t in (c.image_topic, c.image_topic + '/compressed', c.camera_info_topic)]
    stamps = [m.log_time_ns for m in read_messages(bag, topics=[rig.cameras[0].image_topic + '/compressed'])]
    start = stamps[int(0.9 * len(stamps))]
    latest = [c.camera_info_topic for c in rig.cameras]

    def best(read) -> float:
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            n = sum(1 for m in read() if m.log_time_ns >= start)
            times.append(time.perf_counter() - t0)
        assert n > 0
        return min(times)
    return (best(lambda: read_messages(bag, topics=topics, start_ns=start, latest=latest)),
            best(lambda: read_messages(bag, topics=topics)))


def main() -> None:
    import ray

    from wavy_triangulation.batch.runner import BatchOptions, run_batch

    bags = [scene_bag('pool', FRAMES, workers=2, wave_seed=100 + k) for k in range(BAGS)]
    long_bag = scene_bag('pool', LONG, workers=2)
    if OUT.exists():
        shutil.rmtree(OUT)  # the bench's own outputs: a fresh batch each run (else it skips every bag)
    OUT.mkdir(parents=True)

    seek_s, scan_s = late_chunk_read(long_bag)
    print(f'the last tenth of the {LONG}-frame bag read from its start time: {seek_s:.2f} s; '
          f'by reading the bag from its beginning: {scan_s:.2f} s')
    singles = [single_core_replay(b, OUT / 'single' / f'{b.name}_before') for b in bags[:2]]
    pairs = side_by_side_replays(bags[2:4], OUT / 'side_by_side')

    os.environ.setdefault('RAY_USAGE_STATS_ENABLED', '0')
    ray.init(num_cpus=WORKERS, include_dashboard=False, log_to_driver=False, logging_level='ERROR')
    try:
        opts = dict(params=PARAMS, quiet=False)
        batch = run_batch(bags, BatchOptions(output=OUT / 'batch', chunk_s=0.0, **opts))
        print(batch.summary)
        assert not batch.failed, [o.reason for o in batch.failed]
        batch_rate = batch.frames / batch.wall_s
        # and after the batch: a shared machine's load drifts; the mean of the runs before and after
        singles += [single_core_replay(b, OUT / 'single' / f'{b.name}_after') for b in bags[:2]]
        pairs += side_by_side_replays(bags[2:4], OUT / 'side_by_side_after')
        single_rate = sum(f for f, _ in singles) / sum(s for _, s in singles)
        side_rate = sum(f for f, _ in pairs) / sum(s for _, s in pairs)  # per replay, both cores busy
        print(f'single replay, one core: {single_rate:.1f} pairs/s '
              f'({", ".join(f"{f} in {s:.1f} s" for f, s in singles)}: 2 bags before the batch, 2 after); '
              f'one replay per core side by side: {side_rate:.1f} pairs/s each')
        whole = run_batch([long_bag], BatchOptions(output=OUT / 'whole', chunk_s=0.0, **opts))
        chunked = run_batch([long_bag], BatchOptions(output=OUT / 'chunked', chunk_s=CHUNK_S, overlap_s=OVERLAP_S,
                                                     **opts))
        print(chunked.summary)
        short = run_batch([long_bag], BatchOptions(output=OUT / 'chunked_short', chunk_s=SHORT_CHUNK_S,
                                                   overlap_s=OVERLAP_S, **opts))
    finally:
        ray.shutdown()
    (w,), (c,), (c4,) = whole.outcomes, chunked.outcomes, short.outcomes
    assert w.status == c.status == c4.status == 'done', (w.reason, c.reason, c4.reason)
    truth = long_bag / 'ground_truth.json'
    err_w, cov_w, n_w, _ = error_at_end(Path(w.output), truth)
    err_c, cov_c, n_c, old_c = error_at_end(Path(c.output), truth, CHUNK_S)
    err_4, cov_4, n_4, _ = error_at_end(Path(c4.output), truth)
    worst_w, worst_c = (worst_frame_coverage(Path(o.output), truth, CHUNK_S) for o in (w, c))
    plot({'unchunked': (Path(w.output), []),
          f'{c.chunks} chunks of {CHUNK_S:g} s': (Path(c.output), [CHUNK_S * k for k in range(1, c.chunks)]),
          f'{c4.chunks} chunks of {SHORT_CHUNK_S:g} s': (Path(c4.output),
                                                         [SHORT_CHUNK_S * k for k in range(1, c4.chunks)])},
         truth, OUT / 'error_over_time.png')
    print(f'wrote {OUT / "error_over_time.png"}')
    ratio = batch_rate / (WORKERS * single_rate)
    side_ratio = batch_rate / (WORKERS * side_rate)
    print(f'batch of {BAGS} bags on {WORKERS} workers: {batch_rate:.1f} pairs/s = {ratio:.2f} x {WORKERS} x single '
          f'({side_ratio:.2f} x {WORKERS} x a replay per core side by side)')
    print(f'{LONG}-frame bag at its last frame: unchunked median {err_w:.4f} ({n_w} points, coverage {cov_w:.2f}); '
          f'{c.chunks} chunks median {err_c:.4f} ({n_c} points, coverage {cov_c:.2f}; of the first chunk\'s '
          f'landmarks continued {old_c:.2f}); continued {c.continued}; '
          f'chunked wall {chunked.wall_s:.1f} s vs {whole.wall_s:.1f} s')
    print(f'  lowest box coverage of a frame after the boundary: {worst_c:.3f} chunked, {worst_w:.3f} unchunked')
    print(f'  {c4.chunks} chunks: median {err_4:.4f} ({n_4} points, coverage {cov_4:.2f}); continued {c4.continued}')
    emit('replay_batch', {
        'single_core_pairs_per_s': single_rate, 'batch_pairs_per_s': batch_rate, 'throughput_ratio': ratio,
        'side_by_side_pairs_per_s': side_rate, 'throughput_ratio_to_side_by_side': side_ratio,
        'batch_wall_s': batch.wall_s, 'unchunked_median_error_at_end': err_w, 'chunked_median_error_at_end': err_c,
        'chunked_over_unchunked_error': err_c / err_w, 'unchunked_coverage_at_end': cov_w,
        'chunked_coverage_at_end': cov_c, 'chunked_continued_coverage_at_end': old_c,
        'chunked_worst_frame_coverage_after_boundary': worst_c, 'unchunked_worst_frame_coverage_after_boundary': worst_w, 'chunks': c.chunks, 'continued_min': min(c.continued or [0]),
        'four_chunks_median_error_at_end': err_4, 'four_chunks_over_unchunked_error': err_4 / err_w,
        'four_chunks_coverage_at_end': cov_4,
        'long_whole_wall_s': whole.wall_s, 'long_chunked_wall_s': chunked.wall_s,
        'late_chunk_read_s': seek_s, 'late_chunk_read_by_scanning_s': scan_s,
    }, {
        'batch_over_2x_single_core': (ratio, '>=', 0.9),
        'chunked_over_unchunked_median_error': (err_c / err_w, '<=', 1.1),
    })


if __name__ == '__main__':
    main()

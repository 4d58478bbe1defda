"""Replay throughput at 640x480 and where its CPU goes per pair (issue 18).

``wavy-triangulation replay --profile`` (each in a fresh process, as a user runs it; best of 3 for
the rate, which is the CLI's own figure: bag opening and the first births included) on
* ``pool_bag``: the shipped ``bags/pool`` (30 frames, 1 s: the first frame's full birth round and
  the set-up are ~0.2 s of it, a large share of so short a bag), the issue's static-rig figure;
* ``steady_png``: the same scenario over 150 frames (5 s), png as recorded (``simulate pool
  --frames 150``, rendered once into bench/out/cache, ~2 min); ``steady_raw``: the same frames as
  raw ``sensor_msgs/Image`` (what a camera driver publishes; no png decoding);
  ``steady_png_220_tracks``: the png bag with ``max_tracks`` 220 (the pool config keeps up to 300);
* ``moving``: the heaving, rolling ``buoy`` scene (``bench/moving_rig.py``) over 150 frames at
  640x480 (``_long_scenes.scene_bag``, rendered once with its held-still twin, ~2 min each), with
  ``moving_rig``'s parameter file: ``config/pool_rig.yaml`` with the still bag's Sigma_x and lag-1
  and the buoy's pose source (IMU attitude, pressure depth).
* ``steady_raw_numpy``, ``moving_numpy``: those bags with the compiled kernels' numpy references
  (``WAVY_TRIANGULATION_KERNELS=numpy``), and ``<bag>_kernels_speedup``, the kernels' rate over theirs.
Per bag, the numbers of the fastest of the 3 runs:
* ``<bag>_pairs_per_s``: stereo pairs per second of wall time (the CLI's figure);
* ``<bag>_tracks_per_frame``: mean live tracks (landmarks) per frame of the output bag;
* from the ``--profile`` table (printed whole per bag): ``<bag>_wall_ms_per_pair`` and
  ``<bag>_cpu_ms_per_pair`` (every thread of the process), ``<bag>_cores_busy``, each top-level
  stage's wall ms per pair in the frame loop's thread (``<bag>_<stage>_ms_per_pair``: input_wait,
  pipeline, write), and each thread's CPU ms per pair (``<bag>_<thread>_thread_ms_per_pair``;
  ``<bag>_main_thread_ms_per_pair`` is the frame loop's).
Targets (issue 18, this 2-core machine): ``pool_bag`` and ``moving`` >= 60 pairs/s with >= 200
tracks per frame.

Run: python bench/replay_speed.py
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _crlb import measured_statistics  # noqa: E402
from _long_scenes import scene_bag  # noqa: E402
from _report import emit  # noqa: E402
from moving_rig import POSE_SOURCE  # noqa: E402

from wavy_triangulation.frames.image_decode import decode_image  # noqa: E402
from wavy_triangulation.bag.reader import read_messages  # noqa: E402
from wavy_triangulation.bag.writer import BagWriter, raw_image  # noqa: E402
from wavy_triangulation.param_file_edit import set_parameters  # noqa: E402
from wavy_triangulation.report.output_bag import read_output_bag  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
CACHE = REPO / 'bench' / 'out' / 'cache'
OUT = REPO / 'bench' / 'out' / 'replay_speed'
FRAMES = 150
SIZE = (640, 480)
MOVING_SCENE = 'buoy'
RUNS = 3
_HEADER = re.compile(r'profile over (\d+) pairs, ([\d.]+) ms wall and ([\d.]+) ms CPU per pair '
                     r'\(([\d.]+) cores busy\)')
_ROW = re.compile(r'^( {2,})(\S.*?)\s+(-?[\d.]+)$')


@dataclass
class Profile:
    """One ``replay --profile`` table: per pair, wall and CPU ms, stages (wall) and threads (CPU)."""

    pairs: int = 0
    wall_ms: float = float('nan')
    cpu_ms: float = float('nan')
    cores_busy: float = float('nan')
    stages: list[tuple[str, int, float]] = field(default_factory=list)  # (name, depth, ms per pair)
    threads: dict[str, float] = field(default_factory=dict)  # name -> CPU ms per pair


@dataclass
class Replay:
    """The fastest of a bag's runs: its rate and profile, with the output's tracks per frame."""

    pairs_per_s: float
    tracks_per_frame: float
    profile: Profile
    seconds: float  # wall time of all the runs, process start-up included


def parse_profile(stdout: str) -> Profile:
    """The ``--profile`` table of a replay's stdout (an empty Profile if it printed none)."""
    prof, section = Profile(), None
    for line in stdout.splitlines():
        head = _HEADER.search(line)
        if head:
            prof.pairs, prof.wall_ms, prof.cpu_ms, prof.cores_busy = (int(head.group(1)), *map(float, head.groups()[1:]))
            section = None
        elif line.startswith('stage '):
            section = 'stage'
        elif line.startswith('thread '):
            section = 'thread'
        elif (row := _ROW.match(line)) and section is not None:
            indent, name, value = row.groups()
            if section == 'stage':
                prof.stages.append((name, (len(indent) - 2) // 2, float(value)))
            else:
                prof.threads[name] = float(value)
        else:
            section = None
    return prof


def _long_bags() -> tuple[Path, Path]:
    """The 150-frame pool bag (png, rendered once) and its raw-image copy."""
    png, raw = CACHE / f'pool{FRAMES}', CACHE / f'pool{FRAMES}_raw'
    if not (png / 'metadata.yaml').exists():
        subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', 'simulate', 'pool', '--output', str(png),
                        '--frames', str(FRAMES), '--overwrite'], check=True)
    if not (raw / 'metadata.yaml').exists():
        with BagWriter(raw, overwrite=True) as out:
            for m in read_messages(png):
                if m.topic.endswith('/compressed'):
                    topic = m.topic[:-len('/compressed')]
                    out.write(topic, m.log_time_ns, raw_image(decode_image(m.message), m.log_time_ns,
                                                              m.message.header.frame_id))
                else:
                    out.write(m.topic, m.log_time_ns, m.message)
    return png, raw


def moving_parameters(raw_still: dict) -> Path:
    """``bench/moving_rig.py``'s moving-run parameter file (``parameter_file(scene, raw_still, 'moving')``),
    written here so a concurrent ``moving_rig`` run's files are left alone."""
    sigma, rho = measured_statistics(raw_still)
    values: dict[str, object] = {f'{name}.distortion.covariance': [float(x) for x in sigma[v].reshape(-1)]
                                 for v, name in enumerate(raw_still['views'])}
    values['distortion.lag1'] = float(rho[1])
    values.update(POSE_SOURCE[MOVING_SCENE])
    path = OUT / f'{MOVING_SCENE}_moving_params.yaml'
    path.write_text(set_parameters(PARAMS.read_text(), values))
    return path


def _moving_bag() -> tuple[Path, Path]:
    """The moving-rig bag at 640x480 and its parameter file (rendering both bags the first time)."""
    bag = scene_bag(MOVING_SCENE, FRAMES, size=SIZE, workers=2)
    still = scene_bag(MOVING_SCENE, FRAMES, size=SIZE, workers=2, still=True)
    return bag, moving_parameters(json.loads((still / 'ground_truth.json').read_text()))


def _replay(bag: Path, params: Path, name: str, kernels: str = 'compiled') -> Replay:
    """The fastest of ``RUNS`` profiled replays, each in a fresh process, and the output's tracks per frame;
    ``kernels`` ``numpy``: with the compiled kernels' numpy references (``WAVY_TRIANGULATION_KERNELS``)."""
    best: tuple[float, Profile] | None = None
    out, start = OUT / name, time.perf_counter()
    env = {**os.environ, 'WAVY_TRIANGULATION_KERNELS': kernels}
    for _ in range(RUNS):
        run = subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', 'replay', str(bag), '--params',
                              str(params), '--output', str(out), '--quiet', '--overwrite', '--profile'],
                             capture_output=True, text=True, check=True, env=env)
        rate = float(re.search(r'\(([\d.]+) pairs/s\)', run.stdout).group(1))
        if best is None or rate > best[0]:
            best = (rate, parse_profile(run.stdout))
        time.sleep(0.5)
    seconds = time.perf_counter() - start
    tracks = read_output_bag(out).tracks
    return Replay(best[0], float(np.mean([len(t) for t in tracks.values()])), best[1], seconds)


def _key(name: str) -> str:
    """A thread or stage name as a metric-name part."""
    return re.sub(r'[^0-9a-z]+', '_', name.lower()).strip('_')


def replay_metrics(name: str, r: Replay) -> dict[str, float]:
    """The metrics of one bag (module docstring)."""
    p = r.profile
    m = {f'{name}_pairs_per_s': r.pairs_per_s, f'{name}_tracks_per_frame': r.tracks_per_frame,
         f'{name}_wall_ms_per_pair': p.wall_ms, f'{name}_cpu_ms_per_pair': p.cpu_ms,
         f'{name}_cores_busy': p.cores_busy,
         f'{name}_main_thread_ms_per_pair': p.threads.get('MainThread', float('nan'))}
    m.update({f'{name}_{_key(stage)}_ms_per_pair': ms for stage, depth, ms in p.stages if depth == 0})
    m.update({f'{name}_{_key(t)}_thread_ms_per_pair': ms for t, ms in p.threads.items() if t != 'MainThread'})
    return m


def print_replay(name: str, r: Replay) -> None:
    """The bag's rate, tracks and its fastest run's profile table."""
    p = r.profile
    print(f'{name}: {r.pairs_per_s:.1f} pairs/s (best of {RUNS}, {r.seconds:.0f} s for the runs), '
          f'{r.tracks_per_frame:.0f} tracks per frame; profile of that run over {p.pairs} pairs: '
          f'{p.wall_ms:.1f} ms wall, {p.cpu_ms:.1f} ms CPU per pair ({p.cores_busy:.2f} cores busy)')
    print('  stage (wall, frame thread)        ms/pair')
    for stage, depth, ms in p.stages:
        print(f'    {"  " * depth}{stage:<{30 - 2 * depth}s}{ms:8.2f}')
    print('  thread (CPU)                      ms/pair')
    for thread, ms in p.threads.items():
        print(f'    {thread:<30s}{ms:8.2f}')


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    png, raw = _long_bags()
    moving, moving_params = _moving_bag()
    capped = OUT / 'pool_rig_220.yaml'
    capped.write_text(PARAMS.read_text().replace('    frame_id: rig\n', '    frame_id: rig\n    max_tracks: 220\n', 1))
    metrics: dict[str, float] = {}
    for name, bag, params, kernels in (('pool_bag', REPO / 'bags' / 'pool', PARAMS, 'compiled'),
                                       ('steady_png', png, PARAMS, 'compiled'),
                                       ('steady_raw', raw, PARAMS, 'compiled'),
                                       ('steady_raw_numpy', raw, PARAMS, 'numpy'),
                                       ('steady_png_220_tracks', png, capped, 'compiled'),
                                       ('moving', moving, moving_params, 'compiled'),
                                       ('moving_numpy', moving, moving_params, 'numpy')):
        result = _replay(bag, params, name, kernels)
        print_replay(name, result)
        metrics.update(replay_metrics(name, result))
    for name in ('steady_raw', 'moving'):
        metrics[f'{name}_kernels_speedup'] = metrics[f'{name}_pairs_per_s'] / metrics[f'{name}_numpy_pairs_per_s']
    for k, v in metrics.items():
        print(f'{k}: {v:.4g}')
    emit('replay_speed', metrics, {
        'pool_bag_pairs_per_s': (metrics['pool_bag_pairs_per_s'], '>=', 60.0),
        'pool_bag_tracks_per_frame': (metrics['pool_bag_tracks_per_frame'], '>=', 200.0),
        'moving_pairs_per_s': (metrics['moving_pairs_per_s'], '>=', 60.0),
        'moving_tracks_per_frame': (metrics['moving_tracks_per_frame'], '>=', 200.0)})


if __name__ == '__main__':
    main()

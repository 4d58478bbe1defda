"""Replay throughput: the shipped 30-frame pool bag and the steady state of a 150-frame one.

``wavy-triangulation replay`` wall time (best of 3, as the CLI reports it: bag opening and the
first births included) on
* ``bags/pool`` (30 frames, 1 s: the first frame's full birth round and the set-up are ~0.2 s of
  it, a large share of so short a bag), the issue's figure;
* the same scenario over 150 frames (5 s), png as recorded (``simulate pool --frames 150``,
  rendered once into bench/out/cache, ~2 min), and the same frames as raw ``sensor_msgs/Image``
  (what a camera driver publishes; no png decoding, ~5.7 ms of CPU per stereo pair here);
* the 150-frame png bag with ``max_tracks`` 220 (the issue asks for >= 200 tracks; the pool
  config keeps up to 300).
Mean live tracks per frame from each output bag. Target (issue 6): >= 60 pairs/s with >= 200
tracks on the pool bag.

Run: python bench/replay_speed.py
"""
from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from wavy_triangulation.frames.image_decode import decode_image  # noqa: E402
from wavy_triangulation.bag.reader import read_messages  # noqa: E402
from wavy_triangulation.bag.writer import BagWriter, raw_image  # noqa: E402
from wavy_triangulation.report.output_bag import read_output_bag  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
CACHE = REPO / 'bench' / 'out' / 'cache'
OUT = REPO / 'bench' / 'out' / 'replay_speed'
FRAMES = 150


def _long_bags() -> tuple[Path, Path]:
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


def _replay(bag: Path, params: Path, name: str) -> tuple[float, float]:
    """Best pairs/s of 3 runs (each in a fresh process, as a user runs it) and tracks per frame."""
    best, out = 0.0, OUT / name
    for _ in range(3):
        run = subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', 'replay', str(bag), '--params',
                              str(params), '--output', str(out), '--quiet', '--overwrite'], capture_output=True,
                             text=True, check=True)
        best = max(best, float(re.search(r'\(([\d.]+) pairs/s\)', run.stdout).group(1)))
        time.sleep(0.5)
    tracks = read_output_bag(out).tracks
    return best, float(np.mean([len(t) for t in tracks.values()]))


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    png, raw = _long_bags()
    capped = OUT / 'pool_rig_220.yaml'
    capped.write_text(PARAMS.read_text().replace('    frame_id: rig\n', '    frame_id: rig\n    max_tracks: 220\n', 1))
    metrics = {}
    for name, bag, params in (('pool_bag', REPO / 'bags' / 'pool', PARAMS), ('steady_png', png, PARAMS),
                              ('steady_raw', raw, PARAMS), ('steady_png_220_tracks', png, capped)):
        rate, tracks = _replay(bag, params, name)
        metrics[f'{name}_pairs_per_s'], metrics[f'{name}_tracks_per_frame'] = rate, tracks
    for k, v in metrics.items():
        print(f'{k}: {v:.4g}')
    emit('replay_speed', metrics, {
        'pool_bag_pairs_per_s': (metrics['pool_bag_pairs_per_s'], '>=', 60.0),
        'pool_bag_tracks_per_frame': (metrics['pool_bag_tracks_per_frame'], '>=', 200.0)})


if __name__ == '__main__':
    main()

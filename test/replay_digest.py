"""Digests of a replay's estimates (points, boxes, track pixels), read raw with rosbags.

The golden digests in ``test/data/replay_golden.json`` are ``replay`` of the shipped bags, last
regenerated for the landmarks of issue 15 (which change the estimates on purpose); a refactor must
leave them unchanged.
Regenerate them only for a change that is meant to alter the estimates:
``python test/replay_digest.py`` (writes the file and says so).
"""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from rosbags.rosbag2 import Reader

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / 'test' / 'data' / 'replay_golden.json'
BAGS = ('pool', 'static')
TOPICS = ('/wavy_triangulation/points', '/wavy_triangulation/boxes', '/wavy_triangulation/track_pixels')


def digests(output_bag: Path) -> dict[str, dict[str, object]]:
    """Per estimate topic: message count and the sha256 of every message's CDR bytes, in log order."""
    out: dict[str, dict[str, object]] = {}
    with Reader(output_bag) as reader:
        for topic in TOPICS:
            conns = [c for c in reader.connections if c.topic == topic]
            h, n = hashlib.sha256(), 0
            for _, stamp, raw in reader.messages(connections=conns):
                h.update(stamp.to_bytes(8, 'little'))
                h.update(bytes(raw))
                n += 1
            out[topic] = {'messages': n, 'sha256': h.hexdigest()}
    return out


def replay_digests(bag: str, workdir: Path) -> dict[str, dict[str, object]]:
    """Run ``wavy-triangulation replay`` on ``bags/<bag>`` with the shipped rig and digest its output."""
    out = workdir / f'{bag}_out'
    subprocess.run([str(Path(sys.executable).with_name('wavy-triangulation')), 'replay', str(REPO / 'bags' / bag), '--params',
                    str(REPO / 'config' / 'pool_rig.yaml'), '--output', str(out), '--quiet'],
                   check=True, capture_output=True, text=True)
    return digests(out)


if __name__ == '__main__':
    with tempfile.TemporaryDirectory() as tmp:
        golden = {bag: replay_digests(bag, Path(tmp)) for bag in BAGS}
    GOLDEN.write_text(json.dumps(golden, indent=2, sort_keys=True) + '\n')
    print(f'wrote {GOLDEN}')

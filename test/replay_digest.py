"""Digests of a replay's estimates (points, boxes, track pixels), read raw with rosbags.

The golden digests in ``test/data/replay_golden.json`` are ``replay`` of the shipped bags, last
regenerated for the landmarks of issue 15 (which change the estimates on purpose); a refactor must
leave them unchanged.

They are kept per kind of machine: numpy and OpenCV pick their SIMD kernels by CPU at run time
(``numpy._core._multiarray_umath.__cpu_dispatch__``, ``cv2.getCPUFeaturesLine()``), and their last bits
differ between kernels, so the same code replays to other bytes on another CPU (an AVX-512 EPYC gave
other digests than the machine the first variant was taken on, for the same commit). The test passes
when the digests equal one recorded variant.

* ``python test/replay_digest.py --add``: record this machine's digests as one more variant. Only for
  code whose digests still match a recorded variant on a machine of that kind (a refactor), never to
  make a changed estimate pass.
* ``python test/replay_digest.py --replace``: a change meant to alter the estimates: this machine's
  digests become the only variant (the others are dropped; add them again from those machines).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from rosbags.rosbag2 import Reader

from wavy_triangulation.param_file_edit import set_parameters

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
    """Run ``wavy-triangulation replay`` on ``bags/<bag>`` with the shipped rig and digest its output.

    With ``distortion.online: false``: the digests hold the estimators and the front end with the
    parameter file's Sigma_x, bit for bit, on every kind of machine recorded (the online statistics add
    nothing the estimators do not already do with a given Sigma_x, and have tests of their own against
    the truth: test/test_pipeline_online_distortion.py, test/estimation/test_online_distortion.py)."""
    out = workdir / f'{bag}_out'
    params = workdir / 'pool_rig_fixed_sigma.yaml'
    params.write_text(set_parameters((REPO / 'config' / 'pool_rig.yaml').read_text(), {'distortion.online': False}))
    subprocess.run([str(Path(sys.executable).with_name('wavy-triangulation')), 'replay', str(REPO / 'bags' / bag), '--params',
                    str(params), '--output', str(out), '--quiet'],
                   check=True, capture_output=True, text=True)
    return digests(out)


def machine() -> str:
    """The SIMD kernels numpy and OpenCV dispatch to here: what the digests' last bits depend on."""
    import cv2
    import numpy as np
    found = [k for k, on in np._core._multiarray_umath.__cpu_features__.items() if on]
    return f'numpy {np.__version__} {" ".join(sorted(found))}; opencv {cv2.__version__} {cv2.getCPUFeaturesLine()}'


def golden_variants() -> list[dict[str, object]]:
    """The recorded variants: each ``{'machine': str, <bag>: digests, ...}``."""
    return json.loads(GOLDEN.read_text())['variants']


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument('--add', action='store_true', help="add this machine's digests as a variant")
    mode.add_argument('--replace', action='store_true', help="this machine's digests become the only variant")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        variant: dict[str, object] = {'machine': machine(), **{bag: replay_digests(bag, Path(tmp)) for bag in BAGS}}
    known = [] if args.replace or not GOLDEN.exists() else golden_variants()
    same = [v for v in known if all(v[b] == variant[b] for b in BAGS)]
    if same:
        print(f'{GOLDEN}: these digests are recorded already (variant of {same[0]["machine"]}); nothing written')
        return
    GOLDEN.write_text(json.dumps({'variants': known + [variant]}, indent=2, sort_keys=True) + '\n')
    print(f'wrote {GOLDEN}: {len(known) + 1} variant(s)')


if __name__ == '__main__':
    main()

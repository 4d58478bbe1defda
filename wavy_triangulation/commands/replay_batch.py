"""Replay many bags (a fleet's recordings) in parallel on Ray, each as `replay` would, resumable.

Each BAG_OR_DIR is a bag (rosbag2 directory, .mcap or .db3) or a directory searched for bags. Every bag
gets OUTPUT/<name>/bag (the output bag `replay` writes: same topics, same bytes), OUTPUT/<name>/report.md
and OUTPUT/<name>/batch.json; OUTPUT/summary.md has the table over all bags (bags, frames, points,
throughput, problems), also printed.

A bag longer than 1.5 x --chunk-s is split into time chunks, replayed in parallel: each later chunk is
replayed from --overlap-s before its start (its tracks and landmarks settle there; nothing of the overlap
is published); its landmarks get new ids (each report says how many of the previous chunk's it found
again). Use --chunk-s 0 to keep every landmark's id over the whole bag.

A bag done by an earlier run with the same content (its files' sizes, beginnings and ends) and the same
parameters is skipped. A bag that fails is listed with its one-line reason; the others go on (exit 2
when any failed). Ctrl-C cancels the bags not finished; the finished ones are kept and skipped next time.

Ray runs locally on all cores by default (--workers N: N), or on an existing cluster (--ray-address;
every node needs wavy_triangulation installed and the same paths to the bags, the parameter file and
OUTPUT). Ray is an optional extra: pip install -e '.[cluster]'.

example:
  wavy-triangulation replay-batch bags/ --params config/pool_rig.yaml --output /tmp/fleet --workers 2
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import WavyError
from ..stop import GracefulStop

INSTALL_HINT = "replay-batch needs Ray: pip install -e '.[cluster]' (or pip install ray==2.61.0)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bags', nargs='+', metavar='BAG_OR_DIR', help='bags, or directories holding bags')
    parser.add_argument('--params', required=True, help='ROS 2 parameter file (rig and pipeline)')
    parser.add_argument('--output', required=True, help='directory of the outputs (one folder per bag)')
    parser.add_argument('--node', default=None, help='node name in the parameter file (default: the only one)')
    parser.add_argument('--workers', type=int, default=None, help='CPUs of the local Ray instance (default: all)')
    parser.add_argument('--ray-address', default=None, help='address of an existing Ray cluster (e.g. ray://head:10001)')
    parser.add_argument('--chunk-s', type=float, default=300.0,
                        help='split bags longer than 1.5 x this into chunks of this many seconds (0: never)')
    parser.add_argument('--overlap-s', type=float, default=3.0,
                        help='seconds replayed before each later chunk, where its landmarks settle')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')


def run(args: argparse.Namespace) -> int:
    try:
        from ..batch.runner import BatchOptions, run_batch
    except ModuleNotFoundError as exc:
        if exc.name != 'ray' and not str(exc.name).startswith('ray.'):
            raise
        raise WavyError(INSTALL_HINT) from None
    options = BatchOptions(output=Path(args.output), params=Path(args.params), node=args.node,
                           workers=args.workers, address=args.ray_address, chunk_s=args.chunk_s,
                           overlap_s=args.overlap_s, quiet=args.quiet)
    with GracefulStop() as stop:
        result = run_batch(args.bags, options, stopped=lambda: stop.requested)
        print(result.summary, end='', flush=True)
        for o in result.failed:
            print(f'replay-batch: {o.name} ({o.bag}) failed: {o.reason}', file=sys.stderr)
        if stop.requested:
            print(f'replay-batch: stopped by {stop.name}; finished bags are kept (a re-run skips them)',
                  file=sys.stderr, flush=True)
            return stop.exit_code
    return 2 if result.failed else 0

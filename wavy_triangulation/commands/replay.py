"""Replay a recorded bag through the triangulation pipeline, offline, every frame.

No DDS: frames are read from the bag (rosbag2 directory or bare .mcap), paired by
approximate time, processed as fast as the machine allows, deterministically, and
the output topics are written to a rosbag2 (MCAP) bag: /wavy_triangulation/points
(PointCloud2), /wavy_triangulation/boxes (MarkerArray), /diagnostics and
/wavy_triangulation/track_pixels (every live track's pixels, for reports). With
--with-inputs the input topics are copied in too. A bad frame is reported in one
line and skipped; if the input bag breaks off, everything up to there is in the
output bag, which stays readable.

example:
  wavy-triangulation replay bags/pool --params config/pool_rig.yaml --output /tmp/pool_out
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import yaml

from .. import yaml_io
from ..bag.output_messages import diagnostics, point_cloud, track_pixels
from ..bag.reader import read_messages
from ..bag.stereo_frames import stereo_frames
from ..bag.writer import BagWriter
from ..marker_cdr import MSGTYPE as MARKERS, MarkerArrayEncoder
from ..pipeline import Pipeline
from ..pipeline_config import pipeline_settings
from ..prefetch import prefetch
from ..progress import ProgressBar
from ..rig import parse_rig, read_parameter_file

POINTS, BOXES, DIAG, TRACKS = '/wavy_triangulation/points', '/wavy_triangulation/boxes', '/diagnostics', \
    '/wavy_triangulation/track_pixels'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='rosbag2 directory or .mcap file with the camera topics')
    parser.add_argument('--params', required=True, help='ROS 2 parameter file (rig and pipeline)')
    parser.add_argument('--output', required=True, help='output bag directory (replaced if it exists)')
    parser.add_argument('--node', default=None, help='node name in the parameter file (default: the only one)')
    parser.add_argument('--with-inputs', action='store_true', help='copy the input topics into the output bag')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')


def _frame_count(bag: Path, topic: str) -> int:
    """Messages on ``topic`` from metadata.yaml (0 when unknown): sizes the progress bar only."""
    meta = bag / 'metadata.yaml'
    try:
        info = yaml_io.safe_load(meta.read_text())['rosbag2_bagfile_information']
        for t in info['topics_with_message_count']:
            if t['topic_metadata']['name'] == topic:
                return int(t['message_count'])
    except (OSError, KeyError, TypeError, ValueError, yaml.YAMLError):
        pass
    return 0


def run(args: argparse.Namespace) -> int:
    params = read_parameter_file(args.params, node_name=args.node)
    try:
        rig = parse_rig(params)
        pipeline_params, pairing = pipeline_settings(params)
    except ValueError as exc:
        raise ValueError(f'{args.params}: {exc}') from None
    bag = Path(args.bag)
    first = rig.cameras[0]
    total = _frame_count(bag, first.image_topic + '/compressed') or _frame_count(bag, first.image_topic)
    frames = published = 0
    start = time.perf_counter()
    error: str | None = None
    boxes = MarkerArrayEncoder(rig.frame_id)
    with BagWriter(args.output) as out, Pipeline(rig, pipeline_params) as pipeline, \
            ProgressBar(total or 1, 'replay', enabled=not args.quiet and total > 0) as bar:
        try:
            frames_in = stereo_frames(bag, rig, slop_ns=pairing.slop_ns, queue_size=pairing.queue_size)
            ahead = prefetch(frames_in, depth=4)  # reading and png decoding overlap the pipeline
            following = next(ahead, None)
            while following is not None:
                frame = following
                try:
                    following = next(ahead, None)
                except ValueError:  # a bag that breaks off: this frame is still processed
                    following, broken = None, sys.exc_info()[1]
                else:
                    broken = None
                # the next frame's tracking runs while this one's estimates are computed
                est = pipeline.process(frame, lookahead=following)
                frames += 1
                published += len(est)
                for p in est.problems:
                    print(f'replay: {frame.stamp_ns / 1e9:.3f} s: {p}', file=sys.stderr)
                stamp = est.stamp_ns
                out.write(POINTS, stamp, point_cloud(est, rig.frame_id))
                out.write_serialized(BOXES, stamp, MARKERS, boxes.encode(est))
                out.write(TRACKS, stamp, track_pixels(est, rig.frame_id))
                out.write(DIAG, stamp, diagnostics(
                    stamp, 'wavy_triangulation: pipeline', 1 if est.problems else 0,
                    '; '.join(est.problems) or 'ok',
                    {'tracks_alive': est.tracks_alive, 'points_published': len(est),
                     **{f'{k}_ms': f'{v:.2f}' for k, v in est.timings_ms.items()}}))
                bar.update()
                if broken is not None:
                    raise broken
        except ValueError as exc:  # a bag that breaks off: keep what was done, say why
            error = f'{bag}: input ended early after {frames} frames: {exc}'
        if args.with_inputs and error is None:
            wanted = {c.image_topic for c in rig.cameras} | {c.image_topic + '/compressed' for c in rig.cameras} \
                | {c.camera_info_topic for c in rig.cameras} | {'/rig/pressure', '/rig/imu'}
            for item in read_messages(bag, topics=wanted):
                out.write(item.topic, item.log_time_ns, item.message)
    elapsed = time.perf_counter() - start
    rate = frames / elapsed if elapsed > 0 else 0.0
    print(f'replayed {frames} frames in {elapsed:.1f} s ({rate:.1f} pairs/s), {published} estimates published; '
          f'wrote {args.output}')
    if error:
        raise ValueError(error)
    return 0

"""Replay a recorded bag through the triangulation pipeline, offline, every frame.

No DDS: frames are read from the bag (rosbag2 directory or bare .mcap), paired by
approximate time, processed as fast as the machine allows, deterministically, and
the output topics are written to a rosbag2 (MCAP) bag: /wavy_triangulation/points
(PointCloud2), /wavy_triangulation/boxes (MarkerArray), /diagnostics,
/wavy_triangulation/track_pixels (every live track's pixels, for reports) and, with a
pose source (pose_source imu or odometry: the bag's Imu or Odometry is read), each frame's
rig pose on /wavy_triangulation/rig_pose (PoseStamped). With --with-inputs the input
topics are copied in too.

Everything is checked before the output is touched: the parameter file, the input
bag, its camera topics (a missing one is named, with the topics the bag has), and
the output (an existing directory is replaced only if it is an output bag of
wavy-triangulation and --overwrite is given; never the input, the current or the
home directory). The bag is written into OUTPUT.partial and renamed to OUTPUT when
the run completes.

A bad frame is reported (the first few lines of each kind of problem, then counts)
and skipped. If the input bag breaks off, everything up to there is in the output
(exit 2, saying where). Ctrl-C or SIGTERM stops after the current frame, closes the
bag (readable) and exits 130 / 143. A run that does not complete never replaces a
previous output: its bag is renamed to OUTPUT only if nothing is there, else it
stays in OUTPUT.partial. A killed run (SIGKILL) leaves OUTPUT.partial readable up
to its last frame (`report` reads it). Exit 2 also when no frame at all could be
processed (no pairs, every image invalid), naming the cause.

example:
  wavy-triangulation replay bags/pool --params config/pool_rig.yaml --output /tmp/pool_out
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import yaml

from .. import yaml_io
from ..bag.reader import BagReadError, bag_topics, check_bag, read_messages
from ..bag.writer import BagWriter
from ..errors import InputError, ParameterError, WavyError
from ..frames import InputReport, compressed_topic
from ..bag.output_frames import output_encoder, write_frame
from ..outputs.topics import INPUT_BAG_KEY, PARAMS_KEY
from ..pipeline import Pipeline
from ..problem_log import ProblemLog
from ..replay_loop import replay_estimates
from ..progress import ProgressBar
from ..rig import RigConfig
from ..run_profile import RunProfile
from ..settings.settings import Settings, load_settings
from ..stage_clock import StageClock
from ..stop import GracefulStop



def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='rosbag2 directory or .mcap file with the camera topics')
    parser.add_argument('--params', required=True, help='ROS 2 parameter file (rig and pipeline)')
    parser.add_argument('--output', required=True,
                        help='output bag directory (an earlier output is replaced only with --overwrite)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace OUTPUT if it is an earlier output bag of wavy-triangulation')
    parser.add_argument('--node', default=None, help='node name in the parameter file (default: the only one)')
    parser.add_argument('--with-inputs', action='store_true', help='copy the input topics into the output bag')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    parser.add_argument('--profile', action='store_true',
                        help="print where the time goes: each stage's ms per pair and each thread's CPU")


def _frame_count(bag: Path, topic: str) -> int:
    """Messages on ``topic`` from metadata.yaml (0 when unknown): sizes the progress bar only."""
    meta = bag / 'metadata.yaml'
    try:
        info = yaml_io.read_checked(meta, yaml_io.METADATA_LIMITS)['rosbag2_bagfile_information']
        for t in info['topics_with_message_count']:
            if t['topic_metadata']['name'] == topic:
                return int(t['message_count'])
    except (OSError, KeyError, TypeError, ValueError, InputError, yaml.YAMLError):  # sizes the bar only
        pass
    return 0


def _listing(topics: dict[str, str]) -> str:
    if not topics:
        return 'the bag has no topics at all'
    return 'the bag has ' + ', '.join(f'{t} [{m}]' for t, m in sorted(topics.items()))


def image_topics(bag: Path, rig: RigConfig, topics: dict[str, str] | None = None) -> dict[str, str]:
    """Per camera the image topic the bag has (raw or compressed); InputError naming what is missing.
    ``topics``: the bag's topics and types when the caller has read them already."""
    topics = bag_topics(bag) if topics is None else topics
    found, missing = {}, []
    for cam in rig.cameras:
        raw, compressed = cam.image_topic, compressed_topic(cam.image_topic)
        have = [t for t in (raw, compressed) if t in topics]
        if not have:
            missing.append(f'images of camera {cam.name} ({raw} or {compressed})')
        else:
            found[cam.name] = have[0]
        if cam.camera_info_topic not in topics:
            missing.append(f'CameraInfo of camera {cam.name} ({cam.camera_info_topic})')
    if missing:
        raise InputError(f'{bag}: nothing to replay: no {"; no ".join(missing)}; {_listing(topics)}')
    return found


def _note_missing(bag: Path, topics: dict[str, str], topic: str | None, parameter: str, msgtype: str,
                  consequence: str) -> None:
    """One note when a parameter names an input topic the bag does not have (a typo in it would otherwise
    pass unsaid): what the bag has of that type and what the replay does without it."""
    if topic is None or topic in topics:
        return
    others = sorted(t for t, m in topics.items() if m.endswith('/' + msgtype))
    have = f'its {msgtype} topics: {", ".join(others)}' if others else f'it has no {msgtype} topic'
    print(f'replay: note: {bag} has no {topic} ({parameter}) -- {have}; {consequence}', file=sys.stderr)


def _note_missing_inputs(bag: Path, topics: dict[str, str], settings: Settings) -> None:
    """The notes of :func:`_note_missing` for the pressure and the pose source's topic."""
    source = settings.inputs.pose_source
    _note_missing(bag, topics, settings.pressure_topic, 'pressure_topic', 'FluidPressure',
                  'no frame has a rig pose (pose_source imu with use_pressure: the heave)' if source == 'imu' else
                  'the water height is water.surface_height throughout')
    pose_topic = settings.pose_topics['imu_topic'] or settings.pose_topics['odom_topic']
    kind = {'imu': ('imu_topic', 'Imu'), 'odometry': ('odom_topic', 'Odometry')}.get(source)
    if kind is not None:
        _note_missing(bag, topics, pose_topic, kind[0], kind[1], f'no frame has a rig pose (pose_source {source})')


def _why_no_frame(bag: Path, topics: dict[str, str], seen: InputReport, slop_ns: int) -> str:
    """Why the bag gave no frame at all, from what :func:`stereo_frames` read."""
    parts, empty, undecodable = [], [], []
    for name, topic in topics.items():
        n, bad = seen.messages.get(topic, 0), seen.undecodable.get(topic, 0)
        parts.append(f'{name}: {n} images on {topic}' + (f', {bad} undecodable' if bad else ''))
        if n == 0:
            empty.append(name)
        elif bad == n:
            undecodable.append(name)
    if empty:
        reason = f'camera(s) {", ".join(empty)} sent no image'
    elif undecodable:
        reason = f'no image of camera(s) {", ".join(undecodable)} could be decoded'
    else:
        reason = (f'no images of the cameras were within the pairing slop ({slop_ns / 1e6:g} ms) of each other '
                  f'({seen.pairing.lost} images paired with nothing)')
    return f'{bag}: no stereo frame could be formed: {reason} ({"; ".join(parts)})'


@dataclass
class _Tally:
    frames: int = 0      # frames processed
    measured: int = 0    # frames whose pixels reached the estimates
    published: int = 0   # estimates written


def _load(args: argparse.Namespace) -> Settings:
    return load_settings(args.params, node_name=args.node)


def run(args: argparse.Namespace) -> int:
    with GracefulStop() as stop:  # from the start: a signal while checking the inputs stops before the output
        return _replay(args, stop)


def _replay(args: argparse.Namespace, stop: GracefulStop) -> int:
    settings = _load(args)
    rig, pipeline_params, pairing = settings.rig, settings.pipeline, settings.pairing
    bag = Path(args.bag)
    check_bag(bag)
    topics = bag_topics(bag)  # read once: the camera topics and the pressure topic are checked against it
    used_topics = image_topics(bag, rig, topics)
    _note_missing_inputs(bag, topics, settings)
    writer = BagWriter(args.output, overwrite=args.overwrite, inputs=[bag], command='replay',
                       custom_data={INPUT_BAG_KEY: str(bag.resolve()), PARAMS_KEY: str(Path(args.params).resolve())})
    first = rig.cameras[0]
    total = _frame_count(bag, compressed_topic(first.image_topic)) or _frame_count(bag, first.image_topic)
    tally = _Tally()
    start = time.perf_counter()
    error: str | None = None
    encoder = output_encoder(settings)
    problems = ProblemLog('replay')
    seen = InputReport()
    profile = RunProfile() if args.profile else None
    if stop.requested:
        print(f'replay: stopped by {stop.name} before the first frame; nothing written', file=sys.stderr)
        return stop.exit_code
    with writer as out, Pipeline(rig, pipeline_params) as pipeline, \
            ProgressBar(total or 1, 'replay', enabled=not args.quiet and total > 0) as bar:
        try:
            if profile is not None:
                profile.start()
            for frame, est, loop_ms in replay_estimates(bag, settings, pipeline, report=seen,
                                                        stopped=lambda: stop.requested):
                clock = StageClock()
                tally.frames += 1
                for p in est.problems:
                    problems.report(f'{frame.stamp_ns / 1e9:.3f} s', p)
                with clock('write'):
                    if not est.skipped:  # a dropped duplicate / older stamp: nothing to publish
                        tally.measured += est.measured
                        tally.published += len(est)
                        write_frame(out, est, encoder, [c.name for c in rig.cameras])
                    out.flush()  # a killed replay leaves everything up to this frame readable
                if profile is not None:
                    profile.add({**est.timings_ms, **loop_ms, **clock.ms})
                bar.update()
            if profile is not None:  # while the views' threads are alive
                profile.stop()
        except BagReadError as exc:  # a bag that breaks off: keep what was done, say why
            error = f'{bag}: input ended early after {tally.frames} frames: {exc}'
        for line in seen.problems:  # met after the last frame
            problems.report('end of the bag', line)
        if stop.requested or error:
            out.incomplete()
        elif tally.frames == 0:
            error = _why_no_frame(bag, used_topics, seen, pairing.slop_ns)
        elif tally.measured == 0:
            error = (f'{bag}: none of the {tally.frames} frames could be processed (every frame had a problem '
                     f'with its images or its CameraInfo{", or had no rig pose" if settings.pose else ""}, '
                     'see above)')
        if error:
            out.incomplete()
        if args.with_inputs and out.complete:
            wanted = {c.image_topic for c in rig.cameras} | {compressed_topic(c.image_topic) for c in rig.cameras} \
                | {c.camera_info_topic for c in rig.cameras} \
                | {settings.inputs.pressure_topic, settings.inputs.imu_topic, settings.inputs.odom_topic}
            for item in read_messages(bag, topics=wanted):
                if stop.requested:  # the copy is part of the run: stopped, it is incomplete
                    out.incomplete()
                    break
                out.write(item.topic, item.log_time_ns, item.message)
    problems.finish()
    elapsed = time.perf_counter() - start
    rate = tally.frames / elapsed if elapsed > 0 else 0.0
    if profile is not None and profile.stopped:
        print(profile.table(elapsed), flush=True)
    print(f'replayed {tally.frames} frames in {elapsed:.1f} s ({rate:.1f} pairs/s), {tally.published} estimates '
          f'published; wrote {writer.location}', flush=True)
    if stop.requested:
        kept = '' if writer.location == writer.plan.final else f' (the earlier output in {writer.plan.final} is kept)'
        print(f'replay: stopped by {stop.name} after {tally.frames} frames; the bag in {writer.location} is '
              f'closed and readable{kept}', file=sys.stderr, flush=True)
        return stop.exit_code
    if error:
        if writer.location != writer.plan.final:
            error += f'; the output is in {writer.location} (the earlier output in {writer.plan.final} is kept)'
        raise InputError(error)
    return 0

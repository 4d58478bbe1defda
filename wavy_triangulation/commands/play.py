"""Publish a recorded bag to its topics in real time (there is no ``ros2 bag play`` here).

Messages keep their recorded spacing (divided by --rate). Header stamps are made live
(shifted so the first message is stamped "now") so a node downstream measures true
latency; --keep-stamps publishes the recorded stamps (a looped bag then goes back in
time). Publishers are reliable (compatible with sensor-data subscribers). It prints what
it publishes (with --decompress: raw Images on the base topics), then waits up to --wait
seconds for a subscriber on every image topic (matching a node that is already up takes a
few seconds with Fast DDS; playing starts as soon as all are matched). Only types of the
standard ROS 2 message packages are played; other topics are skipped with one line. A bag
that breaks off is played up to the break, then one line says where (exit code 2). Ctrl-C stops.

Fast DDS: the package's transport profile unless you configured one (see
``wavy-triangulation run --help``).

example:
  wavy-triangulation play bags/pool --loop
  wavy-triangulation play bags/pool --rate 0.5 --topics /stereo/left/image_raw/compressed
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import TYPE_CHECKING

from ..errors import ParameterError
from ..stop import import_or_stop

if TYPE_CHECKING:
    from ..ros.player import BagPlayer, PlayStats


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='rosbag2 directory or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default %(default)s)')
    parser.add_argument('--loop', action='store_true', help='play again and again until Ctrl-C')
    parser.add_argument('--keep-stamps', action='store_true', help='publish the recorded header stamps')
    parser.add_argument('--topics', nargs='+', default=None, help='only these topics (default: all)')
    parser.add_argument('--decompress', action='store_true',
                        help='publish .../compressed images as raw sensor_msgs/Image on the base topic, '
                             'as a camera driver does (decoded once before playing)')
    parser.add_argument('--wait', type=float, default=10.0,
                        help='at most this many seconds to wait for subscribers on the image topics before '
                             'playing (default %(default)s; 0: do not wait)')


def run(args: argparse.Namespace) -> int:
    if not args.rate > 0:
        raise ParameterError(f'--rate must be > 0, got {args.rate}')
    stopped = import_or_stop('wavy-triangulation play', ['rclpy', 'wavy_triangulation.ros.player'])  # C extensions
    if stopped is not None:
        return stopped
    from ..ros.dds_profile import apply_profile
    apply_profile()  # before rclpy.init: Fast DDS reads it when the participant is made
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node

    from ..bag.errors import BagReadError
    from ..ros.player import BagPlayer
    rclpy.init(args=['wavy-triangulation-play'])
    node = Node('wavy_triangulation_player')
    try:
        player = BagPlayer(node, args.bag, rate=args.rate, loop=args.loop, keep_stamps=args.keep_stamps,
                           topics=args.topics, decompress=args.decompress)
        print(f'play: {args.bag}: {player.describe()}')
        images = player.image_topics()
        if images and args.wait > 0 and not player.wait_for_subscribers(args.wait, images):
            print(f'play: {_no_subscriber(player, images, args.wait)}; playing anyway', file=sys.stderr)
        t0 = time.monotonic()
        try:
            stats = player.play()
        except BagReadError:
            print(f'play: {_summary(player.stats, time.monotonic() - t0)} before the bag broke off',
                  file=sys.stderr)
            raise
        print(f'play: {_summary(stats, time.monotonic() - t0)}')
    except (KeyboardInterrupt, ExternalShutdownException):
        print('play: stopped', file=sys.stderr)
    except Exception:  # noqa: BLE001 - SIGTERM shuts the context down under a publish: that is a stop too
        if rclpy.ok():
            raise
        print('play: stopped', file=sys.stderr)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _no_subscriber(player: BagPlayer, images: list[str], wait_s: float) -> str:
    """Which published image topics have no subscriber, and where a node listens instead."""
    missing = player.unmatched(images)
    line = f'no subscriber on {", ".join(missing)} after {wait_s:.1f} s'
    elsewhere = player.subscribed_elsewhere(missing)
    if elsewhere:
        published, other = next(iter(elsewhere.items()))
        hint = 'play without --decompress' if other == published + '/compressed' else 'play with --decompress'
        line += f' (a subscriber is on {other}: {hint})'
    return line


def _summary(stats: PlayStats, elapsed_s: float) -> str:
    undecodable = f', {stats.undecodable} undecodable image(s) not published' if stats.undecodable else ''
    passes = f' ({stats.loops} pass(es))' if stats.loops else ''
    return (f'{stats.published} messages on {len(stats.per_topic)} topics in {elapsed_s:.2f} s{passes}, '
            f'at most {stats.max_late_ms:.1f} ms late{undecodable}')

"""Publish a recorded bag to its topics in real time (there is no ``ros2 bag play`` here).

Messages keep their recorded spacing (divided by --rate). Header stamps are made live
(shifted so the first message is stamped "now") so a node downstream measures true
latency; --keep-stamps publishes the recorded stamps (a looped bag then goes back in
time). Publishers are reliable (compatible with sensor-data subscribers). Before
starting, waits up to --wait seconds for a subscriber on the image topics. Ctrl-C stops.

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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='rosbag2 directory or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor (default %(default)s)')
    parser.add_argument('--loop', action='store_true', help='play again and again until Ctrl-C')
    parser.add_argument('--keep-stamps', action='store_true', help='publish the recorded header stamps')
    parser.add_argument('--topics', nargs='+', default=None, help='only these topics (default: all)')
    parser.add_argument('--decompress', action='store_true',
                        help='publish .../compressed images as raw sensor_msgs/Image on the base topic, '
                             'as a camera driver does (decoded once before playing)')
    parser.add_argument('--wait', type=float, default=2.0,
                        help='seconds to wait for image subscribers before playing (default %(default)s)')


def run(args: argparse.Namespace) -> int:
    if not args.rate > 0:
        raise ValueError(f'--rate must be > 0, got {args.rate}')
    from ..ros.dds_profile import apply_profile
    apply_profile()  # before rclpy.init: Fast DDS reads it when the participant is made
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node

    from ..ros.player import BagPlayer
    rclpy.init(args=['wavy-triangulation-play'])
    node = Node('wavy_triangulation_player')
    try:
        player = BagPlayer(node, args.bag, rate=args.rate, loop=args.loop, keep_stamps=args.keep_stamps,
                           topics=args.topics, decompress=args.decompress)
        images = [t for t in player.publishers if 'image' in t]
        if args.wait > 0 and not player.wait_for_subscribers(args.wait, images):
            print(f'play: no subscriber on {", ".join(images)} after {args.wait:.1f} s; playing anyway',
                  file=sys.stderr)
        t0 = time.monotonic()
        stats = player.play()
        print(f'play: {stats.published} messages on {len(stats.per_topic)} topics in '
              f'{time.monotonic() - t0:.2f} s ({stats.loops} pass(es)), at most {stats.max_late_ms:.1f} ms late')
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

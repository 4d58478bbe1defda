"""Start the live triangulation node (``triangulation_node``) with a parameter file.

The file is checked first (rig, ranges, types: one clear line on an error, exit code 2),
then the node runs exactly as ``ros2 run wavy_triangulation triangulation_node --ros-args
--params-file PARAMS`` would, until Ctrl-C. Extra ROS arguments go after ``--``.

Unless FASTDDS_BUILTIN_TRANSPORTS is already set, it is set to LARGE_DATA: with Fast DDS'
default transports, best-effort (sensor-data) subscriptions lose most 640x480 images.

example:
  wavy-triangulation run --params config/pool_rig.yaml
  wavy-triangulation run --params config/pool_rig.yaml -- -r __ns:=/rig1
"""
from __future__ import annotations

import argparse
import os

from ..rig import read_parameter_file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--params', required=True, help='ROS 2 parameter file (ros__parameters of triangulation_node)')
    parser.add_argument('ros_args', nargs=argparse.REMAINDER, help='further ROS arguments, after --')


def check_parameter_file(path: str) -> None:
    """ValueError naming the file and the parameter if the node could not run with it."""
    from ..ros.node import NODE_NAME
    from ..ros.parameters import settings_from_dotted
    try:
        dotted = read_parameter_file(path, node_name=NODE_NAME)
    except ValueError:
        dotted = read_parameter_file(path, node_name='/**')
    try:
        settings_from_dotted(dotted)
    except ValueError as exc:
        raise ValueError(f'{path}: {exc}') from None


def run(args: argparse.Namespace) -> int:
    check_parameter_file(args.params)
    os.environ.setdefault('FASTDDS_BUILTIN_TRANSPORTS', 'LARGE_DATA')
    from ..ros.node import main
    extra = [a for a in args.ros_args if a != '--']
    return main(['wavy-triangulation', '--ros-args', '--params-file', str(args.params), *extra])

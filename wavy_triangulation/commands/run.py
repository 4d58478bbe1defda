"""Start the live triangulation node (``triangulation_node``) with a parameter file.

The file is checked first (rig, ranges, types: one clear line on an error, exit code 2),
then the node runs exactly as ``ros2 run wavy_triangulation triangulation_node --ros-args
--params-file PARAMS`` would, until Ctrl-C. Extra ROS arguments go after ``--``.

Fast DDS: unless you configured it (a profile file, FASTDDS_BUILTIN_TRANSPORTS), the node uses
the package's profile (ros/fastdds_profile.xml): the default UDPv4 + shared-memory transports,
so participants on default settings on any host talk to it, with buffers large enough for
30 Hz 640x480 images (raise net.core.rmem_max to 4 MiB for images from other hosts).

example:
  wavy-triangulation run --params config/pool_rig.yaml
  wavy-triangulation run --params config/pool_rig.yaml -- -r __ns:=/rig1
"""
from __future__ import annotations

import argparse

from ..errors import ParameterError
from ..settings.parameter_file import read_parameter_file
from ..settings.settings import load_settings
from ..stop import import_or_stop


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--params', required=True, help='ROS 2 parameter file (ros__parameters of triangulation_node)')
    parser.add_argument('ros_args', nargs=argparse.REMAINDER, help='further ROS arguments, after --')


def check_parameter_file(path: str) -> None:
    """ParameterError naming the file and the parameter if the node could not run with it."""
    from ..ros.node import NODE_NAME
    try:
        read_parameter_file(path, node_name=NODE_NAME)
        node = NODE_NAME
    except ParameterError:
        node = '/**'
    load_settings(path, node_name=node)


def run(args: argparse.Namespace) -> int:
    stopped = import_or_stop('wavy-triangulation run', ['wavy_triangulation.ros.node'])  # rclpy's C extensions
    if stopped is not None:
        return stopped
    check_parameter_file(args.params)
    from ..ros.node import main  # applies the Fast DDS profile (ros/dds_profile.py) before rclpy.init
    extra = [a for a in args.ros_args if a != '--']
    return main(['wavy-triangulation', '--ros-args', '--params-file', str(args.params), *extra])

"""The command line of ``triangulation_node`` (``ros2 run wavy_triangulation triangulation_node``).

The node takes only ROS arguments (``--ros-args ... [--]``); outside them ``-h``/``--help``
prints the usage. Without a ``--params-file`` (or ``-p`` overrides) the rig is not described
at all: that is said as such, not as the first missing parameter. No rclpy here: this runs
before ``rclpy.init``.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import yaml

from .. import yaml_io
from ..errors import InputError

PROG = 'triangulation_node'
USAGE = f"""usage: {PROG} [-h] --ros-args --params-file PARAMS [-p NAME:=VALUE ...] [-r FROM:=TO ...]

The live wavy_triangulation node: pairs the rig's camera images, tracks and triangulates
points through the wavy water surface, and publishes /wavy_triangulation/points
(PointCloud2 with uncertainty boxes), /wavy_triangulation/boxes (MarkerArray),
/wavy_triangulation/track_pixels (PointCloud2) and /diagnostics; all but /diagnostics
follow the node's namespace (-r __ns:=/rig1). The parameter file (ros__parameters of {PROG}) describes the rig: see
config/pool_rig.yaml, or write one with `wavy-triangulation calibrate`.

options:
  -h, --help            show this help message and exit
  --ros-args ...        ROS arguments: --params-file PARAMS (required), -p NAME:=VALUE,
                        -r __ns:=/rig1, --log-level debug, ...

examples:
  ros2 run wavy_triangulation {PROG} --ros-args --params-file config/pool_rig.yaml
  wavy-triangulation run --params config/pool_rig.yaml    (checks the file first)
"""
NO_PARAMETER_FILE = (f'no parameter file given: start it as `{PROG} --ros-args --params-file PARAMS` '
                     '(e.g. config/pool_rig.yaml) or `wavy-triangulation run --params PARAMS`; --help for more')


@dataclass(frozen=True)
class NodeArguments:
    """``argv`` split: the ROS arguments and the others (the program name left out)."""

    ros: list[str]
    other: list[str]

    @property
    def wants_help(self) -> bool:
        return any(a in ('-h', '--help') for a in self.other)

    @property
    def parameter_files(self) -> list[str]:
        return [self.ros[i + 1] for i, a in enumerate(self.ros[:-1]) if a == '--params-file']

    @property
    def has_parameters(self) -> bool:
        """A parameter file or at least one ``-p`` override is given."""
        return any(a in ('--params-file', '-p', '--param') for a in self.ros)


def split_arguments(argv: Sequence[str]) -> NodeArguments:
    """Split ``argv`` (``sys.argv``-like, program name first) as rcl does: every ``--ros-args``
    section runs to the next ``--`` or the end."""
    ros: list[str] = []
    other: list[str] = []
    inside = False
    for word in list(argv)[1:]:
        if word == '--ros-args':
            inside = True
        elif inside and word == '--':
            inside = False
        elif inside:
            ros.append(word)
        else:
            other.append(word)
    return NodeArguments(ros, other)


def argument_problem(args: NodeArguments) -> str | None:
    """The one-line error for arguments the node cannot start with, or None."""
    extra = [a for a in args.other if a not in ('-h', '--help')]
    if extra:
        return (f'unexpected argument(s) {" ".join(extra)}: {PROG} takes only ROS arguments after --ros-args '
                '(e.g. --ros-args --params-file PARAMS); --help for more')
    if not args.has_parameters:
        return NO_PARAMETER_FILE
    for path in args.parameter_files:
        if not os.path.isfile(path):
            return f'parameter file {path} not found'
        try:  # before rcl parses it: rcl expands aliases and hangs on huge lists (yaml_io)
            yaml_io.read_checked(path)
        except yaml.YAMLError as exc:
            return f'parameter file {path} is not valid YAML ({yaml_io.yaml_problem(exc)})'
        except (InputError, OSError) as exc:  # refused by yaml_io (too large, aliases, not UTF-8), or unreadable
            return str(exc).splitlines()[0]
    return None

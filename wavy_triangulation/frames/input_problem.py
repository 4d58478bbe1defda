"""One problem with the input, as the frame assembler and the rig pose source report it (no ROS)."""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

ProblemKind = Literal['image', 'camera_info', 'pressure', 'imu', 'odometry', 'pose', 'pairing', 'transport']

_NUMBER = re.compile(r'-?\d+(\.\d+)?(e-?\d+)?')


@dataclass(frozen=True)
class InputProblem:
    """One problem with the input: its ``kind``, the line to report (``text``: what, where, when) and
    ``reason`` (what was wrong, without where and when: problems of one sort share it)."""

    kind: ProblemKind
    text: str
    reason: str
    camera: str | None = None  # the camera whose image or CameraInfo it was
    repeated: bool = False     # the same reason as the previous problem of its sort: said once


def without_numbers(text: str) -> str:
    """``text`` with every number replaced by ``#``: the reason shared by lines that differ in stamps and values."""
    return _NUMBER.sub('#', text)

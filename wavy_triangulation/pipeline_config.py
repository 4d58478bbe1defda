"""Pipeline and pairing settings from the dotted ROS parameters of a params file (no ROS).

The same ``ros__parameters`` file configures the rig (``rig.parse_rig``) and these; every
value is validated with an error naming the parameter::

    slop: 0.01          # s, approximate-time pairing of the cameras
    queue_size: 10      # per camera, frames waiting for their partners
    time_jump: 0.5      # s, stamps this far back restart the tracks (a loop); less far back: dropped
    max_frame_gap: 1.0  # s, this long without a measured frame ends the tracks
    min_frames: 3       # publish a track from this many frames on
    max_tracks: 300     # live tracks kept by the front end
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from .errors import ParameterError
from .pairing import DEFAULT_JUMP_NS
from .pipeline import PipelineParams


@dataclass(frozen=True)
class PairingSettings:
    slop_ns: int = 10_000_000
    queue_size: int = 10
    jump_ns: int = DEFAULT_JUMP_NS


def _number(params: Mapping[str, Any], name: str, default: float, low: float, high: float,
            integer: bool = False) -> float:
    value = params.get(name, default)
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if not ok or isinstance(value, bool):
        kind = 'an integer' if integer else 'a number'
        raise ParameterError(f'parameter {name} must be {kind}, got {value!r}')
    if not low <= value <= high:
        raise ParameterError(f'parameter {name} must be in [{low}, {high}], got {value!r}')
    return value


def pipeline_settings(params: Mapping[str, Any]) -> tuple[PipelineParams, PairingSettings]:
    """Validated pipeline parameters and pairing settings (defaults where absent)."""
    slop = _number(params, 'slop', 0.01, 0.0, 1.0)
    queue = int(_number(params, 'queue_size', 10, 1, 1000, integer=True))
    min_frames = int(_number(params, 'min_frames', 3, 1, 10_000, integer=True))
    max_tracks = int(_number(params, 'max_tracks', 300, 1, 100_000, integer=True))
    jump = _number(params, 'time_jump', DEFAULT_JUMP_NS / 1e9, 0.05, 3600.0)
    gap = _number(params, 'max_frame_gap', 1.0, 0.01, 3600.0)
    if not jump > slop:
        raise ParameterError(f'parameter time_jump ({jump:g} s) must be larger than slop ({slop:g} s)')
    base = PipelineParams()
    pipeline = replace(base, min_frames=min_frames, front_end=replace(base.front_end, max_tracks=max_tracks),
                       time_jump_s=float(jump), max_gap_s=float(gap))
    return pipeline, PairingSettings(int(round(slop * 1e9)), queue, int(round(jump * 1e9)))

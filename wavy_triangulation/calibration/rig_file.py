"""Write a calibrated rig as the triangulation node's parameter file (``ros__parameters``).

The calibration finds each camera's port (normal in its optical frame, layer distances and
indices) and the pose of every camera relative to the first. The node's rig frame is
gravity-aligned (docs/architecture.md, "Frames and units"), which a checkerboard cannot tell; the file therefore puts the
rig frame's axes along the first camera's optical axes (``rpy = 0``: looking straight up,
image right = +x, image down = +y: the mounting the rig convention assumes) with its origin
midway between the camera centres. A rig mounted tilted gets its attitude from the IMU or an
edited ``rpy``. ``rpy`` follows ``rig.rotation_from_rpy`` (``Rz(yaw) Ry(pitch) Rx(roll)``).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..errors import OutputError

from ..rig import rotation_from_rpy
from ..settings.parameter_file import flatten_parameters
from ..settings.settings import settings_from_dotted


@dataclass(frozen=True)
class CalibratedCamera:
    """One camera: its topics, ``R_ref_cam`` (3, 3) and centre ``t_ref_cam`` (3,) (m) in the
    first camera's optical frame, and its port: ``normal`` (3,) in its own optical frame,
    ``distances`` (m, camera side first) and ``indices`` (camera medium ... outside)."""

    name: str
    image_topic: str
    camera_info_topic: str
    rotation: np.ndarray
    centre: np.ndarray
    normal: np.ndarray
    distances: tuple[float, ...]
    indices: tuple[float, ...]


def rpy_from_rotation(rot: np.ndarray) -> np.ndarray:
    """``(roll, pitch, yaw)`` with ``rotation_from_rpy(rpy) == rot`` (pitch in [-pi/2, pi/2])."""
    r = np.asarray(rot, dtype=np.float64)
    pitch = float(np.arcsin(np.clip(-r[2, 0], -1.0, 1.0)))
    if abs(np.cos(pitch)) > 1e-9:
        roll, yaw = np.arctan2(r[2, 1], r[2, 2]), np.arctan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: roll and yaw share one axis; put it all in yaw
        roll, yaw = 0.0, np.arctan2(-r[0, 1], r[1, 1])
    return np.array([roll, pitch, yaw], dtype=np.float64)


def rig_parameters(cameras: Sequence[CalibratedCamera], *, water_index: float, surface_height: float,
                   frame_id: str = 'rig', node: str = '/**/triangulation_node', air_index: float = 1.0) -> dict:
    """The parameter tree (module docstring), checked by :func:`settings.settings.settings_from_dotted`."""
    centres = np.array([c.centre for c in cameras], dtype=np.float64)
    origin = centres.mean(axis=0)
    params: dict = {'frame_id': frame_id, 'cameras': [c.name for c in cameras],
                    'water': {'index': float(water_index), 'air_index': float(air_index),
                              'surface_height': float(surface_height)}}
    for cam in cameras:
        rpy = rpy_from_rotation(cam.rotation)
        params[cam.name] = {
            'camera_info_topic': cam.camera_info_topic, 'image_topic': cam.image_topic,
            'position': [round(float(v), 9) for v in np.asarray(cam.centre) - origin],
            'rpy': [round(float(v), 12) for v in rpy],
            'housing': {'normal': [round(float(v), 12) for v in cam.normal],
                        'distances': [round(float(v), 9) for v in cam.distances],
                        'indices': [round(float(v), 9) for v in cam.indices]},
        }
    settings_from_dotted(flatten_parameters(params))  # the node must load it as is: fail here, naming the parameter
    return {node: {'ros__parameters': params}}


def write_rig_file(path: str | Path, cameras: Sequence[CalibratedCamera], *, water_index: float,
                   surface_height: float, header: str = '', **kwargs: object) -> Path:
    """Write :func:`rig_parameters` to ``path`` (a ``# header`` comment first); the path."""
    tree = rig_parameters(cameras, water_index=water_index, surface_height=surface_height, **kwargs)  # type: ignore
    out = Path(path)
    comment = ''.join(f'# {line}\n' for line in header.splitlines()) if header else ''
    try:
        out.write_text(comment + yaml.safe_dump(tree, sort_keys=False, default_flow_style=None))
    except OSError as exc:
        raise OutputError(f'{out}: cannot write the rig file there ({exc.strerror or exc})') from None
    return out


__all__ = ['CalibratedCamera', 'rig_parameters', 'rpy_from_rotation', 'rotation_from_rpy', 'write_rig_file']

"""The ground-truth sidecar (``ground_truth.json`` of ``wavy-triangulation simulate``), read and validated.

Every way a file can fail to be a sidecar (missing, not UTF-8, not JSON, not an object,
a key missing or of the wrong kind, a scenario that does not build) is one ``InputError``
line naming the file and what is wrong.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError, WavyError
from ..sim.scenario import Scenario, scenario_from_spec
from ..sim.distortion_sigma import SIDECAR_KEY, distortion_sigma

REQUIRED = ('scenario', 'fps', 'frames', 'start_ns', 'right_delay_ns', 'views', 'cameras')


@dataclass(frozen=True)
class CameraTruth:
    """One simulated camera as the sidecar states it: intrinsics ``K`` (3, 3), distortion ``D``,
    image ``size`` (width, height), pose in the rig ``R_rig_cam`` (3, 3), ``t_rig_cam`` (3,)."""

    K: np.ndarray
    D: np.ndarray
    size: tuple[int, int]
    R_rig_cam: np.ndarray
    t_rig_cam: np.ndarray


@dataclass(frozen=True)
class GroundTruth:
    """A validated sidecar: ``path``, scenario ``name``, ``fps``, ``frames``, ``start_ns``,
    ``right_delay_ns``, view ``names`` and ``cameras``, the ``scenario`` rebuilt from it, when
    its ``statistics`` hold it, the ``autocorrelation`` of the true distortion, and when it has them the
    true distortion's sigma per frame, view and image axis (``sim.distortion_sigma``)."""

    path: Path
    name: str
    fps: float
    frames: int
    start_ns: int
    right_delay_ns: int
    views: tuple[str, ...]
    cameras: tuple[CameraTruth, ...]
    scenario: Scenario
    autocorrelation: tuple[float, ...] = ()  # of the true distortion over lags 0, 1, .. (statistics), if given
    distortion_sigma_px: np.ndarray | None = None  # (F, V, 2) the true distortion's sigma per frame, if given

    def frame_stamp_ns(self, k: int | np.ndarray) -> np.ndarray:
        """The left camera's stamp of frame ``k``: ``start_ns + k / fps``."""
        return self.start_ns + np.round(np.asarray(k, dtype=np.float64) * 1e9 / self.fps).astype(np.int64)


def _kind(value: object) -> str:
    return {dict: 'an object', list: 'a list', str: 'a string', bool: 'a boolean', type(None): 'null'}.get(
        type(value), 'a number')


def _number(data: dict[str, Any], key: str, integer: bool = False) -> int | float:
    value = data[key]
    want = 'an integer' if integer else 'a finite number'
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f'{key!r} must be {want}, got {_kind(value)}')
    if isinstance(value, float) and (not np.isfinite(value) or (integer and not value.is_integer())):
        raise InputError(f'{key!r} must be {want}, got {float(value):g}')
    if abs(value) > 2 ** 62:
        raise InputError(f'{key!r} is out of range')
    return int(value) if integer else float(value)  # int: a stamp in ns does not fit a float exactly


def _matrix(value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f'{what} must be numbers of shape {shape}') from None
    if arr.shape != shape or not np.isfinite(arr).all():
        raise InputError(f'{what} must be finite numbers of shape {shape}')
    return arr


def _camera(value: object, i: int) -> CameraTruth:
    what = f'cameras[{i}]'
    if not isinstance(value, dict):
        raise InputError(f'{what} must be an object, got {_kind(value)}')
    missing = [k for k in ('K', 'D', 'size', 'R_rig_cam', 't_rig_cam') if k not in value]
    if missing:
        raise InputError(f'{what} lacks {", ".join(missing)}')
    d = value['D']
    if not isinstance(d, list):
        raise InputError(f'{what}.D must be a list of numbers')
    size = _matrix(value['size'], (2,), f'{what}.size')
    return CameraTruth(K=_matrix(value['K'], (3, 3), f'{what}.K'), D=_matrix(d, (len(d),), f'{what}.D'),
                       size=(int(size[0]), int(size[1])), R_rig_cam=_matrix(value['R_rig_cam'], (3, 3),
                                                                             f'{what}.R_rig_cam'),
                       t_rig_cam=_matrix(value['t_rig_cam'], (3,), f'{what}.t_rig_cam'))


def _parse(data: object, path: Path) -> GroundTruth:
    if not isinstance(data, dict):
        raise InputError(f'must be a JSON object (the ground_truth.json of a simulated bag), got {_kind(data)}')
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise InputError(f'not a ground-truth sidecar of wavy-triangulation simulate: lacks {", ".join(missing)}')
    fps = _number(data, 'fps')
    frames = _number(data, 'frames', integer=True)
    start = _number(data, 'start_ns', integer=True)
    delay = _number(data, 'right_delay_ns', integer=True)
    if fps <= 0 or frames < 1 or delay < 0:
        raise InputError(f'needs fps > 0, frames >= 1 and right_delay_ns >= 0, got {fps:g}, {frames:g}, {delay:g}')
    views, cams = data['views'], data['cameras']
    if not isinstance(views, list) or not views or not all(isinstance(v, str) for v in views):
        raise InputError("'views' must be a non-empty list of names")
    if not isinstance(cams, list) or len(cams) != len(views):
        raise InputError(f"'cameras' must be a list of {len(views)} cameras (one per view)")
    cameras = tuple(_camera(c, i) for i, c in enumerate(cams))
    try:
        scenario = scenario_from_spec(data['scenario'])
    except (WavyError, TypeError, KeyError, AttributeError) as exc:
        raise InputError(f'its scenario does not build: {exc}') from None
    if len(scenario.cameras) != len(cameras):
        raise InputError(f'its scenario has {len(scenario.cameras)} cameras but it lists {len(cameras)}')
    return GroundTruth(path=path, name=scenario.name, fps=fps, frames=int(frames), start_ns=int(start),
                       right_delay_ns=int(delay), views=tuple(views), cameras=cameras, scenario=scenario,
                       autocorrelation=_autocorrelation(data.get('statistics')),
                       distortion_sigma_px=distortion_sigma(data) if SIDECAR_KEY in data else None)


def _autocorrelation(stats: object) -> tuple[float, ...]:
    """The optional ``statistics.autocorrelation`` (only used for a reference curve: ignored if malformed)."""
    rho = stats.get('autocorrelation') if isinstance(stats, dict) else None
    if not isinstance(rho, list) or not rho or not all(
            isinstance(r, (int, float)) and not isinstance(r, bool) and np.isfinite(r) for r in rho):
        return ()
    return tuple(float(r) for r in rho)


def load_truth(path: str | Path) -> GroundTruth:
    """The validated sidecar at ``path``; InputError (one line naming the file) if it is not one."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f'{path}: no such ground-truth file') from None
    except IsADirectoryError:
        raise InputError(f'{path}: is a directory, not a ground_truth.json') from None
    except OSError as exc:
        raise InputError(f'{path}: cannot be read ({exc.strerror or exc})') from None
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise InputError(f'{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}): '
                         f'not a ground_truth.json') from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f'{path}: not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})') from None
    except RecursionError:
        raise InputError(f'{path}: not a ground-truth sidecar (nested too deeply)') from None
    try:
        return _parse(data, path)
    except InputError as exc:
        raise InputError(f'{path}: {exc}') from None

"""Rig description from a ROS 2 parameter file: cameras, housings, poses, water.

The file is a normal ``ros__parameters`` YAML (the triangulation node loads the
same file). Layout under ``<node>.ros__parameters``::

    frame_id: rig                 # the gravity-aligned rig frame (+z to the zenith)
    water.index: 1.333            # refractive index of the water
    water.air_index: 1.0
    water.surface_height: 0.15    # z of the flat WAI in the rig frame (m)
    water.density: 1000.0         # kg/m^3, for FluidPressure -> depth
    water.atmospheric_pressure: 101325.0
    water.pressure_sensor_z: 0.0  # z of the pressure sensor in the rig frame
    cameras: [left, right]
    left.camera_info_topic: /stereo/left/camera_info
    left.image_topic: /stereo/left/image_raw
    left.position: [x, y, z]      # camera centre in the rig frame (m)
    left.rpy: [roll, pitch, yaw]  # R_rig_cam = Rz(yaw) Ry(pitch) Rx(roll); 0 = looking straight up,
                                  # image right = rig +x, image down = rig +y
    left.housing.normal: [0, 0, 1]            # port normal in the camera optical frame
    left.housing.distances: [0.005, 0.008]    # d0 (centre to port), layer thicknesses (m)
    left.housing.indices: [1.0, 1.49, 1.333]  # mu_0 (inside) ... water
    left.distortion.covariance: [9.0, 0.0, 0.0, 9.0]  # Sigma_x (px^2, row-major 2x2), from learn-distortion
    distortion.kind: mixture      # 'gaussian' (eq. 13) or 'mixture' (eq. 40)
    distortion.alpha: 0.98        # core weight of the mixture
    distortion.tail_scale: 7.0    # tail sigma / core sigma

Nested YAML mappings and dotted keys are equivalent, as in ROS 2. Every value
is validated when read; errors name the parameter.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import yaml_io
from .errors import ParameterError, WavyError
from .estimation.distortion_model import DistortionModel
from .geometry import FlatInterface, FlatPortHousing, LensModel, RefractiveCamera

GRAVITY = 9.80665


@dataclass(frozen=True)
class CameraConfig:
    """One camera of the rig, as read from the parameter file."""

    name: str
    camera_info_topic: str
    image_topic: str
    position: np.ndarray
    rpy: np.ndarray
    housing: FlatPortHousing
    distortion: DistortionModel = DistortionModel.isotropic(3.0, kind='mixture')

    @property
    def R_rig_cam(self) -> np.ndarray:
        return rotation_from_rpy(self.rpy)


@dataclass(frozen=True)
class WaterConfig:
    """The water body: indices, flat-surface height and pressure-to-depth constants."""

    index: float = 1.333
    air_index: float = 1.0
    surface_height: float = 0.15
    density: float = 1000.0
    atmospheric_pressure: float = 101325.0
    pressure_sensor_z: float = 0.0

    def surface_height_from_pressure(self, pressure_pa: float) -> float:
        """WAI height in the rig frame from an absolute pressure reading (Pa)."""
        if not np.isfinite(pressure_pa) or pressure_pa <= 0.0:
            raise ValueError(f'FluidPressure: pressure must be a positive number of Pa, got {pressure_pa}')
        depth = (pressure_pa - self.atmospheric_pressure) / (self.density * GRAVITY)
        if depth <= 0.0:
            raise ValueError(f'FluidPressure: {pressure_pa} Pa is at or above the atmospheric pressure '
                             f'{self.atmospheric_pressure} Pa: the sensor is not under water')
        return self.pressure_sensor_z + depth

    def interface(self, surface_height: float | None = None) -> FlatInterface:
        height = self.surface_height if surface_height is None else surface_height
        return FlatInterface.water_surface(height=height, mu_water=self.index, mu_air=self.air_index)


@dataclass(frozen=True)
class RigConfig:
    """All cameras plus the water."""

    frame_id: str
    water: WaterConfig
    cameras: tuple[CameraConfig, ...]

    def build_cameras(
        self, lenses: Mapping[str, LensModel], *, surface_height: float | None = None,
    ) -> dict[str, RefractiveCamera]:
        """One :class:`RefractiveCamera` per configured camera, from its lens (CameraInfo)."""
        interface = self.water.interface(surface_height)
        out = {}
        for cam in self.cameras:
            if cam.name not in lenses:
                raise ValueError(f'no CameraInfo for camera {cam.name!r} (topic {cam.camera_info_topic})')
            out[cam.name] = RefractiveCamera(
                lens=lenses[cam.name], housing=cam.housing, R_rig_cam=cam.R_rig_cam,
                t_rig_cam=cam.position, interface=interface)
        return out


def rotation_from_rpy(rpy: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (fixed-axis XYZ, as REP 103 / tf2)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


# ------------------------------------------------------------------ parsing
def flatten_parameters(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested mappings -> ROS 2 dotted parameter names.

    ValueError for a mapping reached twice (YAML aliases share one object: walking them
    again and again is what turns a 2 KB file into gigabytes) or nested absurdly deep."""
    flat: dict[str, Any] = {}
    _flatten_into(flat, tree, prefix, set(), 0)
    return flat


def _flatten_into(flat: dict[str, Any], tree: Mapping[str, Any], prefix: str, seen: set[int], depth: int) -> None:
    if id(tree) in seen:
        raise ParameterError(f'parameter {prefix.rstrip(".") or "tree"}: the same mapping appears twice (a YAML alias)')
    if depth > yaml_io.PARAMETER_LIMITS.max_depth:
        raise ParameterError(f'parameter {prefix.rstrip(".")}: nested deeper than '
                             f'{yaml_io.PARAMETER_LIMITS.max_depth} levels')
    seen.add(id(tree))
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            _flatten_into(flat, value, f'{name}.', seen, depth + 1)
        else:
            flat[name] = value


def read_parameter_file(path: str | Path, *, node_name: str | None = None) -> dict[str, Any]:
    """The dotted ``ros__parameters`` of ``node_name`` (or of the only node) in a YAML file.

    The file is refused (ValueError naming it and the key) before anything is built from it
    if it is larger than 1 MB, uses YAML aliases, anchors or merge keys, or has a list longer
    than 10 000 elements (see :mod:`.yaml_io`): every command reads parameter files here, and
    ``run`` does before rcl parses the same file."""
    path = Path(path)
    try:
        doc = yaml_io.read_checked(path, yaml_io.PARAMETER_LIMITS)
    except FileNotFoundError:
        raise FileNotFoundError(f'parameter file not found: {path}') from None
    except IsADirectoryError:
        raise ParameterError(f'{path}: is a directory, not a parameter file') from None
    except yaml.YAMLError as exc:
        raise ParameterError(f'{path}: not valid YAML ({_yaml_problem(exc)})') from None
    if not isinstance(doc, Mapping) or not doc:
        raise ParameterError(f'{path}: expected a mapping of node names to ros__parameters')
    nodes = {k: v for k, v in doc.items() if isinstance(v, Mapping) and 'ros__parameters' in v}
    try:
        key = node_key(nodes, node_name)
    except (ValueError, WavyError) as exc:
        raise ParameterError(f'{path}: {exc}') from None
    return flatten_parameters(nodes[key]['ros__parameters'])


def node_key(keys: Iterable[str], node_name: str | None) -> str:
    """The key of a parameter file's node blocks ``keys`` that holds ``node_name``'s parameters.

    ``node_name`` None: ``/**`` if there is one, else the only block. Otherwise the name itself, or
    a key rcl matches for that node in some namespace (``/name``, ``/**/name``, ``/ns/name``) if
    exactly one does. ValueError naming what is there when none fits."""
    keys = list(keys)
    if node_name is None:
        if '/**' in keys or len(keys) == 1:
            return '/**' if '/**' in keys else keys[0]
        raise ParameterError(f'{len(keys)} nodes with ros__parameters; name one of '
                             f'{", ".join(sorted(keys)) or "(none)"}')
    if node_name in keys:
        return node_name
    base = node_name.rsplit('/', 1)[-1]
    matches = [k for k in keys if k.rsplit('/', 1)[-1] == base]
    if len(matches) == 1:
        return matches[0]
    raise ParameterError(f'no ros__parameters for node {node_name!r} (found {", ".join(sorted(keys)) or "none"})')


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML error in one line: what went wrong and where (``line L, column C``)."""
    if isinstance(exc, yaml.MarkedYAMLError) and exc.problem:
        mark = exc.problem_mark
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
        return f'{exc.problem}{where}'
    return next((line.strip() for line in str(exc).splitlines() if line.strip()), type(exc).__name__)


def _get(params: Mapping[str, Any], name: str, kind: type, default: Any = None) -> Any:
    if name not in params:
        if default is None:
            raise ParameterError(f'parameter {name} is missing')
        return default
    value = params[name]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if kind is list:
        if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                  for v in value):
            raise ParameterError(f'parameter {name} must be a list of numbers, got {value!r}')
        return [float(v) for v in value]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise ParameterError(f'parameter {name} must be a {kind.__name__}, got {value!r}')
    if kind is float and not np.isfinite(value):
        raise ParameterError(f'parameter {name} must be finite, got {value!r}')
    return value


def _vector(params: Mapping[str, Any], name: str, length: int, default: list[float] | None = None) -> np.ndarray:
    values = _get(params, name, list, default)
    if len(values) != length:
        raise ParameterError(f'parameter {name} must have {length} numbers, got {len(values)}')
    return np.asarray(values, dtype=np.float64)


def parse_rig(params: Mapping[str, Any]) -> RigConfig:
    """Validate dotted parameters into a :class:`RigConfig` (ValueError names the parameter)."""
    water = WaterConfig(
        index=_get(params, 'water.index', float, 1.333),
        air_index=_get(params, 'water.air_index', float, 1.0),
        surface_height=_get(params, 'water.surface_height', float, 0.15),
        density=_get(params, 'water.density', float, 1000.0),
        atmospheric_pressure=_get(params, 'water.atmospheric_pressure', float, 101325.0),
        pressure_sensor_z=_get(params, 'water.pressure_sensor_z', float, 0.0),
    )
    for name, low in (('index', 1.0), ('air_index', 1.0), ('density', 1e-9), ('atmospheric_pressure', 0.0)):
        if getattr(water, name) < low:
            raise ParameterError(f'parameter water.{name} must be >= {low}, got {getattr(water, name)}')
    names = params.get('cameras')
    if not isinstance(names, list) or len(names) < 1 or not all(isinstance(n, str) and n for n in names):
        raise ParameterError(f'parameter cameras must be a non-empty list of camera names, got {names!r}')
    if len(set(names)) != len(names):
        raise ParameterError(f'parameter cameras has duplicate names: {names}')
    kind = _get(params, 'distortion.kind', str, 'mixture')
    if kind not in ('gaussian', 'mixture'):
        raise ParameterError(f"parameter distortion.kind must be 'gaussian' or 'mixture', got {kind!r}")
    alpha = _get(params, 'distortion.alpha', float, 0.98)
    tail_scale = _get(params, 'distortion.tail_scale', float, 7.0)
    cameras = []
    for cam in names:
        p = f'{cam}.'
        try:
            housing = FlatPortHousing(
                normal=_vector(params, p + 'housing.normal', 3, [0.0, 0.0, 1.0]),
                distances=tuple(_get(params, p + 'housing.distances', list, [])),
                indices=tuple(_get(params, p + 'housing.indices', list, [water.index])),
            )
        except (ValueError, WavyError) as exc:
            raise ParameterError(f'parameters {p}housing.*: {exc}') from None
        if abs(housing.outer_index - water.index) > 1e-9:
            raise ParameterError(f'parameter {p}housing.indices must end with the water index {water.index}, '
                                 f'got {list(housing.indices)}')
        cov = _vector(params, p + 'distortion.covariance', 4, [9.0, 0.0, 0.0, 9.0]).reshape(2, 2)
        try:
            distortion = DistortionModel(covariance=cov, kind=kind, alpha=alpha, tail_scale=tail_scale)
        except (ValueError, WavyError) as exc:
            raise ParameterError(f'parameters {p}distortion.covariance / distortion.*: {exc}') from None
        cameras.append(CameraConfig(
            name=cam,
            distortion=distortion,
            camera_info_topic=_get(params, p + 'camera_info_topic', str, f'/stereo/{cam}/camera_info'),
            image_topic=_get(params, p + 'image_topic', str, f'/stereo/{cam}/image_raw'),
            position=_vector(params, p + 'position', 3),
            rpy=_vector(params, p + 'rpy', 3, [0.0, 0.0, 0.0]),
            housing=housing,
        ))
    for cam in cameras:
        if cam.position[2] >= water.surface_height:
            raise ParameterError(f'parameter {cam.name}.position is at or above the water surface '
                                 f'(z={cam.position[2]} >= water.surface_height={water.surface_height})')
    return RigConfig(frame_id=_get(params, 'frame_id', str, 'rig'), water=water, cameras=tuple(cameras))


def load_rig(path: str | Path, *, node_name: str | None = None) -> RigConfig:
    """Read and validate the rig section of a ROS 2 parameter file."""
    try:
        return parse_rig(read_parameter_file(path, node_name=node_name))
    except (ValueError, WavyError) as exc:
        raise ParameterError(f'{path}: {exc}') from None

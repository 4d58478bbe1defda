"""The node's ROS 2 parameters: one table of specs, declared with descriptors and ranges.

Rig parameters mirror the dotted names of the params file read by ``rig.parse_rig``
(``frame_id``, ``water.*``, ``cameras``, ``<cam>.*``, ``distortion.*``); node
parameters (``slop``, ``queue_size``, ``image_transport``, ...) are in ``NODE_SPECS``.
The same table validates a params file without ROS (:func:`settings_from_dotted`, used by
``wavy-triangulation run`` for a clean error before the node starts) and the node's
declared values (:func:`declare_parameters` + :func:`read_settings`). Every failure is a
:class:`ParameterError` (a ValueError) whose message names the parameter.

Integer values given for floating-point parameters (``density: 1000``) are accepted, as
``parse_rig`` accepts them; rclpy itself would reject them as a type mismatch.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException, InvalidTopicNameException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.validate_topic_name import validate_topic_name

from ..errors import ParameterError
from ..frames.pairing import DEFAULT_JUMP_NS
from ..pipeline import PipelineParams
from ..rig import RigConfig, parse_rig
from ..vision.front_end import FrontEndParams


@dataclass(frozen=True)
class Spec:
    """One parameter: name, default (None = no default, ``kind`` gives the type), description, limits."""

    name: str
    default: Any
    description: str
    kind: type = float
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    topic: bool = False  # a ROS topic name: checked as rcl will (a bad one must not end in a traceback)

    @property
    def type(self) -> Parameter.Type:
        return {float: Parameter.Type.DOUBLE, int: Parameter.Type.INTEGER, bool: Parameter.Type.BOOL,
                str: Parameter.Type.STRING, list: Parameter.Type.DOUBLE_ARRAY,
                tuple: Parameter.Type.STRING_ARRAY}[self.kind]

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f" (one of {', '.join(self.choices)})" if self.choices else '')
        d = ParameterDescriptor(name=self.name, type=self.type.value, description=text, read_only=self.read_only)
        if self.kind is float and self.low is not None:
            d.floating_point_range = [FloatingPointRange(from_value=float(self.low), to_value=float(self.high))]
        if self.kind is int and self.low is not None:
            d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)]
        return d

    def check(self, value: Any) -> Any:
        """The value converted to this spec's type, or ParameterError naming the parameter."""
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
        if self.kind is float and numeric:
            value = float(value)
        elif self.kind is list and isinstance(value, (list, tuple)) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            value = [float(v) for v in value]
        elif self.kind is tuple and isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
            value = list(value)
        elif not (isinstance(value, self.kind) and (self.kind is bool or not isinstance(value, bool))):
            want = {float: 'a number', int: 'an integer', bool: 'true or false', str: 'a string',
                    list: 'a list of numbers', tuple: 'a list of strings'}[self.kind]
            raise ParameterError(f'parameter {self.name} must be {want}, got {value!r}')
        if self.low is not None and not self.low <= value <= self.high:
            raise ParameterError(f'parameter {self.name} = {value!r} is out of range [{self.low}, {self.high}]')
        if self.choices and value not in self.choices:
            raise ParameterError(f"parameter {self.name} must be one of {', '.join(self.choices)}, got {value!r}")
        if self.topic:
            try:
                validate_topic_name(value)
            except InvalidTopicNameException as exc:
                reason = str(exc).splitlines()[0].removeprefix('Invalid topic name: ').rstrip(':')
                raise ParameterError(f'parameter {self.name} = {value!r} is not a valid topic name: {reason}') from None
        return value


NODE_SPECS = (
    Spec('slop', 0.01, 'approximate-time pairing: max stamp difference within a frame (s)', float, 0.0, 1.0),
    Spec('queue_size', 10, 'approximate-time pairing: images kept per camera while waiting', int, 1, 100),
    Spec('time_jump', DEFAULT_JUMP_NS / 1e9, 'stamps this far from the others are another time line: a jump back '
         'by more restarts the tracks (a looped bag), less far back is reordering (s)', float, 0.05, 3600.0),
    Spec('max_frame_gap', 1.0, 'this long without a frame ends the live tracks: their pixels are stale (s)',
         float, 0.01, 3600.0),
    Spec('processing_queue', 1, 'paired frames waiting for the worker; beyond it the oldest is dropped '
         '(1: always the newest frame, the lowest latency)', int, 1, 100),
    Spec('image_transport', 'auto', "subscribe to raw Image, CompressedImage ('<image_topic>/compressed') or both",
         str, choices=('raw', 'compressed', 'auto')),
    Spec('pressure_topic', '/rig/pressure', 'sensor_msgs/FluidPressure (absolute Pa) -> water height', str,
         topic=True),
    Spec('imu_topic', '/rig/imu', 'sensor_msgs/Imu -> rig attitude (reported in diagnostics)', str, topic=True),
    Spec('use_pressure', True, 'take the water-surface height from the pressure sensor', bool),
    Spec('use_imu', False, 'subscribe to the IMU and report the rig attitude', bool),
    Spec('min_frames', 3, 'publish a track from this many frames on', int, 1, 1000),
    Spec('max_tracks', 300, 'most tracks kept at once', int, 1, 5000),
    Spec('output_frame_id', '', 'frame_id of the outputs (empty: the rig frame_id)', str),
    Spec('box_color_scale', 0.2, 'box side (m) drawn fully red in the MarkerArray', float, 1e-3, 10.0),
    Spec('diagnostics_period', 1.0, 'seconds between /diagnostics messages', float, 0.05, 60.0),
    Spec('warn_period', 1.0, 'the same kind of warning is logged at most once per this many s', float, 0.0, 3600.0),
)
RIG_SPECS = (
    Spec('frame_id', 'rig', 'gravity-aligned rig frame (+z to the zenith) of the outputs', str),
    Spec('water.index', 1.333, 'refractive index of the water', float, 1.0, 2.0),
    Spec('water.air_index', 1.0, 'refractive index of the air', float, 1.0, 2.0),
    Spec('water.surface_height', 0.15, 'z of the flat water surface in the rig frame (m)', float, -100.0, 100.0),
    Spec('water.density', 1000.0, 'water density (kg/m^3) for pressure -> depth', float, 500.0, 2000.0),
    Spec('water.atmospheric_pressure', 101325.0, 'air pressure at the surface (Pa)', float, 0.0, 2e5),
    Spec('water.pressure_sensor_z', 0.0, 'z of the pressure sensor in the rig frame (m)', float, -100.0, 100.0),
    Spec('distortion.kind', 'mixture', 'distortion model (eq. 13 or 40)', str, choices=('gaussian', 'mixture')),
    Spec('distortion.alpha', 0.98, 'core weight of the mixture', float, 0.0, 1.0),
    Spec('distortion.tail_scale', 7.0, 'tail sigma / core sigma', float, 1.0, 100.0),
    Spec('cameras', ['left', 'right'], 'camera names, in view order (restart to change)', tuple, read_only=True),
)


def camera_specs(cam: str) -> tuple[Spec, ...]:
    """The per-camera parameters ``<cam>.*`` (see ``rig.py``)."""
    p = f'{cam}.'
    return (
        Spec(p + 'camera_info_topic', f'/stereo/{cam}/camera_info', 'sensor_msgs/CameraInfo topic', str, topic=True),
        Spec(p + 'image_topic', f'/stereo/{cam}/image_raw', 'raw image topic (compressed: + /compressed)', str,
             topic=True),
        Spec(p + 'position', None, 'camera centre in the rig frame (m), required', list),
        Spec(p + 'rpy', [0.0, 0.0, 0.0], 'R_rig_cam = Rz(yaw) Ry(pitch) Rx(roll) (rad)', list),
        Spec(p + 'housing.normal', [0.0, 0.0, 1.0], 'port normal in the camera optical frame', list),
        Spec(p + 'housing.distances', None, 'd0 (centre to port) then layer thicknesses (m)', list),
        Spec(p + 'housing.indices', None, 'refractive indices, inside ... water', list),
        Spec(p + 'distortion.covariance', [9.0, 0.0, 0.0, 9.0], 'Sigma_x (px^2, row-major 2x2)', list),
    )


def all_specs(cameras: Iterable[str]) -> list[Spec]:
    return [*NODE_SPECS, *RIG_SPECS, *(s for cam in cameras for s in camera_specs(cam))]


@dataclass(frozen=True)
class NodeSettings:
    """Validated node configuration."""

    rig: RigConfig
    values: Mapping[str, Any]

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__['values'][name]
        except KeyError:
            raise AttributeError(name) from None

    @property
    def slop_ns(self) -> int:
        return int(round(self.values['slop'] * 1e9))

    @property
    def frame_id(self) -> str:
        return self.values['output_frame_id'] or self.rig.frame_id

    def pipeline_params(self) -> PipelineParams:
        # live: births matched in the background, so no frame waits for the matcher
        return PipelineParams(front_end=FrontEndParams(max_tracks=self.values['max_tracks'], async_births=True),
                              min_frames=self.values['min_frames'], time_jump_s=self.values['time_jump'],
                              max_gap_s=self.values['max_frame_gap'])


def settings_from_dotted(dotted: Mapping[str, Any]) -> NodeSettings:
    """Validate dotted parameters (a params file's, or the node's) into :class:`NodeSettings`."""
    cams_spec = RIG_SPECS[-1]
    cameras = cams_spec.check(dotted.get('cameras', cams_spec.default))
    values: dict[str, Any] = {}
    for spec in all_specs(cameras):
        if spec.name in dotted and dotted[spec.name] is not None:
            values[spec.name] = spec.check(dotted[spec.name])
        elif spec.default is not None:
            values[spec.name] = spec.default
    if not values['time_jump'] > values['slop']:
        raise ParameterError(f"parameter time_jump ({values['time_jump']:g} s) must be larger than slop "
                             f"({values['slop']:g} s)")
    try:
        rig = parse_rig(values)
        settings = NodeSettings(rig, values)
        settings.pipeline_params()
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    return settings


def declare_parameters(node: Node) -> NodeSettings:
    """Declare every parameter on ``node`` (values from its overrides) and validate them."""
    overrides: dict[str, Parameter] = getattr(node, '_parameter_overrides', {})
    cams = _declare(node, RIG_SPECS[-1], overrides)
    for spec in all_specs(cams):
        if spec.name != 'cameras':
            _declare(node, spec, overrides)
    return read_settings(node)


def _declare(node: Node, spec: Spec, overrides: Mapping[str, Parameter]) -> Any:
    given = overrides.get(spec.name)
    value = spec.default if given is None else given.value
    if given is not None:
        value = spec.check(value)  # clean message for a wrong type or range; converts int -> float
    try:
        if value is None:
            param = node.declare_parameter(spec.name, spec.type, spec.descriptor(), ignore_override=True)
        else:
            param = node.declare_parameter(spec.name, value, spec.descriptor(), ignore_override=True)
    except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
        raise ParameterError(f'parameter {spec.name}: {exc}') from None
    return param.value


def unknown_overrides(node: Node) -> list[str]:
    """Names given to the node (params file, command line) that it does not declare (typos)."""
    overrides = getattr(node, '_parameter_overrides', {})
    return sorted(n for n in overrides if not node.has_parameter(n) and n != 'use_sim_time')


def read_settings(node: Node, changed: Iterable[Parameter] = ()) -> NodeSettings:
    """Validated settings of the node's current parameters, with ``changed`` applied on top."""
    dotted = {name: p.value for name, p in node.get_parameters_by_prefix('').items()
              if p.type_ != Parameter.Type.NOT_SET}
    dotted.update({p.name: p.value for p in changed})
    return settings_from_dotted(dotted)

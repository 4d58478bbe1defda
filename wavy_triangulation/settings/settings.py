"""Dotted parameters validated once into typed settings: the rig, the pipeline, pairing, inputs,
outputs and the node's own (no ROS).

:func:`settings_from_dotted` checks every value against :mod:`.table` (type, range, choices,
topic names, array lengths), refuses names the table does not have (naming the closest one),
applies the rules between parameters (``time_jump`` > ``slop``, every camera below the water
surface (but with ``pose_source`` odometry, where ``water.surface_height`` is a world z), every
housing ending with the water index, a distortion model that can be built, with a pose source a
world frame other than the rig's and outputs not labelled as the rig's) and
builds :class:`Settings`. :func:`load_settings` does the same for a parameter file. Every
problem is a :class:`~wavy_triangulation.errors.ParameterError` of one line naming the
parameter, worded the same for every reader (``replay``, ``run``, the node, ...).
"""
from __future__ import annotations

import array
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ..errors import GeometryError, ParameterError
from ..estimation.distortion_model import DistortionModel
from ..estimation.distortion_shape import SHAPE_CELLS
from ..frames.pose_buffer import PoseBufferParams
from ..frames.rig_pose_source import PoseSourceParams
from ..geometry import FlatPortHousing
from ..pipeline import PipelineParams
from ..rig import CameraConfig, RigConfig, WaterConfig
from .parameter_file import read_parameter_file
from .table import BY_NAME, CAMERA_PARAMETERS, Group, Kind, Parameter, is_ros_parameter
from .topic_name import topic_name_problem

PACKAGE = 'wavy_triangulation'


@dataclass(frozen=True)
class PairingSettings:
    """Approximate-time pairing of the cameras' images: ``slop_ns`` and ``jump_ns`` in ns."""

    slop_ns: int
    queue_size: int
    jump_ns: int


@dataclass(frozen=True)
class InputSettings:
    """Which inputs besides the cameras, and how the images come."""

    image_transport: str
    pressure_topic: str
    use_pressure: bool
    imu_topic: str
    use_imu: bool
    pose_source: str  # none, imu or odometry
    odom_topic: str


@dataclass(frozen=True)
class OutputSettings:
    """How the outputs look (``output_frame_id`` empty: the world frame with a pose source, else the rig's
    ``frame_id``: :attr:`Settings.frame_id`)."""

    output_frame_id: str
    box_color_scale: float
    diagnostics_period: float


@dataclass(frozen=True)
class NodeSettings:
    """The live node's own: its processing queue and how often a kind of warning is logged (s)."""

    processing_queue: int
    warn_period: float


@dataclass(frozen=True)
class Settings:
    """Everything a parameter file configures, validated. ``pose``: where the rig's pose in the world
    comes from (None: ``pose_source`` none, a static rig). ``values``: the validated dotted values
    (defaults filled in; a parameter whose default depends on others is there only when given)."""

    rig: RigConfig
    pipeline: PipelineParams
    pairing: PairingSettings
    inputs: InputSettings
    outputs: OutputSettings
    node: NodeSettings
    values: Mapping[str, Any]
    pose: PoseSourceParams | None = None

    @property
    def frame_id(self) -> str:
        """The frame of the outputs: ``output_frame_id``; when empty, ``world_frame_id`` with a pose source
        (the estimates are in the world frame) and the rig's ``frame_id`` without."""
        if self.outputs.output_frame_id:
            return self.outputs.output_frame_id
        return self.pose.world_frame_id if self.pose is not None else self.rig.frame_id

    @property
    def pressure_topic(self) -> str | None:
        """The pressure topic to read, None when ``use_pressure`` is false."""
        return self.inputs.pressure_topic if self.inputs.use_pressure else None

    @property
    def imu_topic(self) -> str | None:
        """The Imu topic to subscribe to: with ``use_imu`` (diagnostics) or ``pose_source`` imu, else None."""
        return self.inputs.imu_topic if self.inputs.use_imu or self.inputs.pose_source == 'imu' else None

    @property
    def odom_topic(self) -> str | None:
        """The Odometry topic to subscribe to with ``pose_source`` odometry, else None."""
        return self.inputs.odom_topic if self.inputs.pose_source == 'odometry' else None

    @property
    def pose_topics(self) -> dict[str, str | None]:
        """What a bag reader reads for the pose: ``imu_topic`` with ``pose_source`` imu, ``odom_topic`` with
        odometry (the others None), as keyword arguments of ``FrameAssembler`` / ``stereo_frames``."""
        source = self.inputs.pose_source
        return {'imu_topic': self.inputs.imu_topic if source == 'imu' else None, 'odom_topic': self.odom_topic}


_WANT = {Kind.DOUBLE: 'a number', Kind.INTEGER: 'an integer', Kind.BOOL: 'true or false', Kind.STRING: 'a string',
         Kind.DOUBLE_ARRAY: 'a list of numbers', Kind.STRING_ARRAY: 'a list of strings'}


_LISTS = (list, tuple, array.array, np.ndarray)  # array.array: a ROS message's double[]


def _number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def check_value(param: Parameter, name: str, value: Any) -> Any:
    """``value`` of parameter ``name`` (described by ``param``) converted to its type (an integer
    for a double is a float, lists are lists), or ParameterError naming the parameter."""
    kind = param.kind
    if kind is Kind.DOUBLE and _number(value):
        value = float(value)
    elif kind is Kind.INTEGER and isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        value = int(value)
    elif kind is Kind.DOUBLE_ARRAY and isinstance(value, _LISTS) and all(_number(v) for v in value):
        value = [float(v) for v in value]
    elif kind is Kind.STRING_ARRAY and isinstance(value, _LISTS) and all(isinstance(v, str) for v in value):
        value = list(value)
    elif not ((kind is Kind.BOOL and isinstance(value, bool)) or (kind is Kind.STRING and isinstance(value, str))):
        raise ParameterError(f'parameter {name} must be {_WANT[kind]}, got {value!r}')
    if kind is Kind.DOUBLE and not math.isfinite(value) or \
            kind is Kind.DOUBLE_ARRAY and not all(math.isfinite(v) for v in value):
        raise ParameterError(f'parameter {name} must be finite, got {value!r}')
    if param.low is not None:
        above = value > param.low if param.low_open else value >= param.low
        if not (above and value <= param.high):
            raise ParameterError(f'parameter {name} = {value!r} is out of range {param.range_text()}')
    if param.length is not None and len(value) != param.length:
        raise ParameterError(f'parameter {name} must have {param.length} numbers, got {len(value)}')
    if param.choices and value not in param.choices:
        raise ParameterError(f"parameter {name} must be one of {', '.join(param.choices)}, got {value!r}")
    if param.topic:
        problem = topic_name_problem(value)
        if problem is not None:
            raise ParameterError(f'parameter {name} = {value!r} is not a valid topic name: {problem}')
    return value


def parameter_names(cameras: list[str]) -> list[str]:
    """Every parameter name of a rig with ``cameras``, in table order (cameras after the rig's)."""
    top = list(BY_NAME)
    at = top.index('cameras') + 1
    return [*top[:at], *(f'{cam}.{name}' for cam in cameras for name in CAMERA_PARAMETERS), *top[at:]]


def describe(name: str, cameras: list[str]) -> Parameter | None:
    """The table entry of the dotted ``name`` for a rig with ``cameras`` (None: not a parameter)."""
    if name in BY_NAME:
        return BY_NAME[name]
    cam, _, rest = name.partition('.')
    return CAMERA_PARAMETERS.get(rest) if cam in cameras else None


def _camera_names(dotted: Mapping[str, Any]) -> list[str]:
    param = BY_NAME['cameras']
    given = dotted.get('cameras')
    names = param.default if given is None else check_value(param, 'cameras', given)
    if len(names) < 2:  # triangulation: the pipeline needs two views at least
        raise ParameterError(f'parameter cameras must name at least two cameras, got {names}')
    if len(set(names)) != len(names):
        raise ParameterError(f'parameter cameras has duplicate names: {names}')
    reserved = {n.partition('.')[0] for n in BY_NAME}
    for cam in names:
        if not cam or '.' in cam or cam in reserved:
            raise ParameterError(f'parameter cameras: {cam!r} cannot be a camera name (empty, with a dot, or the '
                                 'name of another parameter)')
    return list(names)


def _refuse_unknown(dotted: Mapping[str, Any], cameras: list[str]) -> None:
    known = parameter_names(cameras)
    for name in dotted:
        if describe(name, cameras) is None and not is_ros_parameter(name):
            close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
            hint = f' (did you mean {close[0]}?)' if close else ''
            raise ParameterError(f'parameter {name} is not a parameter of {PACKAGE}{hint}')


def validated_values(dotted: Mapping[str, Any]) -> dict[str, Any]:
    """Every parameter's validated value (given, else the default), by dotted name; ParameterError
    for a wrong type or range, an unknown name or a missing required value."""
    cameras = _camera_names(dotted)
    _refuse_unknown(dotted, cameras)
    values: dict[str, Any] = {}
    for name in parameter_names(cameras):
        param = describe(name, cameras)
        assert param is not None
        given = dotted.get(name)
        if name in dotted and given is None:  # `index:` with nothing after it: not the default, a mistake
            raise ParameterError(f'parameter {name} has no value')
        if given is not None:
            values[name] = check_value(param, name, given)
        elif param.required:
            raise ParameterError(f'parameter {name} is missing')
        elif param.default is not None:
            cam = name.partition('.')[0]
            values[name] = param.default_for(cam) if param.group is Group.CAMERA else param.default
    values['cameras'] = cameras
    return values


def _rig(values: Mapping[str, Any]) -> RigConfig:
    water = WaterConfig(**{n: values[f'water.{n}'] for n in (
        'index', 'air_index', 'surface_height', 'density', 'atmospheric_pressure', 'pressure_sensor_z')})
    cameras = []
    for cam in values['cameras']:
        p = f'{cam}.'
        try:
            housing = FlatPortHousing(normal=np.asarray(values[p + 'housing.normal'], dtype=np.float64),
                                      distances=tuple(values.get(p + 'housing.distances', [])),
                                      indices=tuple(values.get(p + 'housing.indices', [water.index])))
        except (GeometryError, ValueError) as exc:
            raise ParameterError(f'parameters {p}housing.*: {exc}') from None
        if abs(housing.outer_index - water.index) > 1e-9:
            raise ParameterError(f'parameter {p}housing.indices must end with the water index {water.index}, '
                                 f'got {list(housing.indices)}')
        try:
            distortion = DistortionModel(covariance=np.asarray(values[p + 'distortion.covariance']).reshape(2, 2),
                                         kind=values['distortion.kind'], alpha=values['distortion.alpha'],
                                         tail_scale=values['distortion.tail_scale'])
        except ParameterError as exc:  # DistortionModel's own checks (not positive definite, ...)
            raise ParameterError(f'parameters {p}distortion.covariance / distortion.*: {exc}') from None
        shape = tuple(float(x) for x in values.get(p + 'distortion.shape', []))
        cells = SHAPE_CELLS[0] * SHAPE_CELLS[1]
        if shape and (len(shape) != cells or not all(np.isfinite(x) and x > 0 for x in shape)):
            raise ParameterError(f'parameter {p}distortion.shape must be [] or {cells} numbers > 0 (a '
                                 f'{SHAPE_CELLS[0]} x {SHAPE_CELLS[1]} grid), got {list(shape)}')
        position = np.asarray(values[p + 'position'], dtype=np.float64)
        # with odometry the parameter is a world z, which the rig frame's positions cannot be held against
        if values['pose_source'] != 'odometry' and position[2] >= water.surface_height:
            raise ParameterError(f'parameter {p}position is at or above the water surface '
                                 f'(z={position[2]} >= water.surface_height={water.surface_height})')
        cameras.append(CameraConfig(name=cam, camera_info_topic=values[p + 'camera_info_topic'],
                                    image_topic=values[p + 'image_topic'], position=position,
                                    rpy=np.asarray(values[p + 'rpy'], dtype=np.float64), housing=housing,
                                    distortion=distortion, distortion_shape=shape))
    return RigConfig(frame_id=values['frame_id'], water=water, cameras=tuple(cameras))


def _seconds_to_ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


def _pose(values: Mapping[str, Any]) -> PoseSourceParams | None:
    """The pose source of ``pose_source`` (None: none), with the rules between the frames' names."""
    source = values['pose_source']
    if source == 'none':
        return None
    world, rig, out = values['world_frame_id'], values['frame_id'], values['output_frame_id']
    if not world:
        raise ParameterError(f'parameter world_frame_id is empty: pose_source {source} needs the world frame')
    if world == rig:
        raise ParameterError(f'parameter world_frame_id ({world!r}) must differ from frame_id with pose_source '
                             f'{source}: the world frame and the rig body frame are two frames')
    if out == rig:
        raise ParameterError(f'parameter output_frame_id = {out!r} names the rig body frame, but with pose_source '
                             f'{source} the outputs are in the world frame: leave it empty (world_frame_id '
                             f'{world!r}) or name the world frame')
    buffer = PoseBufferParams(max_age_s=values['pose.max_age'], max_gap_s=values['pose.max_gap'],
                              jump_m=values['pose.jump_m'], jump_rad=values['pose.jump_rad'])
    return PoseSourceParams(source=source, world_frame_id=world, imu_rpy=tuple(values['imu.rpy']),
                            use_yaw=values['imu.use_yaw'], buffer=buffer)


def settings_from_dotted(dotted: Mapping[str, Any]) -> Settings:
    """Validate dotted parameters (a parameter file's, or the node's) into :class:`Settings`
    (module docstring). A name given without a value (None) is a ParameterError, not the default."""
    values = validated_values(dotted)
    if not values['time_jump'] > values['slop']:
        raise ParameterError(f"parameter time_jump ({values['time_jump']:g} s) must be larger than slop "
                             f"({values['slop']:g} s)")
    if values['landmarks.retain'] < values['landmarks.publish_lost']:
        raise ParameterError(f"parameter landmarks.retain ({values['landmarks.retain']:g} s) must be at least "
                             f"landmarks.publish_lost ({values['landmarks.publish_lost']:g} s)")
    base = PipelineParams()
    if not all(-1.0 < c < 1.0 for c in values['distortion.cross_view']):
        raise ParameterError(f"parameter distortion.cross_view = {values['distortion.cross_view']} must be "
                             'correlations in (-1, 1)')
    base = replace(base, accumulator=replace(base.accumulator, lag1=values['distortion.lag1'],
                                             cross_view=tuple(values['distortion.cross_view'])))
    pipeline = replace(base, min_frames=values['min_frames'],
                       front_end=replace(base.front_end, max_tracks=values['max_tracks'],
                                         lag1=values['distortion.lag1']),
                       online=replace(base.online, enabled=values['distortion.online'],
                                      forgetting_s=values['distortion.forgetting'],
                                      shape_cells=SHAPE_CELLS if values['distortion.online_shape'] else (1, 1)),
                       time_jump_s=values['time_jump'], max_gap_s=values['max_frame_gap'],
                       landmarks=replace(base.landmarks, publish_lost_s=values['landmarks.publish_lost'],
                                         retain_s=values['landmarks.retain'],
                                         max_landmarks=values['landmarks.max_landmarks']))
    return Settings(
        rig=_rig(values), pipeline=pipeline,
        pairing=PairingSettings(slop_ns=_seconds_to_ns(values['slop']), queue_size=values['queue_size'],
                                jump_ns=_seconds_to_ns(values['time_jump'])),
        inputs=InputSettings(**{n: values[n] for n in (
            'image_transport', 'pressure_topic', 'use_pressure', 'imu_topic', 'use_imu', 'pose_source', 'odom_topic')}),
        outputs=OutputSettings(**{n: values[n] for n in ('output_frame_id', 'box_color_scale', 'diagnostics_period')}),
        node=NodeSettings(processing_queue=values['processing_queue'], warn_period=values['warn_period']),
        values=MappingProxyType(values), pose=_pose(values))


def load_settings(path: str | Path, *, node_name: str | None = None) -> Settings:
    """The validated settings of ``node_name``'s block (None: ``/**`` or the only one) of a
    parameter file; ParameterError prefixed with the file's path."""
    dotted = read_parameter_file(path, node_name=node_name)
    try:
        return settings_from_dotted(dotted)
    except ParameterError as exc:
        raise ParameterError(f'{path}: {exc}') from None

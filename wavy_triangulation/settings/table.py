"""The one table of every parameter of ``wavy_triangulation`` (a ``ros__parameters`` file, the node).

Each :class:`Parameter` says its name, type, default, range, unit, description and the group
it configures. Camera parameters (group ``camera``) exist once per name in ``cameras``, as
``<camera>.<name>``; a ``{camera}`` in their default is that camera's name. This module is
plain data: the settings module validates a file's values against it, the node declares its
ROS parameters (descriptors with these ranges) from it, and the documentation's settings
table is generated from it (:mod:`.docs`). It imports nothing of the package, so every module
may take its defaults from here (:func:`default`).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any


class Kind(enum.Enum):
    """A parameter's type (the ROS parameter types the table uses)."""

    DOUBLE = 'double'
    INTEGER = 'integer'
    BOOL = 'bool'
    STRING = 'string'
    DOUBLE_ARRAY = 'double[]'
    STRING_ARRAY = 'string[]'


class Group(enum.Enum):
    """What a parameter configures (the settings dataclass that holds it)."""

    RIG = 'rig'
    CAMERA = 'camera'
    PIPELINE = 'pipeline'
    PAIRING = 'pairing'
    INPUTS = 'inputs'
    OUTPUTS = 'outputs'
    NODE = 'node'
    POSE = 'pose'


class Change(enum.Enum):
    """What a running node does when the parameter changes."""

    LIVE = 'live'          # applied at once
    REBUILD = 'rebuild'    # the pipeline is rebuilt from the new settings: the tracks restart
    RESTART = 'restart'    # subscriptions: takes effect when the node restarts


@dataclass(frozen=True)
class Parameter:
    """One parameter. ``default`` None: required, unless ``default_text`` says what stands in for it
    (a value that depends on others). ``low``/``high``: the closed range ``[low, high]`` of a number
    (``low_open``: ``(low, high]``); ``length``: the number of elements of a ``double[]``."""

    name: str
    group: Group
    kind: Kind
    default: Any
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    length: int | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    topic: bool = False  # a ROS topic name (checked by rcl's rules)
    default_text: str = ''
    change: Change | None = None  # None: by the group (:attr:`on_change`)

    @property
    def on_change(self) -> Change:
        """What a running node does when this parameter changes: an input's topic or switch needs a
        restart (the subscriptions), pairing, outputs and the node's own are applied at once, the rig,
        the pipeline and the pose (the world frame, the IMU's mounting) rebuild the pipeline."""
        if self.change is not None:
            return self.change
        if self.topic or self.group is Group.INPUTS:
            return Change.RESTART
        if self.group in (Group.PAIRING, Group.OUTPUTS, Group.NODE):
            return Change.LIVE
        return Change.REBUILD

    @property
    def required(self) -> bool:
        return self.default is None and not self.default_text

    def range_text(self) -> str:
        """The range as written in messages and the docs: ``[1, 100]``, ``(0.0, 1.0]``, or ''."""
        if self.low is None:
            return ''
        return f"{'(' if self.low_open else '['}{self.low!r}, {self.high!r}]"

    def default_for(self, camera: str) -> Any:
        """The default of ``<camera>.<name>`` (``{camera}`` replaced)."""
        if isinstance(self.default, str):
            return self.default.replace('{camera}', camera)
        return self.default


_R, _C, _P, _Q, _I, _O, _N, _W = (Group.RIG, Group.CAMERA, Group.PIPELINE, Group.PAIRING, Group.INPUTS,
                                  Group.OUTPUTS, Group.NODE, Group.POSE)
_D, _INT, _B, _S, _DA, _SA = (Kind.DOUBLE, Kind.INTEGER, Kind.BOOL, Kind.STRING, Kind.DOUBLE_ARRAY,
                              Kind.STRING_ARRAY)

PARAMETERS: tuple[Parameter, ...] = (
    # the rig: frame, water, distortion model, cameras
    Parameter('frame_id', _R, _S, 'rig', "the rig's body frame (the cameras' poses are in it; Odometry's "
              "child_frame_id), gravity-aligned (+z to the zenith) when the rig is level; the outputs' frame "
              'without a pose source'),
    Parameter('water.index', _R, _D, 1.333, 'refractive index of the water', low=1.0, high=2.0),
    Parameter('water.air_index', _R, _D, 1.0, 'refractive index of the air', low=1.0, high=2.0),
    Parameter('water.surface_height', _R, _D, 0.15, 'z of the flat water surface: in the rig frame without a pose '
              'source, in the world frame with one (pose_source imu: the world origin is the rig origin at rest); '
              'replaced by the pressure sensor when use_pressure, except with pose_source imu (the pressure then '
              "gives the rig's heave)", 'm', -100.0, 100.0),
    Parameter('water.density', _R, _D, 1000.0, 'water density, for pressure -> depth', 'kg/m^3', 500.0, 2000.0),
    Parameter('water.atmospheric_pressure', _R, _D, 101325.0, 'air pressure at the surface', 'Pa', 0.0, 2e5),
    Parameter('water.pressure_sensor_z', _R, _D, 0.0, 'z of the pressure sensor in the rig frame (the sensor is '
              'at (0, 0, z))', 'm', -100.0, 100.0),
    Parameter('distortion.kind', _R, _S, 'mixture', 'distortion model: Gaussian (eq. 13) or mixture (eq. 40)',
              choices=('gaussian', 'mixture')),
    Parameter('distortion.alpha', _R, _D, 0.98, 'core weight of the mixture', low=0.0, high=1.0, low_open=True),
    Parameter('distortion.tail_scale', _R, _D, 7.0, 'tail sigma / core sigma of the mixture', low=1.0,
              high=100.0, low_open=True),
    # AR(1) lag-1 of the distortion: the prior of the boxes' correlation correction. Default 0.7: the paper's
    # pool has lag-1 ~0.6 but a correlation time of ~9 frames (a tail slower than an AR(1)'s); the AR(1) whose
    # VIF(n) matches that over the young tracks' n = 3-5 frames has lag-1 0.66-0.74. Too low a prior makes
    # every young box over-confident; too high only widens them until the tracks' own data take over.
    Parameter('distortion.lag1', _P, _D, 0.7, "AR(1) lag-1 temporal autocorrelation of the distortion: the "
              "boxes' correlation correction starts from it until the tracks' own residuals inform it "
              '(learn-distortion measures it)', low=0.0, high=0.99),
    Parameter('distortion.online', _P, _B, True, "estimate each view's Sigma_x and the lag-1 correlation online "
              "from the landmarks' residuals (the cameras' distortion.covariance and distortion.lag1 are the "
              'prior it starts from); false: keep them fixed'),
    Parameter('distortion.forgetting', _P, _D, 5.0, 'forgetting time of the online distortion statistics: '
              'frames older than this weigh 1/e', 's', 0.1, 600.0),
    Parameter('distortion.online_shape', _P, _B, True, 'with distortion.online: also follow how the distortion '
              "varies over each image (the cameras' distortion.shape, a grid of variance ratios to Sigma_x, is the "
              'prior it starts from); false: keep the shape fixed'),
    Parameter('distortion.cross_view', _P, _DA, [0.0, 0.0], 'correlation of the distortion between the views '
              '(corresponding pixels, image x and y, each in (-1, 1)): the boxes account for it (learn-distortion '
              'measures it)', length=2),
    Parameter('cameras', _R, _SA, ['left', 'right'], 'camera names, in view order (restart to change)',
              read_only=True),
    # per camera: <camera>.<name>
    Parameter('camera_info_topic', _C, _S, '/stereo/{camera}/camera_info', 'sensor_msgs/CameraInfo topic',
              topic=True),
    Parameter('image_topic', _C, _S, '/stereo/{camera}/image_raw',
              "image topic (sensor_msgs/Image; CompressedImage on `<image_topic>/compressed`)", topic=True),
    Parameter('position', _C, _DA, None, 'camera centre in the rig frame', 'm', length=3),
    Parameter('rpy', _C, _DA, [0.0, 0.0, 0.0], 'R_rig_cam = Rz(yaw) Ry(pitch) Rx(roll); 0: looking straight '
              'up, image right = rig +x', 'rad', length=3),
    Parameter('housing.normal', _C, _DA, [0.0, 0.0, 1.0], 'port normal in the camera optical frame', length=3),
    Parameter('housing.distances', _C, _DA, None, 'd0 (centre to port), then the layer thicknesses', 'm',
              default_text='[] (the lens in the water)'),
    Parameter('housing.indices', _C, _DA, None, 'refractive indices, inside ... water (ends with water.index)',
              default_text='[water.index]'),
    Parameter('distortion.covariance', _C, _DA, [9.0, 0.0, 0.0, 9.0], 'Sigma_x, row-major 2x2 (learn-distortion '
              'measures it)', 'px^2', length=4),
    Parameter('distortion.shape', _C, _DA, None, "how the distortion varies over the image: the variance's ratio "
              'to Sigma_x on a grid of 4 x 3 cells, row by row from the top left (12 numbers > 0; the gates, the '
              "likelihood and the boxes weigh each landmark with its place's; learn-distortion measures it)",
              default_text='[] (the same everywhere)'),
    # the pipeline
    Parameter('min_frames', _P, _INT, 3, 'publish a track from this many frames on', low=1, high=1000),
    Parameter('max_tracks', _P, _INT, 300, 'most tracks kept at once', low=1, high=5000),
    Parameter('landmarks.publish_lost', _P, _D, 1.0, 'a landmark whose track was lost is still published (its '
              'last point and box) this long after its last measurement', 's', 0.0, 3600.0),
    Parameter('landmarks.retain', _P, _D, 30.0, 'a landmark is kept this long after its last measurement for a new '
              'track to continue it (re-association), then forgotten', 's', 0.0, 86400.0),
    Parameter('landmarks.max_landmarks', _P, _INT, 3000, 'most landmarks kept at once (the oldest not tracked '
              'are forgotten first)', low=1, high=100000),
    Parameter('max_frame_gap', _P, _D, 1.0, 'this long without a frame ends the live tracks (their pixels are '
              'stale)', 's', 0.01, 3600.0, change=Change.LIVE),
    # pairing of the cameras' images (time_jump: the pipeline's too)
    Parameter('slop', _Q, _D, 0.01, 'approximate-time pairing: most stamp difference within a frame', 's',
              0.0, 1.0),
    Parameter('queue_size', _Q, _INT, 10, 'approximate-time pairing: images kept per camera while waiting',
              low=1, high=100),
    Parameter('time_jump', _Q, _D, 0.5, 'stamps this far from the others are another time line: a jump back by '
              'more restarts the tracks (a looped bag), less far back is reordering; larger than slop', 's',
              0.05, 3600.0),
    # inputs
    Parameter('image_transport', _I, _S, 'auto', "subscribe to raw Image, CompressedImage "
              "(`<image_topic>/compressed`) or both (the node)", choices=('raw', 'compressed', 'auto')),
    Parameter('pressure_topic', _I, _S, '/rig/pressure', 'sensor_msgs/FluidPressure (absolute) -> water height',
              topic=True),
    Parameter('use_pressure', _I, _B, True, 'take the water-surface height from the pressure sensor'),
    Parameter('imu_topic', _I, _S, '/rig/imu', 'sensor_msgs/Imu -> rig attitude (reported in diagnostics with '
              "use_imu; the rig's pose with pose_source imu)", topic=True),
    Parameter('use_imu', _I, _B, False, 'subscribe to the IMU and report the rig attitude in diagnostics'),
    # the rig's pose in the world (frames/rig_pose_source.py)
    Parameter('pose_source', _W, _S, 'none', "where the rig's pose in the world frame comes from: none (a static "
              'rig, outputs in frame_id), imu (attitude from imu_topic, heave from the pressure with use_pressure) '
              'or odometry (odom_topic)', choices=('none', 'imu', 'odometry'), change=Change.RESTART),
    Parameter('odom_topic', _W, _S, '/rig/odom', "nav_msgs/Odometry -> the rig's pose in world_frame_id "
              '(pose_source odometry)', topic=True),
    Parameter('world_frame_id', _W, _S, 'odom', 'gravity-aligned world frame (+z to the zenith) of the rig pose '
              "and, with a pose source, of the outputs; Odometry's header.frame_id must be it"),
    Parameter('imu.rpy', _W, _DA, [0.0, 0.0, 0.0], 'IMU mounting in the rig frame: R_rig_imu = Rz(yaw) Ry(pitch) '
              "Rx(roll); the rig's attitude is R_world_imu R_rig_imu^T (pose_source imu)", 'rad', length=3),
    Parameter('imu.use_yaw', _W, _B, True, "take the IMU's heading (false: roll and pitch only, for an IMU without "
              'a trustworthy heading)'),
    Parameter('pose.max_age', _W, _D, 0.1, 'a frame after the newest pose sample takes it up to this long after it '
              '(later: no pose, the frame is not measured)', 's', 0.0, 10.0, low_open=True, change=Change.LIVE),
    Parameter('pose.max_gap', _W, _D, 0.5, 'pose samples further apart than this around a frame give it no pose '
              '(the source dropped out)', 's', 0.0, 10.0, low_open=True, change=Change.LIVE),
    Parameter('pose.jump_m', _W, _D, 0.5, 'a step of the rig position between consecutive pose samples larger '
              'than this is a discontinuity (odometry reset): new landmarks from there', 'm', 0.0, 1000.0,
              low_open=True, change=Change.LIVE),
    Parameter('pose.jump_rad', _W, _D, 0.35, 'a turn of the rig between consecutive pose samples larger than this is '
              'a discontinuity: new landmarks from there', 'rad', 0.0, 3.15, low_open=True, change=Change.LIVE),
    # outputs
    Parameter('output_frame_id', _O, _S, '', 'frame_id of the outputs (empty: world_frame_id with a pose source, '
              'else frame_id)'),
    Parameter('box_color_scale', _O, _D, 0.2, 'box side drawn fully red in the MarkerArray', 'm', 1e-3, 10.0),
    Parameter('diagnostics_period', _O, _D, 1.0, 'time between /diagnostics messages (the node)', 's',
              0.05, 60.0),
    # the node
    Parameter('processing_queue', _N, _INT, 1, 'paired frames waiting for the worker; beyond it the oldest is '
              'dropped (1: always the newest frame)', low=1, high=100),
    Parameter('warn_period', _N, _D, 1.0, 'the same kind of warning is logged at most once per this long', 's',
              0.0, 3600.0),
)

BY_NAME: dict[str, Parameter] = {p.name: p for p in PARAMETERS if p.group is not Group.CAMERA}
CAMERA_PARAMETERS: dict[str, Parameter] = {p.name: p for p in PARAMETERS if p.group is Group.CAMERA}

# parameters rclpy declares on every node (time source, type description service) or on request
# (QoS overrides of publishers and subscriptions): a parameter file may set them
ROS_PARAMETERS = ('use_sim_time', 'start_type_description_service')
ROS_PARAMETER_PREFIXES = ('qos_overrides.',)


def default(name: str) -> Any:
    """The table's default of the (non-camera) parameter ``name``: the one source of every default."""
    return BY_NAME[name].default


def is_ros_parameter(name: str) -> bool:
    """Is ``name`` one of rclpy's own node parameters (not the package's)?"""
    return name in ROS_PARAMETERS or name.startswith(ROS_PARAMETER_PREFIXES)

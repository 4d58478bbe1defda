"""The rig's pose in the world frame at each camera's stamp, from the vehicle's sensors (no ROS).

Messages in (duck-typed nav_msgs/Odometry, sensor_msgs/Imu, pressure readings), per frame one
:class:`~wavy_triangulation.frames.pose_buffer.RigPose` per camera and the water surface's
height in the world out (:meth:`RigPoseSource.frame`). The world frame is gravity-aligned, +z to
the zenith; ``R_world_rig`` is the rig body frame's attitude in it; the pressure sensor sits at
``s = (0, 0, water.pressure_sensor_z)`` in the rig frame and its depth is
``d(p) = (p - p_atm) / (rho g)`` (``rig.WaterConfig.surface_height_from_pressure``).

* ``odometry``: ``pose.pose`` of an Odometry is the rig origin ``t_world_rig`` and attitude in the
  world. A sample whose ``header.frame_id`` is not ``world_frame_id`` is refused (its geometry is
  another frame's); a ``child_frame_id`` other than the rig's ``frame_id`` is taken as the rig's
  body frame and said once. The water height is ``h_w = (t_world_rig + R_world_rig s).z + d(p)``
  at the frame's stamp with the pressure, else ``water.surface_height`` (a world z).
* ``imu``: ``Imu.orientation`` is ``R_world_imu`` (REP 145); the mounting ``R_rig_imu`` is
  ``Rz(yaw) Ry(pitch) Rx(roll)`` of ``imu.rpy``, so ``R_world_rig = R_world_imu R_rig_imuᵀ``
  (without its heading when ``use_yaw`` is false: ``geometry.rotations.without_yaw``). The world
  origin is the rig origin at rest and the surface is at ``h_w = water.surface_height``; a moored
  buoy heaves without moving sideways, so with the pressure the rig origin is
  ``(0, 0, h_w - d(p) - (R_world_rig s).z)``, else ``(0, 0, 0)``.

Poses are interpolated to each camera's own stamp (:class:`~.pose_buffer.PoseBuffer`), and so is
the pressure (:class:`~.pressure_buffer.PressureBuffer`, the same limits). A frame without a pose
(no sample yet, stale, a gap; with ``imu`` and the pressure also a missing or stale reading) gets
``poses`` None and one problem line, said once per run of frames that share its reason
(``repeated`` after that). A refused sample is one line (consecutive refusals for the same reason:
said once); a discontinuity (an odometry reset) is one line and a new ``epoch`` in the poses.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..errors import GeometryError, InputError
from ..geometry.rotations import matrix_to_quaternion, quaternion_to_matrix, rotation_from_rpy, unit_quaternion, \
    without_yaw
from ..rig import WaterConfig
from ..settings.table import default
from .input_problem import InputProblem, ProblemKind, without_numbers
from .pose_buffer import PoseBuffer, PoseBufferParams, RigPose
from .pressure_buffer import PressureBuffer
from .stamps import stamp_ns as header_stamp_ns

PoseSourceKind = Literal['imu', 'odometry']
_NS = 1e-9


@dataclass(frozen=True)
class PoseSourceParams:
    """Where the rig's pose comes from (``source``), the world frame's name, the IMU's mounting
    (``imu_rpy``, rad) and whether its heading is used, and the limits of the interpolation."""

    source: PoseSourceKind
    world_frame_id: str = default('world_frame_id')
    imu_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    use_yaw: bool = default('imu.use_yaw')
    buffer: PoseBufferParams = field(default_factory=PoseBufferParams)

    def __post_init__(self) -> None:
        if self.source not in ('imu', 'odometry'):
            raise ValueError(f"PoseSourceParams.source must be 'imu' or 'odometry', got {self.source!r}")

    @property
    def R_rig_imu(self) -> np.ndarray:
        return rotation_from_rpy(np.asarray(self.imu_rpy, dtype=np.float64))


@dataclass
class FramePose:
    """One frame's poses (per camera; None: none could be had), its water height in the world (None:
    ``water.surface_height``) and the problem lines met making them."""

    poses: list[RigPose] | None
    surface_height: float | None
    problems: list[InputProblem] = field(default_factory=list)


class RigPoseSource:
    """Pose samples in, per-frame poses out (module docstring). ``use_pressure``: pressure readings
    come (:meth:`add_pressure`); the topics only name the inputs in problem lines."""

    def __init__(self, params: PoseSourceParams, water: WaterConfig, *, rig_frame_id: str, use_pressure: bool,
                 odom_topic: str = 'Odometry', imu_topic: str = 'Imu', pressure_topic: str = 'FluidPressure') -> None:
        self.params, self.water, self.rig_frame_id, self.use_pressure = params, water, rig_frame_id, use_pressure
        self._topics: dict[str, str] = {'odometry': odom_topic, 'imu': imu_topic, 'pressure': pressure_topic}
        self._poses = PoseBuffer(params.buffer)
        self._pressure = PressureBuffer(params.buffer)
        self._R_imu_T = params.R_rig_imu.T
        self._refusal: dict[str, str] = {}       # kind -> the reason of its last refused sample (said once)
        self._children: set[str] = set()          # child_frame_ids other than the rig's, said once each
        self._no_pose: str | None = None          # the reason of the previous frame without a pose
        self._no_height: str | None = None        # the reason of the previous frame without a pressure (odometry)

    # ------------------------------------------------------------ state
    @property
    def epoch(self) -> int:
        """The number of discontinuities so far (the poses carry it)."""
        return self._poses.epoch

    @property
    def newest_ns(self) -> int | None:
        """The stamp of the newest pose sample kept (None: none yet)."""
        return self._poses.newest_ns

    @property
    def sensor(self) -> np.ndarray:
        """``s``: the pressure sensor in the rig frame."""
        return np.array([0.0, 0.0, self.water.pressure_sensor_z])

    def set_params(self, params: PoseSourceParams, water: WaterConfig) -> None:
        """New settings from now on: new limits keep the samples; another source, world frame or
        IMU mounting forgets them and starts a new epoch (the poses are another frame's)."""
        if dataclasses.replace(params, buffer=self.params.buffer) != self.params:
            if len(self._poses):
                self._poses.clear()
                self._poses.epoch += 1
            self._R_imu_T = params.R_rig_imu.T
        self._poses.params = self._pressure.params = params.buffer
        self.params, self.water = params, water

    def ready(self, stamp_ns: int) -> bool:
        """Has every input this source interpolates a sample at or after ``stamp_ns``?"""
        newest = [self._poses.newest_ns] + ([self._pressure.newest_ns] if self.use_pressure else [])
        return all(n is not None and n >= stamp_ns for n in newest)

    # ------------------------------------------------------------ input
    def add_odometry(self, msg: Any) -> list[InputProblem]:
        """Keep an Odometry's pose (module docstring); the problem lines."""
        topic = self._topics['odometry']
        if self.params.source != 'odometry':
            return []
        try:
            stamp = header_stamp_ns(msg.header)
            frame, child = str(msg.header.frame_id), str(msg.child_frame_id)
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            t = np.array([float(p.x), float(p.y), float(p.z)])
            q = np.array([float(o.x), float(o.y), float(o.z), float(o.w)])
        except (AttributeError, TypeError, ValueError) as exc:
            return self._refused('odometry', f'{topic}: not a nav_msgs/Odometry ({type(exc).__name__}: {exc})')
        if frame != self.params.world_frame_id:
            return self._refused('odometry', f'{topic} at {stamp * _NS:.3f} s: header.frame_id {frame!r} is not '
                                 f'world_frame_id {self.params.world_frame_id!r}: sample refused')
        out = []
        if child != self.rig_frame_id and child not in self._children:
            self._children.add(child)
            line = (f"{topic}: child_frame_id {child!r} is not the rig's frame_id {self.rig_frame_id!r}: taken as "
                    'the rig body frame')
            out.append(InputProblem('odometry', line, without_numbers(line)))
        return out + self._add('odometry', stamp, q, t)

    def add_imu(self, msg: Any) -> list[InputProblem]:
        """Keep an Imu's attitude as the rig's (module docstring); the problem lines."""
        topic = self._topics['imu']
        if self.params.source != 'imu':
            return []
        try:
            stamp = header_stamp_ns(msg.header)
            o = msg.orientation
            q = unit_quaternion([float(o.x), float(o.y), float(o.z), float(o.w)], name='Imu orientation')
            cov = msg.orientation_covariance
            if len(cov) and float(cov[0]) == -1.0:
                raise InputError('Imu has no orientation estimate (orientation_covariance[0] = -1)')
        except (GeometryError, InputError) as exc:
            return self._refused('imu', f'{topic}: {exc}: sample refused')
        except (AttributeError, TypeError, ValueError) as exc:
            return self._refused('imu', f'{topic}: not a sensor_msgs/Imu ({type(exc).__name__}: {exc})')
        rot = quaternion_to_matrix(q) @ self._R_imu_T
        if not self.params.use_yaw:
            rot = without_yaw(rot)
        return self._add('imu', stamp, matrix_to_quaternion(rot), np.zeros(3))

    def add_pressure(self, stamp_ns: int, pressure_pa: float) -> list[InputProblem]:
        """Keep a valid pressure reading (Pa; the caller checked it is under water); the problem lines."""
        if not self.use_pressure:
            return []
        line = self._pressure.add(stamp_ns, pressure_pa)
        return [] if line is None else [InputProblem('pressure', f"{self._topics['pressure']}: {line}",
                                                     without_numbers(line))]

    def _add(self, kind: ProblemKind, stamp: int, q: np.ndarray, t: np.ndarray) -> list[InputProblem]:
        epoch = self._poses.epoch
        line = self._poses.add(stamp, q, t)
        if line is None:
            self._refusal.pop(kind, None)
            return []
        if self._poses.epoch != epoch:  # a discontinuity: the sample is kept, the landmarks start anew
            self._refusal.pop(kind, None)
            text = f'{self._topics[kind]}: {line}'
            return [InputProblem('pose', text, without_numbers(line))]
        return self._refused(kind, f'{self._topics[kind]}: {line}')

    def _refused(self, kind: ProblemKind, text: str) -> list[InputProblem]:
        reason = without_numbers(text)
        repeated = self._refusal.get(kind) == reason
        self._refusal[kind] = reason
        return [InputProblem(kind, text, reason, repeated=repeated)]

    # ------------------------------------------------------------ output
    def frame(self, stamps_ns: list[int]) -> FramePose:
        """The poses of a frame at its cameras' ``stamps_ns`` and its water height in the world."""
        imu = self.params.source == 'imu'
        poses = []
        for stamp in stamps_ns:
            pose = self._poses.at(stamp)
            if isinstance(pose, str):
                return self._without_pose(f"{self._topics[self.params.source]}: {pose}")
            if imu:
                z = 0.0
                if self.use_pressure:
                    pressure = self._pressure.at(stamp)
                    if isinstance(pressure, str):
                        return self._without_pose(f"{self._topics['pressure']}: {pressure}: no rig heave "
                                                  '(pose_source imu with use_pressure)')
                    z = self.water.surface_height - self._depth(pressure) - float((pose.rotation @ self.sensor)[2])
                pose = dataclasses.replace(pose, translation=np.array([0.0, 0.0, z]))
            poses.append(pose)
        self._no_pose = None
        out = FramePose(poses, self.water.surface_height)
        if not imu and self.use_pressure:
            pressure = self._pressure.at(stamps_ns[0])
            if isinstance(pressure, str):
                line = f"{self._topics['pressure']}: {pressure}: the water height is water.surface_height"
                reason = without_numbers(line)
                out.problems.append(InputProblem('pressure', line, reason, repeated=reason == self._no_height))
                self._no_height = reason
            else:
                self._no_height = None
                first = poses[0]
                out.surface_height = float((first.translation + first.rotation @ self.sensor)[2]) + \
                    self._depth(pressure)
        return out

    def _depth(self, pressure_pa: float) -> float:
        """``d(p)``: the sensor's depth under the surface (m)."""
        return self.water.surface_height_from_pressure(pressure_pa) - self.water.pressure_sensor_z

    def _without_pose(self, text: str) -> FramePose:
        reason = without_numbers(text)
        repeated, self._no_pose = reason == self._no_pose, reason
        height = self.water.surface_height if self.params.source == 'imu' else None
        return FramePose(None, height, [InputProblem('pose', text, reason, repeated=repeated)])

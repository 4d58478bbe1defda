"""Input messages -> paired multi-camera frames with their problems (no ROS; the bag reader and the node feed it).

In: per camera of the rig (``view``, rig order) its images -- sensor_msgs/Image or
CompressedImage (decoded here, :mod:`~wavy_triangulation.frames.image_decode`) or pixels
already decoded -- and its CameraInfo; the water pressure in Pa (FluidPressure -> water
height, unless pressure is disabled); the Imu (the rig's attitude, kept for the caller); with a
pose source (``pose``) the Odometry or the Imu and the pressure give each frame its rig poses
(:mod:`~wavy_triangulation.frames.rig_pose_source`). Messages are duck-typed (rclpy, rosbags or
test doubles alike).

Out: :class:`StereoFrame`\\ s, from the ``add_*`` calls. Images are paired across cameras by
:class:`~wavy_triangulation.frames.pairing.ApproximateTimePairer` (duplicates, reordering,
stray stamps and loops: see there). An image that cannot be decoded never reaches the pairer
(its stamp may be as broken as its data). A camera whose images come on both transports (raw
and compressed) keeps the first that delivered; the other's are counted
(``report.other_transport``), not decoded, and said once. Each frame carries the lenses, water height and
refused CameraInfos current when it comes out. With ``hold_frames`` (a bag) a paired frame is
held until a message logged after its newest stamp arrives -- a CameraInfo logged at the
image's own stamp, after it, still belongs to that frame -- and, with a pose source, until the
source has a sample at or after that stamp or the log is ``max_age`` past it (so its pose is
interpolated, not the newest sample held; its lenses are those of when the log passed it);
:meth:`FrameAssembler.finish` releases the last;
without (the live node) each frame comes out as soon as it is paired.

With a pose source every frame has ``pose_required``, and ``poses`` per camera at its own stamp
(None: no pose, the line in its problems) and ``surface_height`` the surface's z in the world.

Problems are one line each (:class:`InputProblem`): given ``on_problem``, each goes there as it
is met (the node warns at once); otherwise each goes into the next frame's ``problems``, and
those after the last frame into ``report.problems``. A CameraInfo refused for the same reason
as the previous one is said once (``repeated`` for ``on_problem``). ``report``
(:class:`InputReport`) counts what came in per topic and what became of it.
"""
from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..errors import ImageDecodeError, InputError
from ..geometry import LensModel
from ..rig import RigConfig, WaterConfig
from .image_decode import decode_image
from .imu import attitude_from_imu
from ..settings.table import default
from .input_problem import InputProblem, ProblemKind
from .pairing import DEFAULT_JUMP_NS, DEFAULT_SLOP_NS, ApproximateTimePairer, PairingStats
from .rig_pose_source import PoseSourceParams, RigPoseSource
from .stamps import stamp_ns as header_stamp_ns
from .stereo_frame import StereoFrame

__all__ = ['FrameAssembler', 'InputProblem', 'InputReport', 'ProblemKind', 'compressed_topic']

Transport = Literal['raw', 'compressed']


@dataclass
class InputReport:
    """What a :class:`FrameAssembler` was given: messages per topic, images decoded or not per camera
    topic, frames paired, the pairer's counters, and problem lines no frame carried (after the last one)."""

    messages: dict[str, int] = field(default_factory=dict)
    decoded: dict[str, int] = field(default_factory=dict)
    undecodable: dict[str, int] = field(default_factory=dict)
    other_transport: dict[str, int] = field(default_factory=dict)  # a camera's second transport: not decoded
    frames: int = 0
    pairing: PairingStats = field(default_factory=PairingStats)
    problems: list[str] = field(default_factory=list)


def _count(counts: dict[str, int], topic: str) -> None:
    counts[topic] = counts.get(topic, 0) + 1


def compressed_topic(image_topic: str) -> str:
    """The image_transport topic of the compressed images of ``image_topic``."""
    return image_topic.rstrip('/') + '/compressed'


class FrameAssembler:
    """Messages in, paired :class:`StereoFrame` s out (module docstring).

    ``slop_ns``, ``queue_size``, ``jump_ns``: the pairing (see ``ApproximateTimePairer``).
    ``pressure_topic`` None: no water height from pressure (frames carry None). ``imu_topic`` and
    ``odom_topic`` name the Imu and the Odometry in counts and problem lines (and :attr:`topics`).
    ``pose``: the rig's pose source (None: a static rig). ``hold_frames``: hold each frame until the
    log passes its stamp (a bag, which gives ``log_time_ns``) rather than emit it when paired.
    """

    def __init__(self, rig: RigConfig, *, hold_frames: bool, slop_ns: int = DEFAULT_SLOP_NS,
                 queue_size: int = default('queue_size'), jump_ns: int = DEFAULT_JUMP_NS,
                 pressure_topic: str | None = default('pressure_topic'),
                 imu_topic: str | None = None, odom_topic: str | None = None, pose: PoseSourceParams | None = None,
                 on_problem: Callable[[InputProblem], None] | None = None, report: InputReport | None = None) -> None:
        self.rig = rig
        self.hold_frames = hold_frames
        self.pressure_topic = pressure_topic
        self.imu_topic = imu_topic
        self.odom_topic = odom_topic
        self.pose_source = None if pose is None else RigPoseSource(
            pose, rig.water, rig_frame_id=rig.frame_id, use_pressure=pressure_topic is not None,
            odom_topic=odom_topic or 'Odometry', imu_topic=imu_topic or 'Imu',
            pressure_topic=pressure_topic or 'FluidPressure')
        self.report = report if report is not None else InputReport()
        self._on_problem = on_problem
        cams = rig.cameras
        self._image_topics = [{'raw': c.image_topic, 'compressed': compressed_topic(c.image_topic)} for c in cams]
        self._info_topics = {c.name: c.camera_info_topic for c in cams}
        self._names = [c.name for c in cams]
        self._pairer = ApproximateTimePairer(len(cams), slop_ns=slop_ns, queue_size=queue_size, jump_ns=jump_ns,
                                             stats=self.report.pairing)
        self._lenses: dict[str, LensModel] = {}
        self._info_keys: dict[str, tuple] = {}    # camera -> the fields of its current lens's CameraInfo
        self._refused: dict[str, str] = {}        # camera -> why its latest CameraInfo was refused
        self.surface_height: float | None = None  # from the latest valid pressure reading
        self.attitude: tuple[float, float, float] | None = None  # roll, pitch, yaw of the latest valid Imu
        self._problems: list[str] = []            # for the next frame (without on_problem)
        self._held: deque[StereoFrame] = deque()  # paired, waiting for the log to pass them (hold_frames)
        self._sealed = 0                          # the leading held frames the log has passed (lenses set)
        self._transport: list[Transport | None] = [None] * len(cams)  # per camera, the first that delivered
        self._routes: dict[str, tuple[str, Any]] = {}
        for view, topics in enumerate(self._image_topics):
            for transport, topic in topics.items():
                self._routes[topic] = ('image', (view, transport))
        for name, topic in self._info_topics.items():
            self._routes[topic] = ('camera_info', name)
        if pressure_topic is not None:
            self._routes[pressure_topic] = ('pressure', None)
        if imu_topic is not None:
            self._routes[imu_topic] = ('imu', None)
        if odom_topic is not None:
            self._routes[odom_topic] = ('odometry', None)

    # ------------------------------------------------------------ state
    @property
    def pairer(self) -> ApproximateTimePairer:
        """The approximate-time pairer (its ``stats`` survive :meth:`set_pairing` and :meth:`reset`)."""
        return self._pairer

    @property
    def lenses(self) -> dict[str, LensModel]:
        """The current lens of every camera that has had a valid CameraInfo (a copy)."""
        return dict(self._lenses)

    @property
    def refused(self) -> dict[str, str]:
        """Why the latest CameraInfo of a camera was refused, per camera without a valid one since (a copy)."""
        return dict(self._refused)

    @property
    def topics(self) -> list[str]:
        """Every topic :meth:`add` takes: each camera's raw and compressed images and CameraInfo, then the
        pressure, Imu and Odometry topics (when given)."""
        return list(self._routes)

    @property
    def image_topics(self) -> frozenset[str]:
        """Every camera's raw and compressed image topics."""
        return frozenset(t for view in self._image_topics for t in view.values())

    def set_pairing(self, *, slop_ns: int, queue_size: int, jump_ns: int) -> None:
        """Pair with new settings from now on (the images waiting for a partner are forgotten; the counters go on)."""
        self._pairer = ApproximateTimePairer(len(self._names), slop_ns=slop_ns, queue_size=queue_size,
                                             jump_ns=jump_ns, stats=self._pairer.stats)

    def set_water(self, water: WaterConfig) -> None:
        """Convert pressure to water height with ``water`` from the next reading on (a live parameter
        change; the cameras and their topics change on a restart only)."""
        self.rig = dataclasses.replace(self.rig, water=water)
        if self.pose_source is not None:
            self.pose_source.set_params(self.pose_source.params, water)

    def set_pose(self, pose: PoseSourceParams | None) -> None:
        """New pose limits, world frame or IMU mounting from now on (a live parameter change; whether
        there is a pose source, and which, changes on a restart only)."""
        src = self.pose_source
        if src is not None and pose is not None and pose.source == src.params.source:
            src.set_params(pose, self.rig.water)

    def reset(self) -> None:
        """Forget every image waiting for its partner and the held frames (lenses, water height, poses stay)."""
        self._pairer.reset()
        self._held.clear()
        self._sealed = 0

    # ------------------------------------------------------------ input
    def add(self, topic: str, message: Any, *, log_time_ns: int | None = None) -> list[StereoFrame]:
        """Feed a message of one of :attr:`topics` (a bag's); the frames it completes."""
        kind, target = self._routes[topic]
        if kind == 'image':
            view, transport = target
            return self.add_image(view, message, transport=transport, log_time_ns=log_time_ns)
        if kind == 'camera_info':
            return self.add_camera_info(target, message, log_time_ns=log_time_ns)
        if kind == 'pressure':
            header = getattr(message, 'header', None)
            return self.add_pressure(float(message.fluid_pressure), log_time_ns=log_time_ns,
                                     stamp_ns=None if header is None else header_stamp_ns(header))
        if kind == 'odometry':
            return self.add_odometry(message, log_time_ns=log_time_ns)
        return self.add_imu(message, log_time_ns=log_time_ns)

    def add_image(self, view: int, image: Any, *, transport: Transport = 'raw', stamp_ns: int | None = None,
                  log_time_ns: int | None = None) -> list[StereoFrame]:
        """Feed camera ``view``'s image: a message of ``transport`` (stamped by its header unless ``stamp_ns``
        is given) or its (H, W) uint8 grey pixels (``stamp_ns`` then required); the frames it completes."""
        topic = self._image_topics[view][transport]
        out = self._arrive(topic, log_time_ns)
        if self._transport[view] is None:
            self._transport[view] = transport
        elif self._transport[view] != transport:  # both transports of one camera: the first one is kept
            if topic not in self.report.other_transport:
                kept = self._image_topics[view][self._transport[view]]
                self._problem(InputProblem('transport', f'camera {self._names[view]}: images on {topic} too: kept '
                                           f'{kept} (the first that delivered), the others are not decoded',
                                           'a second transport', camera=self._names[view]))
            _count(self.report.other_transport, topic)
            return out
        if isinstance(image, np.ndarray):
            if stamp_ns is None:
                raise TypeError('add_image: decoded pixels need their stamp_ns')
            pixels, stamp = image, int(stamp_ns)
        else:
            stamp = header_stamp_ns(image.header) if stamp_ns is None else int(stamp_ns)
            try:
                pixels = decode_image(image)
            except ImageDecodeError as exc:
                _count(self.report.undecodable, topic)
                self._problem(InputProblem('image', f'{topic} at {stamp / 1e9:.3f} s: {exc}: image skipped', str(exc),
                                           camera=self._names[view]))
                return out
        _count(self.report.decoded, topic)
        sets = self._pairer.add(view, stamp, pixels)
        self._pairing_problems()
        for stamps, images in sets:
            out += self._paired(StereoFrame(stamps, list(images), {}, None, []), log_time_ns)
        return out

    def add_camera_info(self, camera: str, message: Any, *, log_time_ns: int | None = None) -> list[StereoFrame]:
        """Feed ``camera``'s CameraInfo: its lens from now on, or the reason it was refused; the frames released."""
        topic = self._info_topics[camera]
        out = self._arrive(topic, log_time_ns)
        key = _camera_info_key(message)
        if key is not None and key == self._info_keys.get(camera) and camera not in self._refused:
            return out  # the usual case: the same CameraInfo with every image
        try:
            lens = LensModel.from_camera_info(message)
        except InputError as exc:
            reason = str(exc)
            self._problem(InputProblem('camera_info', f'{topic}: CameraInfo refused: {reason}', reason,
                                       camera=camera, repeated=self._refused.get(camera) == reason))
            self._refused[camera] = reason
            return out
        self._lenses[camera] = lens
        self._refused.pop(camera, None)
        if key is not None:
            self._info_keys[camera] = key
        return out

    def add_pressure(self, pressure_pa: float, *, stamp_ns: int | None = None,
                     log_time_ns: int | None = None) -> list[StereoFrame]:
        """Feed a water pressure reading (Pa): the water height from now on (ignored when pressure is
        disabled), and with a pose source the reading at ``stamp_ns`` (its header's); the frames released."""
        if self.pressure_topic is None:
            return []
        if self.pose_source is not None and stamp_ns is not None:
            try:
                self.rig.water.surface_height_from_pressure(float(pressure_pa))
            except InputError:
                pass  # said below
            else:
                self._problems_of(self.pose_source.add_pressure(stamp_ns, float(pressure_pa)))
        out = self._arrive(self.pressure_topic, log_time_ns)
        try:
            self.surface_height = self.rig.water.surface_height_from_pressure(float(pressure_pa))
        except InputError as exc:
            self._problem(InputProblem('pressure', f'{self.pressure_topic}: {exc}: kept the previous water height',
                                       str(exc)))
        return out

    def add_imu(self, message: Any, *, log_time_ns: int | None = None) -> list[StereoFrame]:
        """Feed an Imu: the rig's attitude (:attr:`attitude`) from its orientation, and with pose_source
        imu the rig's pose sample; the frames released."""
        topic = self.imu_topic or 'Imu'
        src = self.pose_source
        if src is not None:
            self._problems_of(src.add_imu(message))
        out = self._arrive(topic, log_time_ns)
        try:
            self.attitude = attitude_from_imu(message)
        except (InputError, AttributeError, TypeError, ValueError) as exc:
            if src is None or src.params.source != 'imu':  # else the pose source said it
                reason = str(exc) if isinstance(exc, InputError) else f'not a sensor_msgs/Imu ({exc})'
                self._problem(InputProblem('imu', f'{topic}: {reason}', reason))
        return out

    def add_odometry(self, message: Any, *, log_time_ns: int | None = None) -> list[StereoFrame]:
        """Feed an Odometry: with pose_source odometry the rig's pose sample; the frames released."""
        if self.pose_source is not None:
            self._problems_of(self.pose_source.add_odometry(message))
        return self._arrive(self.odom_topic or 'Odometry', log_time_ns)

    def release_held(self) -> list[StereoFrame]:
        """The held frames, complete as they are (the input broke off, or ended)."""
        held, sealed, self._held, self._sealed = list(self._held), self._sealed, deque(), 0
        return [self._complete(frame if k < sealed else self._seal(frame)) for k, frame in enumerate(held)]

    def finish(self) -> list[StereoFrame]:
        """The end of the input: the held frame; the problems no frame carried go to ``report.problems``."""
        out = self.release_held()
        self._pairing_problems()
        self.report.problems += self._problems
        self._problems = []
        return out

    # ------------------------------------------------------------ inside
    def _arrive(self, topic: str, log_time_ns: int | None) -> list[StereoFrame]:
        """Count a message; the held frames the log has moved past."""
        _count(self.report.messages, topic)
        return self._release(log_time_ns) if self._held and log_time_ns is not None else []

    def _paired(self, frame: StereoFrame, log_time_ns: int | None) -> list[StereoFrame]:
        if not self.hold_frames:
            return [self._finish(frame)]
        self._held.append(frame)
        return self._release(log_time_ns)

    def _release(self, log_time_ns: int | None) -> list[StereoFrame]:
        """The held frames, oldest first, that the log has passed (a later frame was paired, or a message
        logged after their newest stamp came: their lenses are set then) and whose pose can be had
        (:meth:`_pose_ready`)."""
        held = self._held
        passed = len(held) - 1 + int(log_time_ns is not None and log_time_ns > max(held[-1].stamps_ns))
        while self._sealed < passed:
            self._seal(held[self._sealed])
            self._sealed += 1
        out = []
        while self._sealed and self._pose_ready(max(held[0].stamps_ns), log_time_ns):
            out.append(self._complete(held.popleft()))
            self._sealed -= 1
        return out

    def _pose_ready(self, newest_ns: int, log_time_ns: int | None) -> bool:
        """No pose source, or it has a sample at or after ``newest_ns``, or the log is ``max_age`` past it
        (the sample will not come: the frame takes what there is)."""
        src = self.pose_source
        if src is None or src.ready(newest_ns):
            return True
        return log_time_ns is not None and log_time_ns > newest_ns + int(src.params.buffer.max_age_s * 1e9)

    def _finish(self, frame: StereoFrame) -> StereoFrame:
        return self._complete(self._seal(frame))

    def _seal(self, frame: StereoFrame) -> StereoFrame:
        """The frame with the current lenses, water height and refused CameraInfos."""
        frame.lenses, frame.surface_height, frame.lens_problems = dict(self._lenses), self.surface_height, \
            dict(self._refused)
        return frame

    def _complete(self, frame: StereoFrame) -> StereoFrame:
        """The (sealed) frame with, with a pose source, its poses and world water height, and the problems
        met since the previous frame was finished."""
        if self.pose_source is not None:
            got = self.pose_source.frame(frame.stamps_ns)
            frame.pose_required, frame.poses, frame.surface_height = True, got.poses, got.surface_height
            self._problems_of(got.problems)
        frame.problems, self._problems = self._problems, []
        self.report.frames += 1
        return frame

    def _problem(self, problem: InputProblem) -> None:
        if self._on_problem is not None:
            self._on_problem(problem)
        elif not problem.repeated:
            self._problems.append(problem.text)

    def _problems_of(self, problems: Iterable[InputProblem]) -> None:
        for problem in problems:
            self._problem(problem)

    def _pairing_problems(self) -> None:
        for line in self._pairer.take_problems():
            self._problem(InputProblem('pairing', line, line))


def _camera_info_key(message: Any) -> tuple | None:
    """The fields of a CameraInfo that make its lens (None if it has not got them)."""
    try:
        return (tuple(map(float, message.k)), tuple(map(float, message.d)), message.distortion_model,
                message.width, message.height)
    except (AttributeError, TypeError, ValueError):
        return None

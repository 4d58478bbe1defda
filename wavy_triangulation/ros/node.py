"""``triangulation_node``: the live ROS 2 node around :class:`~wavy_triangulation.pipeline.Pipeline`.

Subscriptions (sensor-data QoS, best effort: matches reliable and best-effort publishers):
every camera's ``image_topic`` (sensor_msgs/Image) and/or ``image_topic/compressed``
(CompressedImage) per ``image_transport`` ('auto': both; each camera locks onto the first
that delivers), its ``camera_info_topic``; ``pressure_topic`` (FluidPressure -> water
height) if ``use_pressure``; ``imu_topic`` (Imu -> rig attitude, reported in diagnostics) if
``use_imu`` or ``pose_source`` imu (then the rig's pose too); ``odom_topic`` (nav_msgs/Odometry ->
the rig's pose) if ``pose_source`` odometry.

The input callbacks only feed the frame assembler (``frames.FrameAssembler``: decoding,
approximate-time pairing with ``slop``, ``queue_size``, lenses, water height, attitude), so they
return within milliseconds; each frame paired goes at once to a short queue
(``processing_queue``; when the worker falls behind the oldest set is dropped and counted)
that one worker thread processes in order and publishes on ``wavy_triangulation/points`` (PointCloud2),
``wavy_triangulation/boxes`` (MarkerArray) and ``wavy_triangulation/track_pixels`` (PointCloud2 of every
live track's pixels: a few bytes per track, cheap), and with a pose source
``wavy_triangulation/rig_pose`` (PoseStamped in the world frame) for each frame that had a pose.
``/diagnostics`` reports rate, tracks alive, latency (publish time - left image stamp, node clock),
the pose source, the newest pose sample's age and the pose problems, drops and errors every
``diagnostics_period``. ``~/reset`` (std_srvs/Trigger) restarts the tracks. The output topics
(``outputs.topics``) are relative to the node's namespace (``-r __ns:=/rig1`` publishes
``/rig1/wavy_triangulation/points``), except ``/diagnostics``; every message is serialised by
``outputs.encoders`` and published as bytes, the bytes ``replay`` writes.

Every bad input (undecodable image, unknown encoding, size mismatch, missing or refused
CameraInfo, a lost frame, duplicate, reordered or stray stamps, a loop back in time) is one
warning line, the same kind at most once per ``warn_period``; the node keeps running. An
undecodable image never reaches the pairer. When no frame has been processed for
``max_frame_gap`` seconds, the live tracks are ended (their pixels are stale) and
``tracks_alive`` drops to 0. Parameters are validated at start-up (a bad
file: one error line, exit code 2) and on every change (rejected with the reason).
"""
from __future__ import annotations

import dataclasses
import re
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from nav_msgs.msg import Odometry
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, FluidPressure, Image, Imu
from std_srvs.srv import Trigger

from ..errors import ParameterError, WavyError
from ..frames import FrameAssembler, InputProblem, StereoFrame, compressed_topic
from ..frames.stamps import stamp_ns
from ..outputs.encoders import DiagnosticLevel, OutputEncoder, diagnostics, distortion_diagnostics
from ..outputs.topics import BOXES, DIAGNOSTICS, OUTPUT_TOPICS, POINTS, RIG_POSE, TRACK_PIXELS
from ..pipeline import FrameEstimates, Pipeline
from ..vision import birth_worker
from ..settings.settings import Settings, describe
from ..settings.table import PARAMETERS, Change, Group
from . import dds_profile, graph_check, node_args
from .parameters import declare_parameters, live_pipeline_params, read_settings
from .player import message_class

NODE_NAME = 'triangulation_node'
_NUMBER = re.compile(r'-?\d+(\.\d+)?')
_POSE_PARAMETERS = frozenset(p.name for p in PARAMETERS if p.group is Group.POSE)


@dataclass
class NodeStats:
    """Counters since start (the diagnostics and the benchmark read them)."""

    images: int = 0
    decode_errors: int = 0
    frames_processed: int = 0
    frames_skipped: int = 0
    clouds_published: int = 0
    points_published: int = 0
    tracks_alive: int = 0
    problems: int = 0
    warnings: int = 0
    input_errors: int = 0
    pose_problems: int = 0     # refused pose samples, discontinuities, frames without a pose
    frames_dropped_busy: int = 0
    mass_losses: int = 0       # frames that lost more than landmarks.mass_loss_fraction of the tracks
    landmarks: dict[str, Any] = field(default_factory=dict)  # the last frame's LandmarkCounts values
    last_mass_loss: str = ''   # the problem line of the last mass loss (counts by reason)


class TriangulationNode(Node):
    """The live node (module docstring). Raises :class:`ParameterError` on invalid parameters."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._lock = threading.RLock()
        self._last_warn: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self.log_lines: deque[str] = deque(maxlen=200)  # every warning/error line logged
        self.stats = NodeStats()
        self.latencies_ms: deque[float] = deque(maxlen=900)
        self.processing_ms: deque[float] = deque(maxlen=900)
        self.settings: Settings = declare_parameters(self)  # an unknown name too: ParameterError
        s = self.settings
        self.pipeline = Pipeline(s.rig, live_pipeline_params(s))
        # the executor thread (image callbacks) waits for the GIL while the worker runs numpy: at the
        # default 5 ms switch interval an image callback could wait 10-20 ms under load; 1 ms
        # hands the GIL over sooner (bench/live_latency.py p95)
        sys.setswitchinterval(min(sys.getswitchinterval(), 0.001))
        fe = self.pipeline.params.front_end
        if fe.async_births and fe.birth_worker == 'process':
            birth_worker.warm_up()  # ~1 s of imports, done before the first frame arrives
        # each frame out as soon as it is paired (latency); every input problem warned as it is met
        self.frames = FrameAssembler(s.rig, hold_frames=False, slop_ns=s.pairing.slop_ns,
                                     queue_size=s.pairing.queue_size, jump_ns=s.pairing.jump_ns,
                                     pressure_topic=s.pressure_topic, imu_topic=s.inputs.imu_topic,
                                     odom_topic=s.inputs.odom_topic, pose=s.pose,
                                     on_problem=self._on_input_problem)
        self._last_frame_at: float | None = None  # monotonic time of the last processed frame
        # at the last diagnostics: start, clouds, input errors, drops, pose problems
        self._window = (time.monotonic(), 0, 0, 0, 0)
        self._mass_losses_seen = 0
        self._pending: deque[StereoFrame] = deque()
        self._jumps_seen = 0
        self._wake = threading.Condition(self._lock)
        self._busy = False
        self._reset_pending = False
        self._stopping = False
        self._pipeline_lock = threading.Lock()
        self._worker = threading.Thread(target=self._work, name='triangulation_worker', daemon=True)
        self._worker.start()
        self._subscribe()
        # names relative to the namespace (outputs.topics): one node per rig under /rig1, /rig2 keeps its own
        self.output_pubs = {t: self.create_publisher(message_class(t.msgtype), t.name, 10) for t in OUTPUT_TOPICS
                            if t is not RIG_POSE or s.pose is not None}
        self.points_pub, self.boxes_pub = self.output_pubs[POINTS], self.output_pubs[BOXES]
        self.tracks_pub, self.diag_pub = self.output_pubs[TRACK_PIXELS], self.output_pubs[DIAGNOSTICS]
        self._encoder: OutputEncoder | None = None
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._diag_timer = self.create_timer(s.outputs.diagnostics_period, self.publish_diagnostics)
        # a second instance or another publisher on our topics: warned, rarely (graph_check)
        graph_check.watch(self, tuple(self.output_pubs[t].topic_name for t in (POINTS, BOXES, TRACK_PIXELS, RIG_POSE)
                                      if t in self.output_pubs), self.log_lines)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(f'{len(s.rig.cameras)} cameras ({", ".join(c.name for c in s.rig.cameras)}), '
                               f'frame {s.frame_id!r}, slop {s.pairing.slop_ns / 1e6:.1f} ms, '
                               f'transport {s.inputs.image_transport}, pose source {s.inputs.pose_source}')

    # ------------------------------------------------------------ set-up
    def _subscribe(self) -> None:
        s, qos = self.settings.inputs, qos_profile_sensor_data
        for view, cam in enumerate(self.settings.rig.cameras):
            if s.image_transport in ('raw', 'auto'):
                self.create_subscription(Image, cam.image_topic,
                                         lambda m, v=view: self.on_image(m, v, 'raw'), qos)
            if s.image_transport in ('compressed', 'auto'):
                self.create_subscription(CompressedImage, compressed_topic(cam.image_topic),
                                         lambda m, v=view: self.on_image(m, v, 'compressed'), qos)
            self.create_subscription(CameraInfo, cam.camera_info_topic,
                                     lambda m, name=cam.name: self.on_camera_info(m, name), qos)
        if s.use_pressure:
            self.create_subscription(FluidPressure, s.pressure_topic, self.on_pressure, qos)
        if self.settings.imu_topic is not None:  # use_imu, or pose_source imu
            self.create_subscription(Imu, self.settings.imu_topic, self.on_imu, qos)
        if self.settings.odom_topic is not None:  # best effort matches reliable odometry publishers too
            self.create_subscription(Odometry, self.settings.odom_topic, self.on_odometry, qos)

    def _warn(self, key: str, text: str) -> None:
        """Log ``text`` unless the same kind was logged less than ``warn_period`` ago."""
        self.stats.warnings += 1
        now = time.monotonic()
        period = self.settings.node.warn_period if hasattr(self, 'settings') else 1.0
        if now - self._last_warn.get(key, -1e18) < period:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        n = self._suppressed.pop(key, 0)
        line = text + (f' (+{n} similar since the last report)' if n else '')
        self._last_warn[key] = now
        self.log_lines.append(line)
        self.get_logger().warning(line)

    def _input_error(self, key: str, text: str) -> None:
        self.stats.input_errors += 1
        self._warn(key, text)

    # ------------------------------------------------------------ inputs
    def on_camera_info(self, msg: CameraInfo, name: str) -> None:
        with self._lock:
            self._queue(self.frames.add_camera_info(name, msg))

    def on_pressure(self, msg: FluidPressure) -> None:
        with self._lock:
            self._queue(self.frames.add_pressure(float(msg.fluid_pressure), stamp_ns=stamp_ns(msg.header)))

    def on_imu(self, msg: Imu) -> None:
        with self._lock:
            self._queue(self.frames.add_imu(msg))

    def on_odometry(self, msg: Odometry) -> None:
        with self._lock:
            self._queue(self.frames.add_odometry(msg))

    def on_image(self, msg: Image | CompressedImage, view: int, transport: str) -> None:
        """Feed one camera image to the assembler; queue every frame it completes."""
        with self._lock:
            self.stats.images += 1
            frames = self.frames.add_image(view, msg, transport=transport)
            jumps = self.frames.pairer.stats.time_jumps
            if jumps != self._jumps_seen:  # a loop back in time: the tracks restart with the new time line
                self._pending.clear()
                self._reset_pending = True
                self._jumps_seen = jumps
            self._queue(frames)

    def _queue(self, frames: list[StereoFrame]) -> None:
        """Queue paired frames for the worker (holding ``_lock``), dropping the oldest beyond ``processing_queue``."""
        for frame in frames:
            self._pending.append(frame)
            if len(self._pending) > self.settings.node.processing_queue:
                self._pending.popleft()
                self.stats.frames_dropped_busy += 1
                self._warn('busy', 'processing is falling behind: oldest paired frame dropped '
                           f'(processing_queue {self.settings.node.processing_queue})')
            self._wake.notify()

    def _on_input_problem(self, problem: InputProblem) -> None:
        """One warning per kind of input problem (the assembler's lines); the pairer's are counted as drops,
        not as bad input."""
        if problem.kind == 'pairing':
            self._warn('pair:' + _NUMBER.sub('#', problem.text), problem.text)
            return
        if problem.kind == 'transport':  # a camera on both transports ('auto'): said once, not bad input
            self._warn(f'transport:{problem.camera}', problem.text)
            return
        if problem.kind == 'pose' or (self.frames.pose_source is not None and problem.kind in ('imu', 'odometry')):
            self.stats.pose_problems += 1
            if problem.kind == 'pose':  # no pose for a frame, a discontinuity: each sort warned on its own
                self._warn('pose:' + problem.reason, problem.text)
                return
        if problem.kind == 'image':  # never fed to the pairer: its stamp may be as broken
            self.stats.decode_errors += 1
            self.stats.frames_skipped += 1
            key = 'decode:' + _NUMBER.sub('#', problem.reason)
        else:
            key = {'camera_info': f'info:{problem.camera}', 'odometry': f'odometry:{problem.reason}'}.get(
                problem.kind, problem.kind)
        self._input_error(key, problem.text)

    def _work(self) -> None:
        """The worker thread: process queued frames in order until the node is destroyed."""
        while True:
            with self._lock:
                while not self._pending and not self._stopping:
                    if not self._wake.wait(timeout=self.settings.pipeline.max_gap_s / 4):
                        self._end_stale_tracks()
                if self._stopping:
                    return
                frame, self._busy = self._pending.popleft(), True
                reset, self._reset_pending = self._reset_pending, False
            skipped = False
            try:
                # never take _lock while holding _pipeline_lock: a parameter change takes them the other
                # way round (_lock, then _pipeline_lock), and the two would wait for each other
                with self._pipeline_lock:
                    if reset:
                        self.pipeline.reset()
                    skipped = self._process(frame)
            except Exception as exc:  # noqa: BLE001 - a bug must not stop the node; say what it was
                if self._stopping or not self.context.ok():
                    return  # shutting down (SIGINT): the frame in hand is abandoned
                self.get_logger().error(f'frame at {frame.stamp_ns / 1e9:.3f} s failed: {type(exc).__name__}: {exc}')
            finally:
                with self._lock:
                    self.stats.frames_skipped += 1 if skipped else 0
                    self._busy = False
                    self._wake.notify_all()

    def wait_idle(self, timeout_s: float = 5.0) -> bool:
        """Wait until every queued frame has been processed (tests, benchmarks)."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self._pending or self._busy:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._wake.wait(left)
        return True

    def _process(self, frame: StereoFrame) -> bool:
        """Process one frame and publish its outputs (the worker, holding ``_pipeline_lock`` only).
        True if the pipeline skipped it (a duplicate or out-of-order stamp: nothing published)."""
        t0 = time.perf_counter()
        est = self.pipeline.process(frame)
        for problem in est.problems:
            self.stats.problems += 1
            self._warn('pipeline:' + _NUMBER.sub('#', problem), problem)
        self._last_frame_at = time.monotonic()
        if est.skipped:  # a duplicate or out-of-order frame: nothing new to publish
            return True
        now = self.publish_estimates(est)  # latency: image stamp -> PointCloud2 published
        self.processing_ms.append(1e3 * (time.perf_counter() - t0))
        self.latencies_ms.append((now - est.stamp_ns) / 1e6)
        self.stats.frames_processed += 1
        self.stats.clouds_published += 1
        self.stats.points_published += len(est)
        self.stats.tracks_alive = est.tracks_alive
        self.stats.landmarks = est.landmarks.as_values()
        if est.landmarks.mass_loss:
            self.stats.mass_losses += 1
            self.stats.last_mass_loss = next((p for p in est.problems if 'lost in one frame' in p), '')
        return False

    def publish_estimates(self, est: FrameEstimates) -> int:
        """Publish a frame's outputs: the bytes of ``outputs.encoders`` (those ``replay`` writes), points
        first. Returns the node-clock time (ns) right after the points went out."""
        s, src = self.settings, self.frames.pose_source
        world = src.params.world_frame_id if src is not None else None  # the running source's
        frame = self.output_frame_id
        enc = self._encoder
        if enc is None or (enc.frame_id, enc.box_color_scale_m, enc.world_frame_id) != (
                frame, s.outputs.box_color_scale, world):
            enc = self._encoder = OutputEncoder(frame_id=frame, box_color_scale_m=s.outputs.box_color_scale,
                                                world_frame_id=world)
        sent_ns = 0
        for topic, data in enc.frame_items(est):  # each encoded as it goes out: the points first
            pub = self.output_pubs.get(topic)
            if pub is None:  # a rig pose without a pose source at start-up (pose_source: at the next start)
                continue
            pub.publish(data)
            if topic is POINTS:
                sent_ns = self.get_clock().now().nanoseconds
        return sent_ns

    @property
    def output_frame_id(self) -> str:
        """The outputs' frame: ``output_frame_id``, else the running pose source's world frame, else the rig's
        (``Settings.frame_id``, but of the pose source the node started with)."""
        s, src = self.settings, self.frames.pose_source
        return s.outputs.output_frame_id or (src.params.world_frame_id if src is not None else s.rig.frame_id)

    # ------------------------------------------------------------ control and reporting
    def reset_tracks(self) -> None:
        """Forget every track and every image waiting for its partner."""
        with self._lock:
            self._pending.clear()
            self.frames.reset()
            self._reset_pending = True

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.reset_tracks()
        response.success, response.message = True, 'tracks restarted'
        self.get_logger().info('tracks restarted (~/reset)')
        return response

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        try:
            new = read_settings(self, params)
        except ParameterError as exc:
            self.log_lines.append(f'parameter change rejected: {exc}')
            self.get_logger().warning(f'parameter change rejected: {exc}')
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock, self._pipeline_lock:
            old, self.settings = self.settings, new
            changed = {k for k in new.values if new.values[k] != old.values.get(k)}
            cameras = [c.name for c in new.rig.cameras]
            how = {k: describe(k, cameras).on_change for k in changed}  # the table says (settings.table.Change)
            rebuild = sorted(k for k, c in how.items() if c is Change.REBUILD)
            restart = sorted(k for k, c in how.items() if c is Change.RESTART)
            if rebuild:  # the rig or the pipeline settings
                self._pending.clear()
                self.pipeline.close()
                self.pipeline = Pipeline(new.rig, live_pipeline_params(new))
                self.frames.set_water(new.rig.water)  # the pressure constants
                self.get_logger().info(f'rebuilt the pipeline for {", ".join(rebuild)}: tracks restarted')
            if changed & _POSE_PARAMETERS:  # the world frame, the IMU's mounting, the limits (not the source)
                self.frames.set_pose(new.pose)
            if changed & {'slop', 'queue_size', 'time_jump'}:  # the counters go on (diagnostics)
                self.frames.set_pairing(slop_ns=new.pairing.slop_ns, queue_size=new.pairing.queue_size,
                                        jump_ns=new.pairing.jump_ns)
            if changed & {'time_jump', 'max_frame_gap'}:  # the pipeline's own time rules, kept in step
                p = new.pipeline
                self.pipeline.params = dataclasses.replace(self.pipeline.params, time_jump_s=p.time_jump_s,
                                                           max_gap_s=p.max_gap_s)
            if 'diagnostics_period' in changed:
                self.destroy_timer(self._diag_timer)
                self._diag_timer = self.create_timer(new.outputs.diagnostics_period, self.publish_diagnostics)
            if restart:
                line = f'{", ".join(restart)}: takes effect when the node restarts'
                self.log_lines.append(line)
                self.get_logger().warning(line)
        return SetParametersResult(successful=True)

    def diagnostics_values(self) -> dict[str, Any]:
        """The numbers /diagnostics reports (also handy for tests and benchmarks)."""
        lat, proc = np.asarray(self.latencies_ms), np.asarray(self.processing_ms)
        start, clouds, errors, _, _ = self._window
        now = time.monotonic()
        st, ps, surface = self.stats, self.frames.pairer.stats, self.frames.surface_height
        values: dict[str, Any] = {
            'rate_hz': (st.clouds_published - clouds) / max(now - start, 1e-9),
            'tracks_alive': st.tracks_alive, 'frames_processed': st.frames_processed,
            'frames_skipped': st.frames_skipped, 'points_published': st.points_published,
            'latency_p50_ms': float(np.percentile(lat, 50)) if lat.size else float('nan'),
            'latency_p95_ms': float(np.percentile(lat, 95)) if lat.size else float('nan'),
            'latency_max_ms': float(lat.max()) if lat.size else float('nan'),
            'processing_p95_ms': float(np.percentile(proc, 95)) if proc.size else float('nan'),
            'drops': ps.lost + st.frames_dropped_busy, 'pairing_drops': ps.lost,
            'duplicates': ps.duplicates, 'late': ps.late, 'strays': ps.strays, 'busy_drops': st.frames_dropped_busy,
            'decode_errors': st.decode_errors, 'time_jumps': ps.time_jumps, 'gaps': ps.gaps,
            'input_errors': st.input_errors, 'pipeline_problems': st.problems,
            'surface_height_m': surface if surface is not None else self.settings.rig.water.surface_height,
            'surface_source': 'pressure' if surface is not None else 'parameter',
            'mass_losses': st.mass_losses, **st.landmarks,
        }
        src = self.frames.pose_source
        values['pose_source'] = src.params.source if src is not None else 'none'  # the running one
        if src is not None:
            newest = src.newest_ns
            values['pose_age_s'] = (self.get_clock().now().nanoseconds - newest) / 1e9 if newest is not None \
                else float('nan')
            values['pose_epoch'], values['pose_problems'] = src.epoch, st.pose_problems
        if self.frames.attitude is not None:
            values['imu_roll_deg'], values['imu_pitch_deg'] = (float(np.degrees(a)) for a in self.frames.attitude[:2])
        return values

    def _end_stale_tracks(self) -> None:
        """End the tracks when no frame has been processed for ``max_frame_gap`` s (the input stopped).

        Called by the worker (holding ``_lock``, with no frame queued) when it has waited a quarter
        of that long for one."""
        since = self._last_frame_at
        if since is None or time.monotonic() - since <= self.settings.pipeline.max_gap_s:
            return
        self._last_frame_at = None  # once per stop of the input
        with self._pipeline_lock:
            n = self.pipeline.end_stale_tracks()
            self.stats.tracks_alive = 0
        if n:
            self._warn('stale', f'no frame for {time.monotonic() - since:.1f} s (max_frame_gap '
                       f'{self.settings.pipeline.max_gap_s:g} s): {n} stale tracks ended')

    def publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        st = self.stats
        new_errors = st.input_errors - self._window[2]
        new_drops = values['drops'] - self._window[3]
        new_pose = st.pose_problems - self._window[4]
        new_mass = st.mass_losses - self._mass_losses_seen
        self._mass_losses_seen = st.mass_losses
        self._window = (time.monotonic(), st.clouds_published, st.input_errors, values['drops'], st.pose_problems)
        if st.clouds_published == 0 or values['rate_hz'] == 0.0:
            level, message = DiagnosticLevel.WARN, 'no paired frames'
        elif new_mass:
            level, message = DiagnosticLevel.WARN, (f'{new_mass} mass loss(es) of tracks in the last period, the '
                                                    f'latest: {st.last_mass_loss}')
        elif new_errors or new_drops or new_pose:
            parts = [text for n, text in (
                (new_errors, f'{new_errors} bad input(s)'),
                (new_drops, f'{new_drops} image(s) dropped unpaired (duplicate, late, stray or partnerless)'),
                (new_pose, f'{new_pose} rig pose problem(s)')) if n]
            level, message = DiagnosticLevel.WARN, ' and '.join(parts) + ' in the last period'
        else:
            level, message = DiagnosticLevel.OK, f'{values["rate_hz"]:.1f} Hz, {st.tracks_alive} tracks'
        now = self.get_clock().now().nanoseconds
        self.output_pubs[DIAGNOSTICS].publish(diagnostics(
            stamp_ns=now, level=level, name=f'{NODE_NAME}: triangulation',
            message=message, hardware_id=self.output_frame_id, values=values))
        online = self.pipeline.online  # its statistics are replaced whole each frame: this read is consistent
        if online is not None:
            self.output_pubs[DIAGNOSTICS].publish(distortion_diagnostics(
                online.current, stamp_ns=now, cameras=[c.name for c in self.settings.rig.cameras],
                hardware_id=self.output_frame_id))

    def destroy_node(self) -> None:
        """Stop the worker (the frame in hand is finished), close the pipeline, destroy the node."""
        with self._lock:
            self._stopping = True
            self._wake.notify_all()
        if self._worker.is_alive() and self._worker is not threading.current_thread():
            self._worker.join(timeout=5.0)
        with self._pipeline_lock:
            self.pipeline.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run wavy_triangulation triangulation_node --ros-args --params-file P`` (``args``: argv).

    ``--help`` prints the usage (exit 0); no parameter file, a bad one or bad arguments: one line,
    exit 2. Fast DDS gets the package's transport profile unless the user set one (dds_profile).
    Ctrl-C or SIGTERM at any moment, even while the node starts, stops it quietly (exit 0)."""
    argv = list(sys.argv if args is None else args)
    parsed = node_args.split_arguments(argv)
    if parsed.wants_help:
        print(node_args.USAGE, end='')
        return 0
    problem = node_args.argument_problem(parsed)
    if problem:
        print(f'{node_args.PROG}: error: {problem}', file=sys.stderr)
        return 2
    dds_profile.apply_profile()
    node, code = None, 0
    try:
        try:
            rclpy.init(args=argv)
        except Exception as exc:  # noqa: BLE001 - rcl's own argument errors (e.g. an unreadable --params-file)
            print(f'{node_args.PROG}: error: {str(exc).strip().splitlines()[0]}', file=sys.stderr)
            return 2
        try:
            node = TriangulationNode()
        except WavyError as exc:  # ParameterError, a rig the pipeline cannot use (GeometryError)
            if rclpy.ok():
                rclpy.logging.get_logger(NODE_NAME).error(f'invalid parameters: {exc}')
                return 2
            raise
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - a signal shut the context down under the node or the executor: a stop
        if not _shutting_down():
            raise
    finally:
        if node is not None:
            stats = node.stats  # on stderr: the context (and so rosout) may be shut down already
            print(f'{NODE_NAME}: stopped: {stats.images} images received, {stats.frames_processed} frames '
                  f'processed, {stats.clouds_published} clouds published', file=sys.stderr, flush=True)
            node.destroy_node()
        try:
            rclpy.try_shutdown()
        except Exception:  # noqa: BLE001 - rclpy's signal handler shut it down between the check and ours
            if rclpy.ok():
                raise
    return code


def _shutting_down(wait_s: float = 0.5) -> bool:
    """Is the default context being shut down (by rclpy's SIGINT/SIGTERM handler)?

    An exception raised inside ``spin`` while the handler tears the context down (e.g. a
    subscription's ``take_message`` failing) can reach us a moment before ``rclpy.ok()`` turns
    False: give it that moment before calling the exception a bug."""
    deadline = time.monotonic() + wait_s
    while rclpy.ok():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


if __name__ == '__main__':
    raise SystemExit(main())

"""frames.rig_pose_source and the assembler's poses: closed forms of the rig pose and the water height,
interpolation to each camera's stamp, and every pose it will not make up (one line each)."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wavy_triangulation.frames import FrameAssembler, InputProblem
from wavy_triangulation.frames.pose_buffer import PoseBufferParams, RigPose
from wavy_triangulation.frames.rig_pose_source import PoseSourceParams, RigPoseSource
from wavy_triangulation.rig import GRAVITY, WaterConfig
from wavy_triangulation.settings.settings import load_settings

REPO = Path(__file__).resolve().parents[2]
RIG = load_settings(REPO / 'config' / 'pool_rig.yaml').rig
WATER = WaterConfig(index=1.333, air_index=1.0, surface_height=0.3, density=1025.0, atmospheric_pressure=101325.0,
                    pressure_sensor_z=0.05)
MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000


def _header(stamp_ns: int, frame_id: str = '') -> SimpleNamespace:
    return SimpleNamespace(stamp=SimpleNamespace(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000),
                           frame_id=frame_id)


def _quat(q: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(x=q[0], y=q[1], z=q[2], w=q[3])


def odom(stamp_ns: int, t: np.ndarray, rot: Rotation, frame_id: str = 'odom', child: str = 'rig') -> SimpleNamespace:
    pose = SimpleNamespace(position=SimpleNamespace(x=t[0], y=t[1], z=t[2]), orientation=_quat(rot.as_quat()))
    return SimpleNamespace(header=_header(stamp_ns, frame_id), child_frame_id=child,
                           pose=SimpleNamespace(pose=pose))


def imu(stamp_ns: int, rot: Rotation, covariance0: float = 0.01) -> SimpleNamespace:
    return SimpleNamespace(header=_header(stamp_ns, 'imu'), orientation=_quat(rot.as_quat()),
                           orientation_covariance=[covariance0] + [0.0] * 8)


def pressure_at(depth: float, water: WaterConfig = WATER) -> float:
    return water.atmospheric_pressure + water.density * GRAVITY * depth


def source(kind: str, water: WaterConfig = WATER, use_pressure: bool = True, **params: object) -> RigPoseSource:
    return RigPoseSource(PoseSourceParams(kind, **params), water, rig_frame_id='rig', use_pressure=use_pressure,
                         odom_topic='/rig/odom', imu_topic='/rig/imu', pressure_topic='/rig/pressure')


def test_imu_and_pressure_give_the_heave_of_the_closed_form() -> None:
    """A buoy rolled by 0.2 rad with the sensor 0.05 m above the rig origin, at depth 0.4 m: the sensor is
    at h - d in the world, so the rig origin is at h - d - (R s).z, straight below (no sideways motion)."""
    src = source('imu')
    tilt = Rotation.from_euler('x', 0.2)
    for k in range(3):
        assert src.add_imu(imu(T0 + k * 10 * MS, tilt)) == []
        assert src.add_pressure(T0 + k * 10 * MS, pressure_at(0.4)) == []
    got = src.frame([T0 + 5 * MS, T0 + 8 * MS])
    assert not got.problems and got.surface_height == 0.3
    for pose, stamp in zip(got.poses, (T0 + 5 * MS, T0 + 8 * MS)):
        assert isinstance(pose, RigPose) and pose.stamp_ns == stamp
        np.testing.assert_allclose(pose.rotation, tilt.as_matrix(), atol=1e-12)
        np.testing.assert_allclose(pose.translation, [0.0, 0.0, 0.3 - 0.4 - 0.05 * np.cos(0.2)], atol=1e-12)
        sensor_world = pose.translation + pose.rotation @ np.array([0.0, 0.0, 0.05])
        assert sensor_world[2] + 0.4 == pytest.approx(0.3, abs=1e-12)
    # at rest and level at the depth of the rig-frame closed form: the world is the rig frame
    rest = source('imu')
    rest.add_imu(imu(T0, Rotation.identity()))
    rest.add_pressure(T0, pressure_at(0.3 - 0.05))
    np.testing.assert_allclose(rest.frame([T0]).poses[0].translation, 0.0, atol=1e-12)
    # without the pressure: no translation at all
    flat = source('imu', use_pressure=False)
    flat.add_imu(imu(T0, tilt))
    np.testing.assert_array_equal(flat.frame([T0]).poses[0].translation, 0.0)


def test_the_imu_mounting_and_its_heading() -> None:
    """R_world_rig = R_world_imu R_rig_imu^T; use_yaw false keeps roll and pitch only."""
    rig_attitude = Rotation.from_euler('xyz', [0.2, -0.1, 0.9])  # R = Rz(0.9) Ry(-0.1) Rx(0.2)
    mount = (0.05, 0.3, 1.2)
    r_rig_imu = Rotation.from_euler('xyz', mount)  # Rz(yaw) Ry(pitch) Rx(roll), as <camera>.rpy
    reported = rig_attitude * r_rig_imu               # R_world_imu = R_world_rig R_rig_imu
    src = source('imu', use_pressure=False, imu_rpy=mount)
    src.add_imu(imu(T0, reported))
    np.testing.assert_allclose(src.frame([T0]).poses[0].rotation, rig_attitude.as_matrix(), atol=1e-12)
    level = source('imu', use_pressure=False, imu_rpy=mount, use_yaw=False)
    level.add_imu(imu(T0, reported))
    np.testing.assert_allclose(level.frame([T0]).poses[0].rotation,
                               Rotation.from_euler('xyz', [0.2, -0.1, 0.0]).as_matrix(), atol=1e-12)


def test_odometry_and_pressure_give_the_world_water_height() -> None:
    src = source('odometry')
    t, rot = np.array([1.0, 2.0, -3.0]), Rotation.from_euler('y', 0.3)
    src.add_odometry(odom(T0, t, rot))
    src.add_pressure(T0, pressure_at(0.7))
    got = src.frame([T0, T0 + 2 * MS])
    np.testing.assert_allclose(got.poses[0].translation, t)
    assert got.surface_height == pytest.approx(-3.0 + 0.05 * np.cos(0.3) + 0.7, abs=1e-12)
    # without the pressure the parameter's height, read as a world z
    off = source('odometry', use_pressure=False)
    off.add_odometry(odom(T0, t, rot))
    assert off.frame([T0]).surface_height == 0.3


def test_each_camera_gets_the_pose_and_the_pressure_at_its_own_stamp() -> None:
    """A rig moving along x at 1 m/s and sinking 0.1 m/s, sampled at 10 Hz: each camera's stamp gets the
    pose between the samples around it (linear), and its own heave from the pressure."""
    src = source('odometry')
    for k in range(3):
        stamp = T0 + k * 100 * MS
        src.add_odometry(odom(stamp, np.array([0.1 * k, 0.0, 0.0]), Rotation.identity()))
        src.add_pressure(stamp, pressure_at(0.5 + 0.01 * k))
    got = src.frame([T0 + 130 * MS, T0 + 133 * MS])
    assert [p.translation[0] for p in got.poses] == pytest.approx([0.13, 0.133], abs=1e-12)
    assert got.surface_height == pytest.approx(0.05 + 0.513, abs=1e-9)  # depth at the first camera's stamp
    heave = source('imu')
    for k in range(3):
        heave.add_imu(imu(T0 + k * 100 * MS, Rotation.identity()))
        heave.add_pressure(T0 + k * 100 * MS, pressure_at(0.5 + 0.01 * k))
    zs = [p.translation[2] for p in heave.frame([T0 + 130 * MS, T0 + 133 * MS]).poses]
    assert zs == pytest.approx([0.3 - 0.513 - 0.05, 0.3 - 0.5133 - 0.05], abs=1e-9)


def _frames(a: FrameAssembler, stamps_ms: list[int], log: bool = False) -> list:
    out = []
    img = np.zeros((48, 64), np.uint8)
    for ms in stamps_ms:
        for view, stamp in enumerate((T0 + ms * MS, T0 + (ms + 3) * MS)):  # logged at their stamps with log
            out += a.add_image(view, img, stamp_ns=stamp, **({'log_time_ns': stamp} if log else {}))
    return out


def test_no_pose_is_one_line_per_run_of_frames_and_the_frame_says_so() -> None:
    a = FrameAssembler(RIG, hold_frames=False, pressure_topic=None, odom_topic='/rig/odom',
                       pose=PoseSourceParams('odometry', buffer=PoseBufferParams(max_age_s=0.1, max_gap_s=0.5)))
    early = _frames(a, [0, 33])  # no sample yet
    assert all(f.pose_required and f.poses is None for f in early)
    assert early[0].problems == [f'/rig/odom: no rig pose yet for the frame at {T0 / 1e9:.3f} s']
    assert early[1].problems == []  # the same reason: said once
    a.add_odometry(odom(T0 + 50 * MS, np.zeros(3), Rotation.identity()))
    (ok,) = _frames(a, [66])  # held: 16 ms after the newest sample
    assert ok.poses is not None and len(ok.poses) == 2 and not ok.problems
    assert [p.stamp_ns for p in ok.poses] == [T0 + 66 * MS, T0 + 69 * MS]
    stale = _frames(a, [200, 233])
    assert all(f.poses is None for f in stale)
    assert len(stale[0].problems) == 1 and 'older (max_age 0.1 s)' in stale[0].problems[0] and not stale[1].problems
    a.add_odometry(odom(T0 + 900 * MS, np.zeros(3), Rotation.identity()))
    (gap,) = _frames(a, [500])
    assert gap.poses is None and gap.problems[0].endswith('0.850 s apart (max_gap 0.5 s)')
    # a frame before the first sample kept
    b = FrameAssembler(RIG, hold_frames=False, pressure_topic=None, pose=PoseSourceParams('odometry'))
    b.add_odometry(odom(T0 + 100 * MS, np.zeros(3), Rotation.identity()))
    (before,) = _frames(b, [50])
    assert before.poses is None and 'before the first pose sample kept' in before.problems[0]
    # without a pose source nothing changes
    (static,) = _frames(FrameAssembler(RIG, hold_frames=False), [0])
    assert not static.pose_required and static.poses is None and not static.problems


def test_imu_without_its_pressure_gives_no_pose() -> None:
    seen: list[InputProblem] = []
    a = FrameAssembler(RIG, hold_frames=False, imu_topic='/rig/imu', pose=PoseSourceParams('imu'),
                       on_problem=seen.append)
    a.add_imu(imu(T0, Rotation.identity()))
    (frame,) = _frames(a, [10])
    assert frame.poses is None and frame.surface_height == RIG.water.surface_height
    assert [(p.kind, p.repeated) for p in seen] == [('pose', False)]
    assert seen[0].text.startswith('/rig/pressure: no pressure reading yet') and 'no rig heave' in seen[0].text
    a.add_pressure(pressure_at(0.15, RIG.water), stamp_ns=T0 + 5 * MS)
    (frame,) = _frames(a, [12])
    assert frame.poses is not None
    assert frame.poses[0].translation[2] == pytest.approx(RIG.water.surface_height - 0.15, abs=1e-12)


def test_a_jump_starts_a_new_epoch_with_one_line() -> None:
    a = FrameAssembler(RIG, hold_frames=False, pressure_topic=None, odom_topic='/rig/odom',
                       pose=PoseSourceParams('odometry'))
    for k in range(3):
        a.add_odometry(odom(T0 + k * 20 * MS, np.array([0.01 * k, 0, 0]), Rotation.identity()))
    (before,) = _frames(a, [45])
    a.add_odometry(odom(T0 + 60 * MS, np.array([3.0, 0, 0]), Rotation.identity()))  # an odometry reset
    a.add_odometry(odom(T0 + 80 * MS, np.array([3.01, 0, 0]), Rotation.identity()))
    (after,) = _frames(a, [70])
    assert before.poses[0].epoch == 0 and after.poses[0].epoch == 1
    assert len(after.problems) == 1 and after.problems[0].startswith('/rig/odom: rig pose jumped by 2.980 m')
    assert after.poses[0].translation[0] == pytest.approx(3.005)


def test_odometry_of_another_frame_is_refused_and_another_child_is_said_once() -> None:
    src = source('odometry', use_pressure=False)
    lines = [p for k in range(3) for p in src.add_odometry(odom(T0 + k * MS, np.zeros(3), Rotation.identity(),
                                                                frame_id='map'))]
    assert [(p.kind, p.repeated) for p in lines] == [('odometry', False), ('odometry', True), ('odometry', True)]
    assert lines[0].text == ("/rig/odom at 1700000000.000 s: header.frame_id 'map' is not world_frame_id 'odom': "
                             'sample refused')
    assert src.newest_ns is None
    lines = [p for k in range(3) for p in src.add_odometry(odom(T0 + k * MS, np.zeros(3), Rotation.identity(),
                                                                child='base_link'))]
    assert [p.text for p in lines] == ["/rig/odom: child_frame_id 'base_link' is not the rig's frame_id 'rig': "
                                       'taken as the rig body frame']
    assert src.newest_ns == T0 + 2 * MS
    bad = odom(T0 + 5 * MS, np.zeros(3), Rotation.identity())
    bad.pose.pose.orientation = SimpleNamespace(x=0.0, y=0.0, z=0.0, w=0.0)  # never filled in
    (line,) = src.add_odometry(bad)
    assert 'not a unit quaternion' in line.text and line.text.startswith('/rig/odom: pose sample at')
    (line,) = src.add_odometry(SimpleNamespace(header=_header(T0)))
    assert line.text.startswith('/rig/odom: not a nav_msgs/Odometry (AttributeError')
    (line,) = source('imu').add_imu(imu(T0, Rotation.identity(), covariance0=-1.0))
    assert line.kind == 'imu' and 'no orientation estimate' in line.text


def test_a_held_frame_waits_for_the_pose_sample_after_it() -> None:
    """A bag: odometry at 10 Hz logged at its stamps, images at 30 Hz: each frame is interpolated between
    the samples around it, not given the newest one held."""
    a = FrameAssembler(RIG, hold_frames=True, pressure_topic=None, odom_topic='/rig/odom',
                       pose=PoseSourceParams('odometry'))
    out = []
    a.add('/rig/odom', odom(T0, np.zeros(3), Rotation.identity()), log_time_ns=T0)
    out += _frames(a, [10, 43, 76], log=True)
    assert out == []  # paired, logged past, but no sample after them yet
    out += a.add('/rig/odom', odom(T0 + 100 * MS, np.array([0.1, 0, 0]), Rotation.identity()),
                 log_time_ns=T0 + 100 * MS)
    assert [f.stamp_ns for f in out] == [T0 + 10 * MS, T0 + 43 * MS, T0 + 76 * MS]
    assert [f.poses[1].translation[0] for f in out] == pytest.approx([0.013, 0.046, 0.079], abs=1e-12)
    # the source stops: a frame is released once the log is max_age past it, with the newest held
    out = _frames(a, [105], log=True)
    assert out == []
    out = _frames(a, [140, 173, 206], log=True)
    assert [f.stamp_ns for f in out] == [T0 + 105 * MS]  # log 209 ms > 108 + 100 ms
    assert out[0].poses is not None and out[0].poses[0].translation[0] == pytest.approx(0.1)
    rest = a.finish()
    assert [f.stamp_ns for f in rest] == [T0 + 140 * MS, T0 + 173 * MS, T0 + 206 * MS]
    assert rest[0].poses is not None and rest[-1].poses is None  # 106 ms after the newest sample


def test_a_third_party_bag_s_imu_and_odometry_are_taken_or_refused_in_one_line(external: Path) -> None:
    """rosbags-rs' test bag (written by the rosbags writer, not by us): Odometry in 'test_frame' with child
    'base_link', an identity Imu, a FluidPressure at exactly the atmospheric pressure."""
    from wavy_triangulation.bag.reader import read_messages
    topics = {'/test/nav_msgs/odometry': 'odometry', '/test/sensor_msgs/imu': 'imu',
              '/test/sensor_msgs/fluid_pressure': 'pressure'}
    bag = external / 'mcap_rosbag2' / 'rosbags-rs' / 'test_bag_mcap'
    messages = list(read_messages(bag, topics=list(topics)))
    assert sorted({m.topic for m in messages}) == sorted(topics)
    for world, source_kind in (('odom', 'odometry'), ('test_frame', 'odometry'), ('odom', 'imu')):
        seen: list[InputProblem] = []
        a = FrameAssembler(RIG, hold_frames=True, imu_topic='/test/sensor_msgs/imu',
                           odom_topic='/test/nav_msgs/odometry', pressure_topic='/test/sensor_msgs/fluid_pressure',
                           pose=PoseSourceParams(source_kind, world_frame_id=world), on_problem=seen.append)
        for m in messages:
            a.add(m.topic, m.message, log_time_ns=m.log_time_ns)
        text = [p.text for p in seen if not p.repeated]
        assert all('\n' not in t for t in text)
        assert any('not under water' in t for t in text)  # 101325 Pa at the surface
        if source_kind == 'imu':
            assert a.pose_source.newest_ns is not None and not [p for p in seen if p.kind in ('imu', 'odometry')]
        elif world == 'odom':
            assert a.pose_source.newest_ns is None
            assert [t for t in text if 'odometry' in t] == [
                "/test/nav_msgs/odometry at 1749315324.937 s: header.frame_id 'test_frame' is not world_frame_id "
                "'odom': sample refused"]
        else:
            assert a.pose_source.newest_ns is not None
            assert [t for t in text if 'child_frame_id' in t] == [
                "/test/nav_msgs/odometry: child_frame_id 'base_link' is not the rig's frame_id 'rig': taken as the "
                'rig body frame']

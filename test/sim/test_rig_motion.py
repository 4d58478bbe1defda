"""A moving rig in the simulator: the motion's closed forms, the cameras it carries, the sensors and the truth."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from wavy_triangulation.errors import InputError
from wavy_triangulation.geometry import FlatInterface
from wavy_triangulation.geometry.rotations import matrix_to_quaternion, quaternion_to_matrix
from wavy_triangulation.outputs.typestore import TYPESTORE
from wavy_triangulation.rig import GRAVITY
from wavy_triangulation.sim.radiance_frames import RadianceFrames, _render_frame
from wavy_triangulation.sim.renderer import RayCache, RenderSettings
from wavy_triangulation.sim.rig_motion import RigMotion, motion_from_spec
from wavy_triangulation.sim.rig_sensors import P_ATM, RHO, sensor_messages
from wavy_triangulation.sim.scenario import (RIGHT_DELAY_NS, held_still, load_scenario, sample_points,
                                             scenario_from_spec)
from wavy_triangulation.sim.simulate import START_NS, simulate

TINY = Path(__file__).with_name('tiny_scenario.yaml')
QUIET = {'kind': 'buoy', 'imu_noise_deg': 0.0, 'odom_noise_m': 0.0, 'odom_noise_deg': 0.0, 'pressure_noise_pa': 0.0}


def _with_motion(spec: dict, motion: dict | None, **changes: object) -> dict:
    rig = dict(spec['rig'])
    if motion is None:
        rig.pop('motion', None)
    else:
        rig['motion'] = motion
    return {**spec, 'rig': rig, **changes}


def _tiny(motion: dict | None, **changes: object):
    return scenario_from_spec(_with_motion(load_scenario(TINY).spec, motion, **changes))


def _rpy(rot: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (..., 3) of ``Rz(yaw) Ry(pitch) Rx(roll)`` matrices."""
    return np.stack([np.arctan2(rot[..., 2, 1], rot[..., 2, 2]), -np.arcsin(rot[..., 2, 0]),
                     np.arctan2(rot[..., 1, 0], rot[..., 0, 0])], axis=-1)


def test_motion_none_is_todays_scenario_exactly() -> None:
    plain = load_scenario('paper')
    assert not plain.motion.moving and plain.cameras_at(3.7) is plain.cameras and plain.frame_cameras(5) is plain.cameras
    explicit = scenario_from_spec(_with_motion(plain.spec, {'kind': 'none'}))
    assert explicit.cameras == plain.cameras and explicit.cameras_at(1.0) is explicit.cameras
    rot, trans = RigMotion().pose(np.array([0.0, 2.5]))
    assert np.array_equal(rot, np.stack([np.eye(3)] * 2)) and np.array_equal(trans, np.zeros((2, 3)))
    # a moving rig at an identity pose (t = 0, zero phases) has exactly the static cameras
    moving = scenario_from_spec(_with_motion(plain.spec, {'kind': 'buoy'}))
    for a, b in zip(moving.cameras_at(0.0), plain.cameras):
        assert np.array_equal(a.R_rig_cam, b.R_rig_cam) and np.array_equal(a.t_rig_cam, b.t_rig_cam)
        assert a.interface is b.interface or a.interface == b.interface


def test_buoy_pose_is_its_closed_form() -> None:
    m = motion_from_spec({'kind': 'buoy', 'heave_phase_deg': 30.0})
    assert (m.heave_m, m.heave_hz, m.roll_deg, m.roll_hz, m.pitch_deg, m.pitch_hz) == (0.03, 0.45, 4.0, 0.33, 3.0, 0.27)
    assert m.sensors == ('imu', 'pressure', 'odom')
    t = np.linspace(0.0, 20.0, 4001)
    rot, trans = m.pose(t)
    assert rot.shape == (4001, 3, 3) and trans.shape == (4001, 3)
    np.testing.assert_allclose(trans[:, 2], 0.03 * np.sin(2 * np.pi * 0.45 * t + np.pi / 6), atol=1e-15)
    assert np.all(trans[:, :2] == 0.0) and trans[:, 2].max() == pytest.approx(0.03, abs=1e-5)
    rpy = _rpy(rot)
    np.testing.assert_allclose(rpy[:, 0], np.radians(4.0) * np.sin(2 * np.pi * 0.33 * t), atol=1e-12)
    np.testing.assert_allclose(rpy[:, 1], np.radians(3.0) * np.sin(2 * np.pi * 0.27 * t), atol=1e-12)
    assert np.degrees(rpy[:, 0]).max() == pytest.approx(4.0, abs=1e-3) and np.all(rpy[:, 2] == 0.0)
    one_r, one_t = m.pose(7.3)  # a scalar time: one pose
    np.testing.assert_array_equal(one_r, m.pose(np.array([7.3]))[0][0])
    assert one_r.shape == (3, 3) and one_t.shape == (3,)


def test_drift_moves_on_the_arc_of_its_turn() -> None:
    m = motion_from_spec({'kind': 'drift'})
    assert (m.forward_mps, m.sideways_mps, m.yaw_rate_dps, m.roll_deg, m.roll_hz) == (0.12, 0.03, 3.0, 2.0, 0.3)
    assert m.sensors == ('odom', 'imu')
    T = 20.0
    rot, trans = m.pose(np.array([0.0, T]))
    w = np.radians(3.0)
    # constant speed in the body, constant yaw rate: a circle of radius |v| / w, the chord 2 r sin(w T / 2)
    speed = np.hypot(0.12, 0.03)
    assert np.linalg.norm(trans[1]) == pytest.approx(2 * speed / w * np.sin(w * T / 2), rel=1e-12)
    direction = np.arctan2(0.03, 0.12) + w * T / 2  # the chord bisects the start and end headings
    np.testing.assert_allclose(trans[1, :2] / np.linalg.norm(trans[1]), [np.cos(direction), np.sin(direction)],
                               atol=1e-12)
    assert trans[1, 2] == 0.0 and np.degrees(_rpy(rot[1])[2]) == pytest.approx(60.0, abs=1e-9)
    # against a fine numerical integral of the velocity in the world
    t = np.linspace(0.0, T, 200001)
    v = m.velocity(t)
    integral = np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)
    np.testing.assert_allclose(trans[1], integral, atol=1e-9)
    straight = motion_from_spec({'kind': 'drift', 'yaw_rate_dps': 0.0, 'heading_deg': 90.0})
    np.testing.assert_allclose(straight.position(10.0), [-0.3, 1.2, 0.0], atol=1e-12)  # exact at w = 0 too


@pytest.mark.parametrize('kind', ['buoy', 'drift'])
def test_the_derivatives_are_those_of_the_pose(kind: str) -> None:
    m = motion_from_spec({'kind': kind, 'yaw_deg': 5.0, 'yaw_hz': 0.1} if kind == 'buoy' else {'kind': kind,
                                                                                                 'pitch_deg': 1.5})
    t, h = np.array([0.4, 3.3, 11.0]), 1e-5
    (r0, p0), (r1, p1), (r2, p2) = m.pose(t - h), m.pose(t), m.pose(t + h)
    skew = np.swapaxes(r1, -1, -2) @ (r2 - r0) / (2 * h)
    omega = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=-1)
    np.testing.assert_allclose(m.angular_velocity(t), omega, atol=1e-8)
    np.testing.assert_allclose(m.velocity(t), (p2 - p0) / (2 * h), atol=1e-9)
    np.testing.assert_allclose(m.acceleration(t), (p2 - 2 * p1 + p0) / h ** 2, atol=1e-4)


def test_cameras_at_follow_the_composition_rule() -> None:
    sc = scenario_from_spec(_with_motion(load_scenario('paper').spec, {'kind': 'buoy', 'yaw_deg': 4.0,
                                                                       'yaw_hz': 0.2}))
    t = 1.37
    rot, trans = sc.motion.pose(t)
    points = sample_points(sc, 4)  # world-fixed
    for world, static in zip(sc.cameras_at(t), sc.cameras):
        np.testing.assert_allclose(world.R_rig_cam, rot @ static.R_rig_cam, atol=0)
        np.testing.assert_allclose(world.t_rig_cam, trans + rot @ static.t_rig_cam, atol=0)
        assert world.lens is static.lens and world.housing is static.housing
        # the same view in the rig frame: the points R^T (X - t) through the static camera under a tilted surface
        iface = static.interface
        tilted = dataclasses.replace(static, interface=FlatInterface(
            normal=rot.T @ np.array([0.0, 0.0, 1.0]), offset=iface.offset - trans[2], mu_near=iface.mu_near,
            mu_far=iface.mu_far))
        a, b = world.project(points), tilted.project((points - trans) @ rot)
        assert a.valid.all() and np.array_equal(a.valid, b.valid)
        np.testing.assert_allclose(a.pixels, b.pixels, atol=1e-7)
    # each camera of a frame at its own stamp: the right one 3 ms after the left
    left, right = sc.frame_cameras(10)
    r_left, t_left = sc.motion.pose(10 / 30)
    r_right, t_right = sc.motion.pose(10 / 30 + RIGHT_DELAY_NS * 1e-9)
    np.testing.assert_allclose(left.t_rig_cam, t_left + r_left @ sc.cameras[0].t_rig_cam, atol=1e-15)
    np.testing.assert_allclose(right.t_rig_cam, t_right + r_right @ sc.cameras[1].t_rig_cam, atol=1e-15)


def test_held_still_is_the_same_scene_at_rest() -> None:
    sc = load_scenario('buoy')
    still = held_still(sc)
    assert not still.motion.moving and 'motion' not in still.spec['rig'] and 'motion' in sc.spec['rig']
    assert still.surface is sc.surface and still.scene is sc.scene and still.cameras is sc.cameras
    assert still.cameras_at(2.0) is sc.cameras and (still.fps, still.frames, still.name) == (sc.fps, sc.frames, sc.name)
    assert scenario_from_spec(still.spec).cameras == sc.cameras  # its spec rebuilds it


def test_bundled_moving_scenarios_load() -> None:
    buoy, drift = load_scenario('buoy'), load_scenario('drift')
    assert buoy.motion.kind == 'buoy' and drift.motion.kind == 'drift' and buoy.frames == drift.frames == 600
    assert buoy.scene.targets[0].center.tolist() == load_scenario('paper').scene.targets[0].center.tolist()
    assert len(drift.scene.targets) == 24
    pts = np.array([t.center for t in drift.scene.targets])
    assert 1.29 < pts[:, 2].min() and pts[:, 2].max() < 2.01


@pytest.mark.parametrize('motion, field', [
    ({'kind': 'boat'}, 'rig.motion.kind'),
    ({'kind': 'buoy', 'roll_deg': 'x'}, 'rig.motion.roll_deg'),
    ({'kind': 'buoy', 'roll_deg': 45.0}, 'rig.motion.roll_deg'),
    ({'kind': 'buoy', 'heave_hz': -1.0}, 'rig.motion.heave_hz'),
    ({'kind': 'drift', 'heave_m': 0.01}, 'unknown keys'),
    ({'kind': 'none', 'imu_rate': 10}, 'unknown keys'),
    ({'kind': 'buoy', 'imu_rate': 0}, 'rig.motion.imu_rate'),
    ({'kind': 'buoy', 'pressure_noise_pa': -1}, 'rig.motion.pressure_noise_pa'),
    ({'kind': 'drift', 'sensors': ['imu', 'gps']}, 'rig.motion.sensors'),
    ({'kind': 'buoy', 'seed': -2}, 'rig.motion.seed'),
    ({'kind': 'buoy', 'heave_m': 0.2}, 'above the mean water level'),
    ([1, 2], 'rig.motion must be a mapping'),
])
def test_bad_motion_blocks_are_one_line_errors_naming_the_field(motion: object, field: str) -> None:
    with pytest.raises(InputError, match=field) as err:
        _tiny(motion)  # type: ignore[arg-type]
    assert '\n' not in str(err.value)


def _bag_messages(path: Path) -> dict[str, list[tuple[int, object]]]:
    out: dict[str, list[tuple[int, object]]] = {}
    with Reader(path) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, TYPESTORE.deserialize_cdr(raw, conn.msgtype)))
    return out


@pytest.fixture(scope='module')
def quiet_buoy_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    sc = _tiny(QUIET)
    path, _ = simulate(sc, tmp_path_factory.mktemp('buoy') / 'bag', settings=RenderSettings(supersample=1),
                       show_progress=False)
    return path, sc


def test_sensor_messages_read_back_are_the_pose_exactly_without_noise(quiet_buoy_bag: tuple[Path, object]) -> None:
    path, sc = quiet_buoy_bag
    msgs = _bag_messages(path)
    assert len(msgs['/rig/imu']) == 11 and len(msgs['/rig/odom']) == 6 and len(msgs['/rig/pressure']) == 3  # to 0.1 s
    for topic, items in msgs.items():
        assert [s for s, _ in items] == sorted(s for s, _ in items), topic
    for stamp, msg in msgs['/rig/imu']:
        rot, _ = sc.motion.pose((stamp - START_NS) * 1e-9)
        q = [msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w]
        assert msg.header.frame_id == 'rig' and q == matrix_to_quaternion(rot).tolist()
        omega = sc.motion.angular_velocity((stamp - START_NS) * 1e-9)
        np.testing.assert_array_equal([msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z], omega)
        assert msg.angular_velocity_covariance[0] > 0 and msg.orientation_covariance[0] > 0
        acc = np.array([msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z])
        assert np.linalg.norm(acc) == pytest.approx(GRAVITY, abs=0.5)  # gravity plus the heave's acceleration
    for stamp, msg in msgs['/rig/odom']:
        rot, trans = sc.motion.pose((stamp - START_NS) * 1e-9)
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        assert (msg.header.frame_id, msg.child_frame_id) == ('odom', 'rig')
        assert [p.x, p.y, p.z] == trans.tolist() and [o.x, o.y, o.z, o.w] == matrix_to_quaternion(rot).tolist()
        np.testing.assert_allclose(msg.twist.twist.linear.z, (rot.T @ sc.motion.velocity((stamp - START_NS) * 1e-9))[2],
                                   atol=1e-15)
    for stamp, msg in msgs['/rig/pressure']:
        _, trans = sc.motion.pose((stamp - START_NS) * 1e-9)
        assert msg.fluid_pressure == P_ATM + RHO * GRAVITY * (sc.mean_level - trans[2])


def test_sensor_noise_is_as_configured_and_seeded() -> None:
    motion = motion_from_spec({'kind': 'buoy'})
    end = START_NS + 20_000_000_000
    msgs = sensor_messages(motion, 0.15, START_NS, end, seed=4)
    again = sensor_messages(motion, 0.15, START_NS, end, seed=4)
    assert [(s, t) for s, t, _ in msgs] == [(s, t) for s, t, _ in again]
    by = {topic: [(s, m) for s, t, m in msgs if t == topic] for topic in ('/rig/imu', '/rig/odom', '/rig/pressure')}
    assert [len(v) for v in by.values()] == [2001, 1001, 401]  # 100, 50, 20 Hz, a sample at the bag's end
    stamps = {k: np.array([s for s, _ in v]) for k, v in by.items()}
    rot_i, _ = motion.pose((stamps['/rig/imu'] - START_NS) * 1e-9)
    q = np.array([[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w] for _, m in by['/rig/imu']])
    err = quaternion_to_matrix(q) @ np.swapaxes(rot_i, -1, -2)
    angle = np.degrees(np.arccos(np.clip((np.trace(err, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
    # the angle of a 3-axis Gaussian rotation of 0.05 deg per axis: rms 0.05 sqrt(3)
    assert np.sqrt(np.mean(angle ** 2)) == pytest.approx(0.05 * np.sqrt(3), rel=0.1)
    _, trans_o = motion.pose((stamps['/rig/odom'] - START_NS) * 1e-9)
    pos = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for _, m in by['/rig/odom']])
    assert np.std(pos - trans_o) == pytest.approx(0.002, rel=0.1) and abs(np.mean(pos - trans_o)) < 3e-4
    _, trans_p = motion.pose((stamps['/rig/pressure'] - START_NS) * 1e-9)
    p = np.array([m.fluid_pressure for _, m in by['/rig/pressure']])
    assert np.std(p - (P_ATM + RHO * GRAVITY * (0.15 - trans_p[:, 2]))) == pytest.approx(5.0, rel=0.15)
    other = sensor_messages(motion, 0.15, START_NS, end, seed=5)
    assert other[0][2].orientation != msgs[0][2].orientation


def test_truth_is_in_the_world_through_each_cameras_pose(quiet_buoy_bag: tuple[Path, object]) -> None:
    path, sc = quiet_buoy_bag
    truth = json.loads((path / 'ground_truth.json').read_text())
    assert truth['world_frame'] == 'odom' and truth['mean_water_level'] == 0.12
    assert truth['scenario']['rig']['motion']['kind'] == 'buoy'
    pts, flat = np.array(truth['points']), np.array(truth['flat_pixels'])
    for f in range(3):
        np.testing.assert_array_equal(pts[f], sample_points(sc, 4, f))  # world-fixed targets
        for v, cam in enumerate(sc.cameras):
            pose = truth['rig_poses'][f][v]
            stamp = START_NS + round(f * 1e9 / 30) + (RIGHT_DELAY_NS if v == 1 else 0)
            rot, trans = sc.motion.pose(f / 30 + (RIGHT_DELAY_NS * 1e-9 if v == 1 else 0.0))
            assert pose['stamp_ns'] == stamp and pose['R_world_rig'] == rot.tolist()
            assert pose['t_world_rig'] == trans.tolist()
            world = dataclasses.replace(cam, R_rig_cam=rot @ cam.R_rig_cam, t_rig_cam=trans + rot @ cam.t_rig_cam)
            np.testing.assert_array_equal(flat[f, v], world.project(pts[f]).pixels)
    assert not np.allclose(flat[2], flat[0])  # the rig moved the pixels
    from wavy_triangulation.report.truth_file import load_truth
    assert load_truth(path / 'ground_truth.json').scenario.motion.kind == 'buoy'


def test_a_rig_at_rest_writes_todays_sensors(tmp_path: Path) -> None:
    plain, _ = simulate(_tiny(None, frames=1), tmp_path / 'plain', settings=RenderSettings(supersample=1),
                        show_progress=False, seed=2)
    none, _ = simulate(_tiny({'kind': 'none'}, frames=1), tmp_path / 'none', settings=RenderSettings(supersample=1),
                       show_progress=False, seed=2)
    a, b = _bag_messages(plain), _bag_messages(none)
    assert sorted(a) == sorted(b) and '/rig/odom' not in a
    with Reader(plain) as ra, Reader(none) as rb:
        assert [(c.topic, s, bytes(r)) for c, s, r in ra.messages()] == [(c.topic, s, bytes(r))
                                                                         for c, s, r in rb.messages()]
    assert [s - START_NS for s, _ in a['/rig/imu']] == [0, 20_000_000]  # 50 Hz, identity, as ever
    assert all([m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w] == [0, 0, 0, 1]
               for _, m in a['/rig/imu'])
    assert [m.fluid_pressure for _, m in a['/rig/pressure']] == [P_ATM + RHO * GRAVITY * 0.12]
    poses = json.loads((plain / 'ground_truth.json').read_text())['rig_poses']
    assert poses[0][1]['R_world_rig'] == np.eye(3).tolist() and poses[0][1]['t_world_rig'] == [0.0, 0.0, 0.0]


def test_moving_frames_do_not_depend_on_the_frames_a_cache_saw() -> None:
    """What keeps parallel rendering byte-identical: a worker's cache meets frames in another order."""
    sc = _tiny({'kind': 'drift'}, frames=4)
    settings = RenderSettings(supersample=1)
    warm = [RayCache(True) for _ in sc.cameras]
    for f in range(3):
        _render_frame(sc, settings, warm, f)
    later = _render_frame(sc, settings, warm, 3)
    fresh = _render_frame(sc, settings, [RayCache(True) for _ in sc.cameras], 3)
    assert all(np.array_equal(a, b) for a, b in zip(later, fresh))
    with RadianceFrames(held_still(sc), settings) as still:
        assert not any(np.array_equal(a, b) for a, b in zip(list(still)[3], later))  # it moved
    # a moving camera's cached rays are exactly those RefractiveCamera.water_rays gives
    cam = sc.frame_cameras(2)[1]
    pix = np.array([[10.0, 20.0], [80.5, 60.0], [150.0, 110.0]])
    cache = RayCache(True)
    cache.water_rays(sc.frame_cameras(1)[1], pix, ('k',))
    for a, b in zip(cache.water_rays(cam, pix, ('k',)), cam.water_rays(cam.lens.pixel_to_ray(pix))):
        np.testing.assert_array_equal(a, b)


def test_parallel_rendering_of_a_moving_rig_is_byte_identical_to_serial() -> None:
    sc = _tiny({'kind': 'drift'}, frames=6)
    settings = RenderSettings(supersample=1)
    with RadianceFrames(sc, settings, workers=2) as frames:
        parallel = list(frames)
    with RadianceFrames(sc, settings) as frames:
        serial = list(frames)
    assert all(np.array_equal(a, b) for p, s in zip(parallel, serial) for a, b in zip(p, s))


def test_the_statistics_of_a_moving_rig_are_over_the_samples_in_view() -> None:
    from wavy_triangulation.sim.distortion_statistics import true_pixels

    drift = load_scenario('drift')
    pts, flat, distorted = true_pixels(drift, frames=3, points_per_side=2)  # the rig held still
    inside = np.stack([cam.project(pts).in_image for cam in drift.cameras])
    assert 0.05 < inside.mean() < 0.5  # most of the field is out of the view at rest
    assert np.isnan(distorted[:, ~inside]).all() and np.isfinite(distorted[:, inside]).mean() > 0.95
    assert np.nanmax(np.abs(distorted - flat[None])) < 60.0  # the waves' ripple, not the blow-up at the window's edge

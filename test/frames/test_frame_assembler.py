"""The frame assembler driven directly with synthetic messages (duck-typed SimpleNamespaces)."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from wavy_triangulation.frames import FrameAssembler, InputProblem
from wavy_triangulation.settings.settings import load_settings

REPO = Path(__file__).resolve().parents[2]
RIG = load_settings(REPO / 'config' / 'pool_rig.yaml').rig  # cameras left, right; water 1000 kg/m^3, 101325 Pa, sensor at z 0
MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000
K = [500.0, 0.0, 32.0, 0.0, 500.0, 24.0, 0.0, 0.0, 1.0]


def _header(stamp_ns: int) -> SimpleNamespace:
    return SimpleNamespace(stamp=SimpleNamespace(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000))


def _grey(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (48, 64), dtype=np.uint8)


def _raw(stamp_ns: int, img: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(header=_header(stamp_ns), encoding='mono8', height=img.shape[0], width=img.shape[1],
                           step=img.shape[1], is_bigendian=0, data=img.tobytes())


def _png(stamp_ns: int, data: bytes) -> SimpleNamespace:
    return SimpleNamespace(header=_header(stamp_ns), format='png', data=np.frombuffer(data, np.uint8))


def _info(**change: object) -> SimpleNamespace:
    fields = dict(k=list(K), d=[0.0] * 5, distortion_model='plumb_bob', width=64, height=48)
    return SimpleNamespace(**{**fields, **change})


def _live(**kw: object) -> FrameAssembler:
    return FrameAssembler(RIG, hold_frames=False, **kw)


def test_live_mode_emits_each_frame_as_soon_as_it_is_paired() -> None:
    a = _live()
    a.add_camera_info('left', _info())
    a.add_camera_info('right', _info(k=[510.0, *K[1:]]))
    left, right = _grey(1), _grey(2)
    assert a.add_image(0, _raw(T0, left)) == []
    (frame,) = a.add_image(1, _raw(T0 + 3 * MS, right))
    assert frame.stamps_ns == [T0, T0 + 3 * MS] and frame.stamp_ns == T0
    assert np.array_equal(frame.images[0], left) and np.array_equal(frame.images[1], right)
    assert frame.lenses['left'].K[0, 0] == 500.0 and frame.lenses['right'].K[0, 0] == 510.0
    assert frame.surface_height is None and not frame.problems and not frame.lens_problems
    # decoded pixels go in as they are, with their stamp
    assert a.add_image(0, left, stamp_ns=T0 + 33 * MS) == []
    (frame,) = a.add_image(1, right, stamp_ns=T0 + 36 * MS)
    assert frame.images[0] is left and frame.stamps_ns == [T0 + 33 * MS, T0 + 36 * MS]
    with pytest.raises(TypeError, match='stamp_ns'):
        a.add_image(0, left)
    assert a.report.frames == 2 and a.report.decoded == {'/stereo/left/image_raw': 2, '/stereo/right/image_raw': 2}


def test_pairing_follows_its_settings_and_keeps_counting_when_they_change() -> None:
    a = _live(slop_ns=2 * MS)
    assert a.add_image(0, _raw(T0, _grey(1))) == [] and a.add_image(1, _raw(T0 + 3 * MS, _grey(2))) == []
    a.add_image(1, _raw(T0 + 40 * MS, _grey(2)))  # left T0 can no longer be paired (3 ms > 2 ms slop)
    assert a.pairer.stats.dropped == 1
    stats = a.pairer.stats
    a.set_pairing(slop_ns=5 * MS, queue_size=10, jump_ns=500 * MS)
    assert a.pairer.slop_ns == 5 * MS and a.pairer.stats is stats is a.report.pairing
    assert a.add_image(0, _raw(T0 + 100 * MS, _grey(1))) == []
    assert len(a.add_image(1, _raw(T0 + 104 * MS, _grey(2)))) == 1  # 4 ms: within the new slop
    a.add_image(0, _raw(T0 + 200 * MS, _grey(1)))
    a.reset()  # the left image waiting for its partner is forgotten
    assert a.add_image(1, _raw(T0 + 201 * MS, _grey(2))) == [] and a.pairer.stats.emitted == 1


def test_bag_mode_holds_a_frame_until_the_log_passes_its_stamp() -> None:
    # the right CameraInfo logged at the right image's own stamp, after it, belongs to that frame
    a = FrameAssembler(RIG, hold_frames=True)
    a.add_camera_info('left', _info(), log_time_ns=T0 - MS)
    assert a.add_image(0, _raw(T0, _grey(1)), log_time_ns=T0) == []
    assert a.add_image(1, _raw(T0 + 3 * MS, _grey(2)), log_time_ns=T0 + 3 * MS) == []  # paired, held
    assert a.add_camera_info('right', _info(), log_time_ns=T0 + 3 * MS) == []
    (frame,) = a.add_pressure(101325.0 + 1000.0, log_time_ns=T0 + 3 * MS + 1)  # the log moves past it
    assert set(frame.lenses) == {'left', 'right'} and frame.stamps_ns == [T0, T0 + 3 * MS]
    assert frame.surface_height is None  # the reading came after the frame was complete
    a.add_image(0, _raw(T0 + 33 * MS, _grey(3)), log_time_ns=T0 + 33 * MS)
    assert a.add_image(1, _raw(T0 + 36 * MS, _grey(4)), log_time_ns=T0 + 36 * MS) == []
    (last,) = a.finish()  # the end of the input releases the last one
    assert last.stamps_ns == [T0 + 33 * MS, T0 + 36 * MS] and last.surface_height is not None
    assert a.finish() == [] and a.report.frames == 2
    # the same messages live: the frame comes out at once, before the right CameraInfo
    live = _live()
    live.add_camera_info('left', _info())
    live.add_image(0, _raw(T0, _grey(1)))
    (frame,) = live.add_image(1, _raw(T0 + 3 * MS, _grey(2)))
    assert set(frame.lenses) == {'left'}


def test_pressure_gives_the_water_height_of_the_closed_form() -> None:
    a = _live()
    depth = 0.25
    a.add_pressure(101325.0 + 1000.0 * 9.80665 * depth)  # p = p_atm + rho g depth; the sensor at z = 0
    assert a.surface_height == pytest.approx(depth, rel=1e-12)
    seen: list[InputProblem] = []
    b = _live(on_problem=seen.append)
    b.add_pressure(101325.0 + 1000.0 * 9.80665 * depth)
    for bad in (101325.0 - 50.0, float('nan')):  # above the water; no reading
        b.add_pressure(bad)
    assert b.surface_height == pytest.approx(depth, rel=1e-12)  # the previous height kept
    assert [p.kind for p in seen] == ['pressure', 'pressure']
    assert 'not under water' in seen[0].text and seen[0].text.startswith('/rig/pressure: ')
    assert all(p.text.endswith('kept the previous water height') for p in seen)
    b.add_image(0, _raw(T0, _grey(1)))
    (frame,) = b.add_image(1, _raw(T0 + 3 * MS, _grey(2)))
    assert frame.surface_height == pytest.approx(depth, rel=1e-12) and not frame.problems
    off = _live(pressure_topic=None)  # pressure not used: no height, the topic not taken
    off.add_pressure(101325.0 + 1000.0 * 9.80665 * depth)
    assert off.surface_height is None and '/rig/pressure' not in off.topics and not off.report.messages


def test_a_refused_camera_info_is_named_until_a_valid_one_arrives() -> None:
    a = _live()
    a.add_camera_info('left', _info())
    a.add_camera_info('right', _info(k=[-5.0, *K[1:]]))
    a.add_camera_info('right', _info(k=[-5.0, *K[1:]]))  # the same reason again: said once
    a.add_image(0, _raw(T0, _grey(1)))
    (frame,) = a.add_image(1, _raw(T0 + 3 * MS, _grey(2)))
    assert set(frame.lenses) == {'left'} and 'fx must be > 0' in frame.lens_problems['right']
    assert frame.problems == ['/stereo/right/camera_info: CameraInfo refused: CameraInfo.k: fx must be > 0, got -5']
    a.add_camera_info('right', _info(distortion_model='fisheye62'))  # another reason: said
    a.add_camera_info('right', _info())
    a.add_image(0, _raw(T0 + 33 * MS, _grey(1)))
    (frame,) = a.add_image(1, _raw(T0 + 36 * MS, _grey(2)))
    assert set(frame.lenses) == {'left', 'right'} and not frame.lens_problems
    assert len(frame.problems) == 1 and "'fisheye62'" in frame.problems[0]
    # given on_problem, every refusal goes there, the repeated ones marked
    seen: list[InputProblem] = []
    b = _live(on_problem=seen.append)
    for _ in range(3):
        b.add_camera_info('left', _info(width=0))
    assert [(p.kind, p.camera, p.repeated) for p in seen] == [('camera_info', 'left', False),
                                                             ('camera_info', 'left', True),
                                                             ('camera_info', 'left', True)]


def test_an_undecodable_image_is_never_paired_and_its_reason_goes_into_the_next_frame() -> None:
    a = _live()
    good = cv2.imencode('.png', _grey(1))[1].tobytes()
    assert a.add_image(0, _png(T0, good[:len(good) // 2]), transport='compressed') == []
    assert a.add_image(1, _raw(T0 + 3 * MS, _grey(2))) == []  # its partner never came
    assert a.add_image(0, _png(T0 + 33 * MS, good), transport='compressed') == []
    (frame,) = a.add_image(1, _raw(T0 + 36 * MS, _grey(2)))
    assert frame.stamps_ns == [T0 + 33 * MS, T0 + 36 * MS] and np.array_equal(frame.images[0], _grey(1))
    left = '/stereo/left/image_raw/compressed'
    assert frame.problems[0].startswith(f'{left} at {T0 / 1e9:.3f} s: ') and 'cut short' in frame.problems[0]
    assert frame.problems[0].endswith(': image skipped')
    assert any('no partner within' in p for p in frame.problems[1:])  # the right image it would have had
    assert a.report.undecodable == {left: 1} and a.report.decoded[left] == 1
    assert a.report.messages == {left: 2, '/stereo/right/image_raw': 2}


def test_problems_after_the_last_frame_go_to_the_report() -> None:
    a = FrameAssembler(RIG, hold_frames=True)
    a.add_image(0, _png(T0, b'\x89PNG\r\n\x1a\nbroken'), transport='compressed', log_time_ns=T0)
    assert a.finish() == [] and len(a.report.problems) == 1 and 'image skipped' in a.report.problems[0]


def _quaternion(axis: int, angle: float) -> np.ndarray:
    q = np.zeros(4)  # x y z w
    q[axis], q[3] = np.sin(angle / 2), np.cos(angle / 2)
    return q


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    (ax, ay, az, aw), (bx, by, bz, bw) = a, b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def _imu(q: np.ndarray, covariance0: float = 0.0) -> SimpleNamespace:
    x, y, z, w = q
    return SimpleNamespace(orientation=SimpleNamespace(x=x, y=y, z=z, w=w),
                           orientation_covariance=[covariance0] + [0.0] * 8)


def test_imu_attitude_is_the_closed_form_roll_pitch_yaw() -> None:
    seen: list[InputProblem] = []
    a = _live(imu_topic='/rig/imu', on_problem=seen.append)
    assert a.attitude is None
    for roll, pitch, yaw in ((0.1, -0.2, 0.3), (-0.5, 0.4, 2.5), (0.0, 0.0, 0.0)):
        # R = Rz(yaw) Ry(pitch) Rx(roll) (REP 103), as a quaternion product, scaled (not unit)
        q = _product(_product(_quaternion(2, yaw), _quaternion(1, pitch)), _quaternion(0, roll))
        a.add_imu(_imu(3.0 * q))
        assert a.attitude == pytest.approx((roll, pitch, yaw), abs=1e-12)
    a.add_imu(_imu(np.zeros(4)))
    a.add_imu(_imu(np.array([0.0, 0.0, 0.0, 1.0]), covariance0=-1.0))
    assert a.attitude == pytest.approx((0.0, 0.0, 0.0))  # the last good one kept
    assert [p.kind for p in seen] == ['imu', 'imu']
    assert seen[0].text.startswith('/rig/imu: ') and 'not a unit quaternion' in seen[0].text
    assert 'no orientation estimate' in seen[1].text and a.report.messages == {'/rig/imu': 5}


def test_add_routes_every_topic_it_lists() -> None:
    a = FrameAssembler(RIG, hold_frames=True, imu_topic='/rig/imu')
    assert a.topics == ['/stereo/left/image_raw', '/stereo/left/image_raw/compressed', '/stereo/right/image_raw',
                        '/stereo/right/image_raw/compressed', '/stereo/left/camera_info',
                        '/stereo/right/camera_info', '/rig/pressure', '/rig/imu']
    a.add('/stereo/left/camera_info', _info(), log_time_ns=T0)
    a.add('/stereo/right/camera_info', _info(), log_time_ns=T0)
    a.add('/rig/pressure', SimpleNamespace(fluid_pressure=101325.0 + 9806.65 * 0.1), log_time_ns=T0)
    a.add('/rig/imu', _imu(_quaternion(0, 0.2)), log_time_ns=T0)
    a.add('/stereo/left/image_raw/compressed', _png(T0, cv2.imencode('.png', _grey(1))[1].tobytes()),
          log_time_ns=T0)
    a.add('/stereo/right/image_raw', _raw(T0 + 3 * MS, _grey(2)), log_time_ns=T0 + 3 * MS)
    (frame,) = a.finish()
    assert set(frame.lenses) == {'left', 'right'} and frame.surface_height == pytest.approx(0.1, rel=1e-12)
    assert a.attitude == pytest.approx((0.2, 0.0, 0.0)) and np.array_equal(frame.images[0], _grey(1))



def test_a_camera_on_both_transports_keeps_the_first_that_delivered() -> None:
    """A recording (or 'auto' live) with a camera's raw and compressed images: one is decoded and paired,
    the other counted, not decoded, and said once (before, both were decoded and every second one was a
    duplicate)."""
    problems: list[InputProblem] = []
    a = _live(on_problem=problems.append)
    left, right = _grey(1), _grey(2)
    png = cv2.imencode('.png', left)[1].tobytes()
    assert a.add_image(0, _png(T0, png), transport='compressed') == []
    assert a.add_image(0, _raw(T0, left), transport='raw') == []       # the second transport: ignored
    (frame,) = a.add_image(1, _raw(T0 + 3 * MS, right))
    assert a.add_image(0, _raw(T0 + 33 * MS, left), transport='raw') == []
    assert a.report.other_transport == {'/stereo/left/image_raw': 2}
    assert a.report.decoded == {'/stereo/left/image_raw/compressed': 1, '/stereo/right/image_raw': 1}
    assert a.pairer.stats.duplicates == 0 and np.array_equal(frame.images[0], left)
    said = [p for p in problems if p.kind == 'transport']
    assert len(said) == 1 and 'kept /stereo/left/image_raw/compressed' in said[0].text

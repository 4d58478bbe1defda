"""The encoders' bytes decode (rosbags, and rclpy where installed) to the estimates they encoded."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from output_estimates import sample_estimates
from wavy_triangulation.frames.pose_buffer import RigPose
from wavy_triangulation.outputs.encoders import DiagnosticLevel, OutputEncoder, diagnostics
from wavy_triangulation.outputs.topics import BOXES, DIAGNOSTICS, POINTS, RIG_POSE, TRACK_PIXELS
from wavy_triangulation.outputs.typestore import TYPESTORE

FLOAT32, UINT32 = 7, 6  # sensor_msgs/PointField datatypes


def _rows(msg, fmt: str) -> list[tuple]:
    """The points of a decoded PointCloud2, unpacked field by field with ``struct`` (little-endian)."""
    size = struct.calcsize(fmt)
    data = bytes(msg.data)
    assert msg.point_step == size and msg.row_step == size * msg.width and len(data) == size * msg.width
    return [struct.unpack_from(fmt, data, i * size) for i in range(msg.width)]


def _f32(x: float) -> float:
    return struct.unpack('<f', struct.pack('<f', x))[0]


@pytest.mark.parametrize('n', [0, 1, 13])
def test_points_decode_to_the_estimates(n: int) -> None:
    est = sample_estimates(n, seed=n)
    msg = TYPESTORE.deserialize_cdr(OutputEncoder(frame_id='rig1_base').points(est), POINTS.msgtype)
    assert msg.header.frame_id == 'rig1_base'
    assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == est.stamp_ns
    assert (msg.height, msg.width, msg.is_bigendian, msg.is_dense) == (1, n, False, True)
    names = ['x', 'y', 'z', 'x_min', 'x_max', 'y_min', 'y_max', 'z_min', 'z_max', 'n_frames', 'id']
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == \
        [(name, 4 * k, FLOAT32 if k < 9 else UINT32, 1) for k, name in enumerate(names)]
    for row, i in zip(_rows(msg, '<9f2I'), range(n)):
        lo, hi, p = est.box_min[i], est.box_max[i], est.points[i]
        expected = [p[0], p[1], p[2], lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]]
        assert list(row[:9]) == [_f32(v) for v in expected]
        assert row[9:] == (est.n_frames[i], est.ids[i])


def test_track_pixels_decode_to_every_live_track() -> None:
    est = sample_estimates(4, n_tracks=9)
    msg = TYPESTORE.deserialize_cdr(OutputEncoder(frame_id='rig').track_pixels(est), TRACK_PIXELS.msgtype)
    assert msg.header.frame_id == 'rig' and msg.width == 9
    assert [(f.name, f.offset, f.datatype) for f in msg.fields] == \
        [('id', 0, UINT32), ('u0', 4, FLOAT32), ('v0', 8, FLOAT32), ('u1', 12, FLOAT32), ('v1', 16, FLOAT32)]
    for row, i, px in zip(_rows(msg, '<I4f'), est.track_ids, est.track_pixels):
        assert row == (i, _f32(px[0, 0]), _f32(px[0, 1]), _f32(px[1, 0]), _f32(px[1, 1]))


def test_boxes_decode_to_cubes_coloured_by_their_largest_side() -> None:
    est = sample_estimates(6, seed=3)
    scale = 0.25
    msg = TYPESTORE.deserialize_cdr(OutputEncoder(frame_id='rig', box_color_scale_m=scale).boxes(est),
                                    BOXES.msgtype)
    first, boxes = msg.markers[0], msg.markers[1:]
    assert first.action == 3 and len(boxes) == 6  # DELETEALL, then one box per estimate
    for m, i, lo, hi in zip(boxes, est.ids, est.box_min, est.box_max):
        assert (m.id, m.type, m.action, m.ns, m.header.frame_id) == (i, 1, 0, 'wavy_triangulation', 'rig')
        assert m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == est.stamp_ns
        assert [m.pose.position.x, m.pose.position.y, m.pose.position.z] == pytest.approx((lo + hi) / 2, abs=1e-12)
        assert [m.scale.x, m.scale.y, m.scale.z] == pytest.approx(hi - lo, abs=1e-12)
        red = min(max(hi - lo) / scale, 1.0)
        assert [m.color.r, m.color.g, m.color.b, m.color.a] == pytest.approx([red, 1 - red, 0, 0.6], abs=1e-6)


def test_diagnostics_decode_to_one_status_with_its_values_as_text() -> None:
    data = diagnostics(stamp_ns=12_000_000_345, level=DiagnosticLevel.WARN, name='node: triangulation',
                       message='2 bad input(s)', hardware_id='rig',
                       values={'rate_hz': 29.87654, 'tracks_alive': 7, 'latency_p50_ms': math.nan,
                               'surface_source': 'pressure', 'setup_ms': '1.50'})
    msg = TYPESTORE.deserialize_cdr(data, DIAGNOSTICS.msgtype)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (12, 345, '')
    (status,) = msg.status
    assert (status.level, status.name, status.message, status.hardware_id) == \
        (1, 'node: triangulation', '2 bad input(s)', 'rig')
    assert [(kv.key, kv.value) for kv in status.values] == [
        ('rate_hz', '29.88'), ('tracks_alive', '7'), ('latency_p50_ms', 'nan'), ('surface_source', 'pressure'),
        ('setup_ms', '1.50')]


def test_a_frame_is_points_boxes_and_track_pixels_in_that_order() -> None:
    est = sample_estimates(5)
    enc = OutputEncoder(frame_id='rig')
    assert enc.frame(est) == {POINTS: enc.points(est), BOXES: enc.boxes(est), TRACK_PIXELS: enc.track_pixels(est)}
    assert list(enc.frame(est)) == [POINTS, BOXES, TRACK_PIXELS]
    assert enc.rig_pose(est) is None  # no pose: no PoseStamped
    est.pose = RigPose(est.stamp_ns, np.eye(3), np.zeros(3))
    assert list(enc.frame(est)) == [POINTS, BOXES, TRACK_PIXELS, RIG_POSE]


@pytest.mark.parametrize('angles', [(0.0, 0.0, 0.0), (0.3, -0.2, 2.9), (np.pi, 0.0, 0.0), (0.0, 0.1, -np.pi)])
def test_a_rig_pose_decodes_back_to_it(angles: tuple[float, float, float]) -> None:
    rot = Rotation.from_euler('xyz', angles).as_matrix()
    est = sample_estimates(2, stamp_ns=1_700_000_123_456_789_012)
    est.pose = RigPose(est.stamp_ns - 1, rot, np.array([1.5, -2.25, -0.4]), epoch=3)
    data = OutputEncoder(frame_id='map', world_frame_id='odom').rig_pose(est)
    msg = TYPESTORE.deserialize_cdr(data, RIG_POSE.msgtype)
    assert msg.header.frame_id == 'odom'  # the world frame, whatever the outputs are labelled
    assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == est.stamp_ns  # the frame's stamp
    p, q = msg.pose.position, msg.pose.orientation
    assert [p.x, p.y, p.z] == [1.5, -2.25, -0.4]
    assert q.w >= 0 and math.isclose(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2, 1.0, abs_tol=1e-12)
    np.testing.assert_allclose(Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix(), rot, atol=1e-12)
    assert OutputEncoder(frame_id='odom').frame(est)[RIG_POSE] == \
        OutputEncoder(frame_id='odom', world_frame_id='odom').rig_pose(est)


def test_rclpy_decodes_the_same_fields() -> None:
    serialization = pytest.importorskip('rclpy.serialization')
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import PointCloud2
    from visualization_msgs.msg import MarkerArray

    from wavy_triangulation.ros.player import message_class
    est = sample_estimates(8, seed=5)
    enc = OutputEncoder(frame_id='rig')
    cloud = serialization.deserialize_message(enc.points(est), PointCloud2)
    assert cloud.header.frame_id == 'rig' and cloud.width == 8
    assert [r[10] for r in _rows(cloud, '<9f2I')] == est.ids.tolist()
    pixels = serialization.deserialize_message(enc.track_pixels(est), PointCloud2)
    assert [r[0] for r in _rows(pixels, '<I4f')] == est.track_ids.tolist()
    boxes = serialization.deserialize_message(enc.boxes(est), MarkerArray)
    assert [m.id for m in boxes.markers] == [0, *est.ids.tolist()]
    assert boxes.markers[0].action == boxes.markers[0].DELETEALL
    assert boxes.markers[4].scale.x == pytest.approx(est.box_max[3, 0] - est.box_min[3, 0], abs=1e-12)
    est.pose = RigPose(est.stamp_ns, Rotation.from_euler('z', 0.5).as_matrix(), np.array([1.0, 2.0, 3.0]))
    pose = serialization.deserialize_message(enc.rig_pose(est), message_class(RIG_POSE.msgtype))
    assert pose.header.frame_id == 'rig' and (pose.pose.position.x, pose.pose.position.z) == (1.0, 3.0)
    assert pose.pose.orientation.z == pytest.approx(np.sin(0.25), abs=1e-12)
    diag = serialization.deserialize_message(
        diagnostics(stamp_ns=3, level=DiagnosticLevel.ERROR, name='n', message='m', hardware_id='h',
                    values={'a': 0.5}), DiagnosticArray)
    assert diag.status[0].level == DiagnosticStatus.ERROR and diag.status[0].values[0].value == '0.5'


def test_frame_items_encode_each_output_only_when_it_is_asked_for(monkeypatch) -> None:
    """``frame_items`` yields the points before the boxes are encoded (the node publishes them first), and
    collects to exactly ``frame``."""
    enc = OutputEncoder(frame_id='rig')
    est = sample_estimates(5, seed=3)
    calls: list[str] = []
    for name in ('points', 'boxes', 'track_pixels'):
        original = getattr(enc, name)
        monkeypatch.setattr(enc, name, lambda e, original=original, name=name: (calls.append(name), original(e))[1])
    items = enc.frame_items(est)
    assert next(items)[0] is POINTS and calls == ['points']
    assert [t for t, _ in items] == [BOXES, TRACK_PIXELS] and calls == ['points', 'boxes', 'track_pixels']
    assert dict(enc.frame_items(est)) == enc.frame(est)

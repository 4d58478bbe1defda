"""The node publishes the bytes replay writes, under its namespace; received messages decode to the estimates.

The node runs in this process (its own context and domain id). Its publishing path
(``publish_estimates``) and replay's writer (``bag.output_frames.write_frame``) are given the same
frame estimates; what the node publishes is recorded at its publishers, what replay writes is
read back raw from its bag, and the two must be the same bytes per topic. The nodes have a pose
source (pose_source odometry): the frames that used a pose publish it on ``rig_pose``.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

DOMAIN = 100 + (os.getpid() + 71) % 100
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402

from output_estimates import sample_estimates  # noqa: E402
from wavy_triangulation.bag.writer import BagWriter  # noqa: E402
from wavy_triangulation.bag.output_frames import output_encoder, write_frame  # noqa: E402
from wavy_triangulation.frames.pose_buffer import RigPose  # noqa: E402
from wavy_triangulation.outputs.encoders import OutputEncoder  # noqa: E402
from wavy_triangulation.outputs.layout import TRACK_DTYPE, decode_cloud  # noqa: E402
from wavy_triangulation.outputs.topics import BOXES, DIAGNOSTICS, POINTS, RIG_POSE, TRACK_PIXELS  # noqa: E402
from wavy_triangulation.ros.node import TriangulationNode  # noqa: E402
from wavy_triangulation.ros.player import message_class  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
FRAME_TOPICS = (POINTS, BOXES, TRACK_PIXELS)
POSE_ARGS = ['-p', 'pose_source:=odometry']


def _pose(est: object, k: int) -> RigPose:
    """A rig pose for frame ``k`` (turning about z and heaving)."""
    c, s = np.cos(0.1 * k), np.sin(0.1 * k)
    return RigPose(est.stamp_ns, np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]),  # type: ignore[attr-defined]
                   np.array([0.1 * k, -0.2, 0.01 * k - 1.0]))


class _Recorder:
    """Stands in for a publisher: keeps what ``publish`` is given."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def publish(self, data: bytes) -> None:
        assert isinstance(data, bytes)  # rclpy publishes bytes as a serialised message, as they are
        self.sent.append(data)


def _frames() -> list:
    stamps = 1_700_000_000_000_000_000 + np.arange(6) * 33_333_333
    sizes = [0, 1, 5, 40, 200, 3]
    frames = [sample_estimates(n, seed=k, stamp_ns=int(s)) for k, (n, s) in enumerate(zip(sizes, stamps))]
    for k, est in enumerate(frames):
        if k != 2:  # frame 2 had no pose: no PoseStamped
            est.pose = _pose(est, k)
    return frames


def test_live_and_replay_outputs_are_the_same_bytes(tmp_path: Path) -> None:
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN, args=['test', '--ros-args', '--params-file', str(PARAMS), *POSE_ARGS])
    node = TriangulationNode(context=ctx)
    try:
        recorders = {t: _Recorder() for t in node.output_pubs}
        node.output_pubs = dict(recorders)
        frames = _frames()
        for est in frames:
            node.publish_estimates(est)
        node.publish_diagnostics()
        settings = node.settings
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)

    encoder = output_encoder(settings)  # as replay and replay-batch build it
    with BagWriter(tmp_path / 'out', command='test') as out:
        for est in frames:
            write_frame(out, est, encoder, ['left', 'right'])
    written: dict[str, list[tuple[int, bytes]]] = {}
    with Reader(tmp_path / 'out') as reader:
        msgtypes = {c.topic: c.msgtype for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            written.setdefault(conn.topic, []).append((stamp, bytes(raw)))
    for topic in FRAME_TOPICS:
        assert msgtypes[topic.bag_name] == topic.msgtype
        assert [stamp for stamp, _ in written[topic.bag_name]] == [e.stamp_ns for e in frames]
        assert [raw for _, raw in written[topic.bag_name]] == recorders[topic].sent, topic.key
    posed = [e.stamp_ns for e in frames if e.pose is not None]
    assert msgtypes[RIG_POSE.bag_name] == RIG_POSE.msgtype and len(posed) == len(frames) - 1
    assert [stamp for stamp, _ in written[RIG_POSE.bag_name]] == posed
    assert [raw for _, raw in written[RIG_POSE.bag_name]] == recorders[RIG_POSE].sent
    # the node's own diagnostics and its pipeline's distortion statistics, through the same encoders
    assert len(recorders[DIAGNOSTICS].sent) == 2
    # replay's: the pipeline's state per frame, and the distortion statistics of the frames that carry them
    assert len(written[DIAGNOSTICS.bag_name]) == len(frames) + sum(e.distortion is not None for e in frames)


def test_under_a_namespace_the_outputs_move_and_diagnostics_stay(tmp_path: Path) -> None:
    params = tmp_path / 'rig1.yaml'
    params.write_text(PARAMS.read_text().replace('\ntriangulation_node:', '\n/**/triangulation_node:'))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN, args=['test', '--ros-args', '--params-file', str(params), *POSE_ARGS])
    node = TriangulationNode(context=ctx, namespace='/rig1')
    listener = Node('listener', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    names = {POINTS: '/rig1/wavy_triangulation/points', BOXES: '/rig1/wavy_triangulation/boxes',
             TRACK_PIXELS: '/rig1/wavy_triangulation/track_pixels', RIG_POSE: '/rig1/wavy_triangulation/rig_pose',
             DIAGNOSTICS: '/diagnostics'}
    got: dict = {t: [] for t in names}
    raw: dict = {t: [] for t in names}
    try:
        assert {t: node.output_pubs[t].topic_name for t in names} == names
        for t, name in names.items():
            listener.create_subscription(message_class(t.msgtype), name, got[t].append, 10)
            listener.create_subscription(message_class(t.msgtype), name, raw[t].append, 10, raw=True)
        executor.add_node(listener)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not all(node.output_pubs[t].get_subscription_count() >= 2
                                                        for t in names):
            executor.spin_once(timeout_sec=0.05)
        est = sample_estimates(12, seed=9)
        est.pose = _pose(est, 3)
        sent = OutputEncoder(frame_id='odom', world_frame_id='odom').frame(est)
        node.publish_estimates(est)
        node.publish_diagnostics()
        while time.monotonic() < deadline and not all(got[t] and raw[t] for t in names):
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        listener.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert all(got[t] for t in names), {t.key: len(v) for t, v in got.items()}
    for t in (*FRAME_TOPICS, RIG_POSE):  # through the middleware byte for byte as they were encoded
        assert raw[t][0] == sent[t], t.key
    cloud = got[POINTS][0]
    assert cloud.header.frame_id == 'odom' and cloud.width == 12  # a pose source: the world frame
    pose = got[RIG_POSE][0]
    assert pose.header.frame_id == 'odom' and pose.header.stamp.sec * 1_000_000_000 + pose.header.stamp.nanosec \
        == est.stamp_ns
    assert [pose.pose.position.x, pose.pose.position.y, pose.pose.position.z] == pytest.approx([0.3, -0.2, -0.97])
    assert pose.pose.orientation.z == pytest.approx(np.sin(0.15), abs=1e-12)
    assert decode_cloud(bytes(cloud.data), cloud.point_step, cloud.width)['id'].tolist() == est.ids.tolist()
    pixels = got[TRACK_PIXELS][0]
    np.testing.assert_array_equal(decode_cloud(bytes(pixels.data), pixels.point_step, pixels.width,
                                               TRACK_DTYPE)['u1'], est.track_pixels[:, 1, 0].astype(np.float32))
    assert [m.id for m in got[BOXES][0].markers[1:]] == est.ids.tolist()
    status = got[DIAGNOSTICS][0].status[0]
    assert status.name == 'triangulation_node: triangulation' and status.hardware_id == 'odom'
    assert {kv.key for kv in status.values} >= {'rate_hz', 'tracks_alive', 'drops', 'pose_source', 'pose_age_s',
                                                'pose_problems'}


if __name__ == '__main__':
    raise SystemExit(pytest.main([__file__, '-q']))

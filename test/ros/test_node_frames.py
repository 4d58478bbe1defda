"""The live node and the bag reader make the same frames of the same messages (one frame assembler).

The node runs in this process; its callbacks are called directly, as the executor would, with
rclpy messages, and the frames its worker takes are collected instead of processed. The bag
holds the same messages; every CameraInfo, pressure reading and Odometry (the rig's pose, at each
left image's stamp) is logged a little before its frame's images, so the bag's rule of holding a
frame until the log passes its stamp and the node's frame-as-soon-as-paired give the same frames,
with the same rig poses (pose_source odometry; the pose is constant, so the node's newest sample
held and the bag's interpolation agree).
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

DOMAIN = int(os.environ.get('ROS_DOMAIN_ID', '42'))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402

from wavy_triangulation.bag.reader import read_messages  # noqa: E402
from wavy_triangulation.bag.stereo_frames import stereo_frames  # noqa: E402
from wavy_triangulation.bag.writer import TYPESTORE, BagWriter  # noqa: E402
from wavy_triangulation.outputs.typestore import header  # noqa: E402
from wavy_triangulation.settings.parameter_file import read_parameter_file  # noqa: E402
from wavy_triangulation.settings.settings import settings_from_dotted  # noqa: E402
from wavy_triangulation.ros.node import TriangulationNode  # noqa: E402
from wavy_triangulation.ros.player import message_class  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
LEFT, RIGHT = '/stereo/left/image_raw/compressed', '/stereo/right/image_raw/compressed'
ODOM = '/rig/odom'
FRAMES = 8
POSITION, ORIENTATION = (0.4, -1.2, -2.5), (0.0, 0.0, float(np.sin(0.15)), float(np.cos(0.15)))  # yaw 0.3 rad


def _odometry(stamp_ns: int) -> object:
    """nav_msgs/Odometry of the rig (constant pose) in the world frame odom (rosbags message)."""
    t = TYPESTORE.types
    vec = t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    pose = t['geometry_msgs/msg/Pose'](position=t['geometry_msgs/msg/Point'](x=POSITION[0], y=POSITION[1],
                                                                              z=POSITION[2]),
                                       orientation=t['geometry_msgs/msg/Quaternion'](*ORIENTATION))
    return t['nav_msgs/msg/Odometry'](
        header=header(stamp_ns, 'odom'), child_frame_id='rig',
        pose=t['geometry_msgs/msg/PoseWithCovariance'](pose=pose, covariance=np.zeros(36)),
        twist=t['geometry_msgs/msg/TwistWithCovariance'](twist=t['geometry_msgs/msg/Twist'](linear=vec, angular=vec),
                                                         covariance=np.zeros(36)))


def _stamp(msg: object) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)  # type: ignore[attr-defined]


def _messages() -> list[tuple[str, int, object]]:
    """(topic, log time, rosbags message) of the first frames of bags/pool, CameraInfo and pressure logged
    1 ms before their stamp; frame 2's right CameraInfo refused (fx < 0), frame 4's left png corrupt."""
    topics = [LEFT, RIGHT, '/stereo/left/camera_info', '/stereo/right/camera_info', '/rig/pressure']
    items = list(read_messages(REPO / 'bags' / 'pool', topics=topics))
    lefts = sorted(_stamp(i.message) for i in items if i.topic == LEFT)[:FRAMES]
    out = []
    for it in items:
        msg, stamp = it.message, _stamp(it.message)
        if stamp > lefts[-1] + 10_000_000:
            continue
        frame = next((k for k, s in enumerate(lefts) if abs(stamp - s) <= 10_000_000), None)
        if it.topic == '/stereo/right/camera_info' and frame == 2:
            k = np.array(msg.k)
            k[0] = -1.0
            msg = dataclasses.replace(msg, k=k)
        if it.topic == LEFT and frame == 4:
            msg = dataclasses.replace(msg, data=np.frombuffer(b'\x89PNG\r\n\x1a\nbroken', np.uint8))
        early = it.topic.endswith('camera_info') or it.topic == '/rig/pressure'
        out.append((it.topic, stamp - 1_000_000 if early else it.log_time_ns, msg))
        if it.topic == LEFT:
            out.append((ODOM, stamp - 1_000_000, _odometry(stamp)))
    return sorted(out, key=lambda m: m[1])


def test_the_node_and_the_bag_reader_make_the_same_frames(tmp_path: Path) -> None:
    messages = _messages()
    bag = tmp_path / 'same'
    with BagWriter(bag) as out:
        for topic, log_time, msg in messages:
            out.write(topic, log_time, msg)
    settings = settings_from_dotted({**read_parameter_file(PARAMS), 'pose_source': 'odometry'})
    from_bag = list(stereo_frames(bag, settings.rig, **settings.pose_topics, pose=settings.pose))

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN, args=['test', '--ros-args', '--params-file', str(PARAMS),
                                                    '-p', 'pose_source:=odometry'])
    node = TriangulationNode(context=ctx)
    live: list = []
    node._process = live.append  # the worker hands its frames over instead of processing them
    try:
        for topic, _, msg in messages:
            ros_msg = deserialize_message(bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__)),
                                          message_class(msg.__msgtype__))
            if topic.endswith('camera_info'):
                node.on_camera_info(ros_msg, topic.split('/')[2])
            elif topic == '/rig/pressure':
                node.on_pressure(ros_msg)
            elif topic == ODOM:
                node.on_odometry(ros_msg)
            else:
                node.on_image(ros_msg, 0 if topic == LEFT else 1, 'compressed')
                assert node.wait_idle(10.0)
        log = list(node.log_lines)
        values = node.diagnostics_values()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)

    assert len(from_bag) == FRAMES - 1  # frame 4 lost its left image
    assert [f.stamps_ns for f in live] == [f.stamps_ns for f in from_bag]
    for a, b in zip(live, from_bag):
        assert all(np.array_equal(x, y) for x, y in zip(a.images, b.images))
        assert a.lenses == b.lenses and a.lens_problems == b.lens_problems
        assert a.surface_height == pytest.approx(b.surface_height) and b.surface_height is not None
        assert a.pose_required and b.pose_required and len(a.poses) == len(b.poses) == 2
        for pa, pb in zip(a.poses, b.poses):
            assert pa.stamp_ns == pb.stamp_ns and pa.epoch == pb.epoch == 0
            np.testing.assert_allclose(pa.rotation, pb.rotation, atol=1e-12)
            np.testing.assert_allclose(pa.translation, pb.translation, atol=1e-12)
    np.testing.assert_allclose(from_bag[0].poses[1].translation, POSITION, atol=1e-12)
    # the world height: the rig origin's z, the sensor 0 m above it, plus its depth
    assert from_bag[0].surface_height == pytest.approx(POSITION[2] + 0.15, abs=2e-3)
    assert values['pose_source'] == 'odometry' and values['pose_epoch'] == 0 and values['pose_problems'] == 0
    assert any(f.lens_problems for f in from_bag)
    # the bag's frames carry the problems; the node said each of them as it was met
    problems = [p for f in from_bag for p in f.problems]
    assert [p for p in problems if 'CameraInfo refused' in p] and [p for p in problems if 'image skipped' in p]
    assert problems and all(p in log for p in problems), (problems, log)

"""The live node against the stamps real inputs have: duplicates, strays, a stopped input.

The node runs in this process (its own context and domain id); frames are handed to its
image callbacks directly, as the executor would, so the test controls every stamp.
"""
from __future__ import annotations

import copy
import os
import time
from pathlib import Path

import numpy as np

DOMAIN = 100 + (os.getpid() + 53) % 100
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402

from wavy_triangulation.ros.node import TriangulationNode  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
IMAGES = ['/stereo/left/image_raw/compressed', '/stereo/right/image_raw/compressed']


def _messages(n: int) -> dict[str, list]:
    from rclpy.serialization import deserialize_message

    from wavy_triangulation.bag.reader import read_messages
    from wavy_triangulation.bag.writer import TYPESTORE
    from wavy_triangulation.ros.player import message_class
    out: dict[str, list] = {}
    for item in read_messages(REPO / 'bags' / 'pool'):
        msgs = out.setdefault(item.topic, [])
        if len(msgs) < n:
            raw = bytes(TYPESTORE.serialize_cdr(item.message, item.msgtype))
            msgs.append(deserialize_message(raw, message_class(item.msgtype)))
    return out


def _node(ctx: rclpy.Context, *extra: str) -> TriangulationNode:
    rclpy.init(context=ctx, domain_id=DOMAIN, args=['test', '--ros-args', '--params-file', str(PARAMS), *extra])
    return TriangulationNode(context=ctx)


def _restamped(msg, stamp_ns: int):
    out = copy.copy(msg)
    out.header = copy.deepcopy(msg.header)
    out.header.stamp.sec, out.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return out


def test_duplicates_and_stray_stamps_do_not_restart_the_tracks() -> None:
    # every image arrives twice (two publishers of one recording), and once in a while a stray image
    # stamped 0 or an hour ahead: the tracks go on, every frame is processed once
    ctx = rclpy.Context()
    node = _node(ctx)
    try:
        m = _messages(30)
        node.on_camera_info(m['/stereo/left/camera_info'][0], 'left')
        node.on_camera_info(m['/stereo/right/camera_info'][0], 'right')
        ids_at = {}
        for i in range(30):
            for view, topic in enumerate(IMAGES):
                node.on_image(m[topic][i], view, 'compressed')
                node.on_image(m[topic][i], view, 'compressed')
            if i % 7 == 3:
                node.on_image(_restamped(m[IMAGES[0]][i], 0), 0, 'compressed')
            if i == 17:
                node.on_image(_restamped(m[IMAGES[1]][i], 1_700_003_600_000_000_000), 1, 'compressed')
            assert node.wait_idle(10.0)
            time.sleep(3.0 if i == 0 else 0.03)  # asynchronous births come back (the first: a process starts)
            ids_at[i] = set(node.pipeline.front_end.ids.tolist())
        st = node.frames.pairer.stats
        assert st.time_jumps == 0 and st.duplicates == 60 and st.strays == 5
        assert node.stats.frames_processed == 30 and node.stats.clouds_published == 30
        assert ids_at[8] and ids_at[8] & ids_at[29]  # tracks born early are still alive at the end
        assert not [x for x in node.log_lines if 'restarted' in x]
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_stopped_input_ends_the_tracks_by_time() -> None:
    ctx = rclpy.Context()
    node = _node(ctx, '-p', 'max_frame_gap:=0.5')
    try:
        m = _messages(20)
        node.on_camera_info(m['/stereo/left/camera_info'][0], 'left')
        node.on_camera_info(m['/stereo/right/camera_info'][0], 'right')
        for i in range(20):
            for view, topic in enumerate(IMAGES):
                node.on_image(m[topic][i], view, 'compressed')
            assert node.wait_idle(10.0)
            time.sleep(3.0 if i == 0 else 0.03)
        assert node.pipeline.tracks_alive > 0
        node.publish_diagnostics()
        assert node.pipeline.tracks_alive > 0  # not yet stale
        time.sleep(0.7)  # the input stops for longer than max_frame_gap
        node.publish_diagnostics()
        assert node.pipeline.tracks_alive == 0 and node.diagnostics_values()['tracks_alive'] == 0
        assert [x for x in node.log_lines if 'stale tracks ended' in x]
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_outputs_follow_the_nodes_namespace(tmp_path: Path) -> None:
    # one node per rig: under /rig1 its clouds and boxes are /rig1/wavy_triangulation/... (the file's
    # node key must then match the namespaced name: '/**/triangulation_node' matches any namespace)
    params = tmp_path / 'rig1.yaml'
    params.write_text(PARAMS.read_text().replace('\ntriangulation_node:', '\n/**/triangulation_node:'))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN, args=['test', '--ros-args', '--params-file', str(params),
                                                    '-r', '__ns:=/rig1'])
    node = TriangulationNode(context=ctx)
    try:
        assert node.points_pub.topic_name == '/rig1/wavy_triangulation/points'
        assert node.boxes_pub.topic_name == '/rig1/wavy_triangulation/boxes'
        assert node.tracks_pub.topic_name == '/rig1/wavy_triangulation/track_pixels'
        assert node.diag_pub.topic_name == '/diagnostics'
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)

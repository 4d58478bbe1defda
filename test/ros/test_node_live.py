"""The live node in a real rclpy executor, fed by the real-time player from bags/pool.

Everything runs in one process and one context of its own (domain id unique to this test
process, discovery on localhost), except the last test, which runs the node as a
subprocess (``wavy-triangulation run``) and stops it with SIGINT.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

DOMAIN = 100 + os.getpid() % 100
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
from wavy_triangulation.ros.dds_profile import apply_profile  # noqa: E402
apply_profile()  # as run and play do (ros/dds_profile.py): before any participant exists

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from wavy_triangulation.outputs.encoders import DISTORTION_STATUS  # noqa: E402
from wavy_triangulation.outputs.layout import decode_cloud  # noqa: E402
from wavy_triangulation.ros.node import TriangulationNode  # noqa: E402
from wavy_triangulation.ros.player import BagPlayer  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
BAG, PARAMS = REPO / 'bags' / 'pool', REPO / 'config' / 'pool_rig.yaml'
IMAGES = ['/stereo/left/image_raw/compressed', '/stereo/right/image_raw/compressed']


@pytest.fixture(scope='module')
def live():
    """Node + a listener in one SingleThreadedExecutor; the bag played once at 0.2x (6 Hz: this
    shared 2-core machine cannot hold 30 Hz in a test; the 30 Hz latency is the benchmark's) by
    ``wavy-triangulation play`` in a subprocess (as on a robot: a player in this process
    competes with the pipeline for the GIL and delays the images it publishes)."""
    ctx = rclpy.Context()
    # at 0.2x the live stamps of right and left are 3 ms / 0.2 = 15 ms apart: widen the slop
    rclpy.init(context=ctx, domain_id=DOMAIN,
               args=['test', '--ros-args', '--params-file', str(PARAMS), '-p', 'slop:=0.025'])
    node = TriangulationNode(context=ctx)
    player_node, listener = Node('player', context=ctx), Node('listener', context=ctx)
    got: dict[str, list] = {'points': [], 'boxes': [], 'diag': []}
    listener.create_subscription(PointCloud2, '/wavy_triangulation/points', got['points'].append, 50)
    listener.create_subscription(MarkerArray, '/wavy_triangulation/boxes', got['boxes'].append, 50)
    listener.create_subscription(DiagnosticArray, '/diagnostics', got['diag'].append, 50)
    # single-threaded, as the node's main spins it: a multi-threaded executor takes the GIL the
    # pipeline needs (about 10x slower here; bench/live_latency.py)
    executor = SingleThreadedExecutor(context=ctx)
    for n in (node, player_node, listener):
        executor.add_node(n)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    player = BagPlayer(player_node, BAG)  # only for the QoS checks: the bag is played by a subprocess
    env = {**os.environ, 'PYTHONPATH': str(REPO), 'ROS_DOMAIN_ID': str(DOMAIN)}  # other test modules set theirs
    played = subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', 'play', str(BAG), '--wait', '15',
                             '--rate', '0.2'], env=env, capture_output=True, text=True, timeout=40)
    matched = player.wait_for_subscribers(1.0, IMAGES, settle_s=0.0)
    stats = played
    node.wait_idle(10.0)
    time.sleep(1.2)  # last clouds delivered, one diagnostics period
    yield {'node': node, 'player': player, 'stats': stats, 'matched': matched, **got}
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    spinner.join(timeout=2.0)


def test_qos_compatible_and_everything_delivered(live):
    node, player = live['node'], live['player']
    assert live['matched'], 'the node did not subscribe to the player topics (QoS mismatch?)'
    for topic in IMAGES:
        subs = node.get_subscriptions_info_by_topic(topic)
        assert subs and all(s.qos_profile.reliability == QoSReliabilityPolicy.BEST_EFFORT for s in subs)
        assert player.publishers[topic].qos_profile.reliability == QoSReliabilityPolicy.RELIABLE
    assert live['stats'].returncode == 0 and 'play: 180 messages' in live['stats'].stdout, live['stats']
    # best effort and a shared 2-core machine: images are lost when the node falls behind
    assert node.stats.images >= 20, node.stats
    assert node.stats.frames_processed >= 5, node.stats


def test_point_cloud_is_sound_and_near_the_targets(live):
    clouds = [decode_cloud(bytes(m.data), m.point_step, m.width) for m in live['points']]
    assert len(clouds) >= 5 and live['points'][-1].header.frame_id == 'rig'
    assert [f.name for f in live['points'][0].fields][:3] == ['x', 'y', 'z']
    surface = 0.15
    seen: dict[int, int] = {}
    grew = again = 0
    for cloud in clouds:
        assert len(np.unique(cloud['id'])) == len(cloud)
        assert np.all(cloud['z'] > surface)
        for axis in 'xyz':
            assert np.all(cloud[f'{axis}_min'] <= cloud[axis] + 1e-6)
            assert np.all(cloud[axis] <= cloud[f'{axis}_max'] + 1e-6)
        for i, n in zip(cloud['id'].tolist(), cloud['n_frames'].tolist()):
            # a landmark whose track was lost is still published, unchanged, for a while: never fewer frames
            assert n >= seen.get(i, 0), f'n_frames of landmark {i} decreased'
            grew += n > seen.get(i, 0)
            again += i in seen
            seen[i] = n
    assert grew > 0.5 * again  # most republished landmarks gained frames: the accumulation goes on
    targets = json.loads((BAG / 'ground_truth.json').read_text())['targets'][-1]
    last = clouds[-1]
    old = last[last['n_frames'] >= min(10, int(last['n_frames'].max()))]
    assert len(old) >= 20 and old['n_frames'].min() >= 5, f'{len(old)} tracks, n_frames {old["n_frames"]}'
    pts = np.stack([old['x'], old['y'], old['z']], axis=1)
    dist = np.min([np.abs((pts - np.asarray(t['center'])) @ np.asarray(t['normal'])) for t in targets], axis=0)
    assert np.median(dist) < 0.03 and np.mean(dist < 0.05) >= 0.9, np.percentile(dist, [50, 90, 100])


def test_boxes_and_diagnostics(live):
    boxes = live['boxes'][-1].markers
    assert boxes[0].action == boxes[0].DELETEALL
    assert len(boxes) - 1 == live['points'][-1].width
    statuses = {msg.status[0].name: msg.status[0] for msg in live['diag']}  # the latest of each name
    values = {kv.key: kv.value for kv in statuses['triangulation_node: triangulation'].values}
    for key in ('rate_hz', 'tracks_alive', 'latency_p50_ms', 'latency_p95_ms', 'drops'):
        assert key in values
    # the distortion statistics in use, per camera, beside it
    distortion = {kv.key: float(kv.value) for kv in statuses[DISTORTION_STATUS].values}
    assert all(distortion[f'{c}.sigma_x_px'] > 0 and 0 <= distortion[f'{c}.lag1'] < 1 for c in ('left', 'right'))
    lat = np.asarray(live['node'].latencies_ms)
    print(f'\nlive latency p50 {np.percentile(lat, 50):.1f} ms, p95 {np.percentile(lat, 95):.1f} ms; '
          f'processed {live["node"].stats.frames_processed}, dropped {values["drops"]}')
    assert np.all(np.isfinite(lat)) and np.all(lat > 0)  # the 50 ms p95 target is the benchmark's job


def test_subprocess_node_stops_cleanly_on_sigint(tmp_path):
    env = {**os.environ, 'PYTHONPATH': str(REPO), 'ROS_DOMAIN_ID': str(DOMAIN + 1)}
    proc = subprocess.Popen([sys.executable, '-m', 'wavy_triangulation.cli', 'run', '--params', str(PARAMS)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN + 1)
    executor = SingleThreadedExecutor(context=ctx)
    try:
        node = Node('probe', context=ctx)
        clouds: list = []
        node.create_subscription(PointCloud2, '/wavy_triangulation/points', clouds.append, qos_profile_sensor_data)
        player = BagPlayer(node, BAG)
        assert player.wait_for_subscribers(15.0, IMAGES), 'subprocess node never subscribed'
        executor.add_node(node)
        threading.Thread(target=executor.spin, daemon=True).start()
        player.play()
        deadline = time.monotonic() + 5
        while not clouds and time.monotonic() < deadline:
            time.sleep(0.05)
        assert clouds, 'no PointCloud2 from the subprocess node'
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=15)
        executor.shutdown()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out, out


# ------------------------------------------------------------------ bad input, fed directly
def _bag_messages(n_frames: int) -> dict[str, list]:
    """The first frames of bags/pool as rclpy messages, per topic."""
    from rclpy.serialization import deserialize_message

    from wavy_triangulation.bag.reader import read_messages
    from wavy_triangulation.bag.writer import TYPESTORE
    from wavy_triangulation.ros.player import message_class
    out: dict[str, list] = {}
    for item in read_messages(BAG):
        msgs = out.setdefault(item.topic, [])
        if len(msgs) < n_frames:
            raw = bytes(TYPESTORE.serialize_cdr(item.message, item.msgtype))
            msgs.append(deserialize_message(raw, message_class(item.msgtype)))
    return out


def test_bad_inputs_give_one_line_each_and_the_node_keeps_publishing():
    import copy

    import cv2
    from sensor_msgs.msg import Image
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN + 2, args=['test', '--ros-args', '--params-file', str(PARAMS)])
    node = TriangulationNode(context=ctx)
    try:
        m = _bag_messages(14)
        left, right = m[IMAGES[0]], m[IMAGES[1]]
        infos = m['/stereo/left/camera_info'][0], m['/stereo/right/camera_info'][0]

        def feed(i: int | None = None, lmsg=None, rmsg=None) -> list[str]:
            before, clouds = len(node.log_lines), node.stats.clouds_published
            for view, msg in ((0, lmsg if lmsg is not None else left[i]), (1, rmsg if rmsg is not None else right[i])):
                if msg is not False:
                    node.on_image(msg, view, 'compressed')
            assert node.wait_idle(10.0)
            feed.published = node.stats.clouds_published - clouds
            return list(node.log_lines)[before:]

        lines = feed(0)
        assert len(lines) == 1 and 'no CameraInfo' in lines[0], lines
        node.on_camera_info(infos[0], 'left')
        node.on_camera_info(infos[1], 'right')
        for i in (1, 2, 3):
            assert feed(i) == [] and feed.published == 1
        corrupt = copy.deepcopy(left[4])
        corrupt.data = b'\x89PNG\r\n\x1a\n garbage'
        lines = feed(4, lmsg=corrupt)
        assert len(lines) == 1 and 'could not be decoded' in lines[0], lines
        yuv = Image(header=left[5].header, height=480, width=640, encoding='yuv422', step=1280)
        yuv.data = bytes(480 * 1280)
        before = len(node.log_lines)
        node.on_image(yuv, 0, 'raw')  # the first camera locked onto 'compressed': raw ignored, said once ...
        assert len(node.log_lines) == before + 1 and 'kept /stereo/left/image_raw/compressed' in node.log_lines[-1]
        node.on_image(yuv, 0, 'raw')
        assert len(node.log_lines) == before + 1
        node.frames._transport[0] = None     # ... so unlock it to feed the raw image
        lines = feed(5, lmsg=yuv)
        node.frames._transport[0] = None
        assert len(lines) == 1 and "'yuv422' is not supported" in lines[0], lines
        small = copy.deepcopy(right[6])
        grey = cv2.imdecode(np.frombuffer(bytes(small.data), np.uint8), cv2.IMREAD_GRAYSCALE)
        small.data = cv2.imencode('.png', cv2.resize(grey, (320, 240)))[1].tobytes()
        lines = feed(6, rmsg=small)  # (the right images of frames 4-5 lost their undecodable partners)
        assert [x for x in lines if 'no partner' not in x] and all('no partner' in x or '320' in x for x in lines)
        dropped = node.frames.pairer.stats.dropped
        lines = feed(7, rmsg=False) + feed(8)   # right frame 7 lost (the line may be rate-limited: same kind)
        assert node.frames.pairer.stats.dropped == dropped + 1 and all('has no partner within' in x for x in lines), lines
        assert feed.published == 1
        ids, jumps = node.pipeline.front_end.ids.copy(), node.frames.pairer.stats.time_jumps
        lines = feed(2)                         # one frame from 0.2 s ago, out of order: dropped, no restart
        assert lines and all('arrived after its time had been paired' in x for x in lines), lines
        assert feed.published == 0 and np.array_equal(node.pipeline.front_end.ids, ids)
        assert node.frames.pairer.stats.time_jumps == jumps
        for i in (9, 10, 11):
            assert feed(i) == [] and feed.published == 1
        assert node.stats.input_errors == 2 and node.stats.problems >= 2 and node.stats.frames_processed >= 9
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)

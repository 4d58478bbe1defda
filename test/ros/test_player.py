"""The real-time bag player: topics, QoS, timing, live stamps, --keep-stamps, --loop."""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest

DOMAIN = 100 + (os.getpid() + 71) % 100
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
from wavy_triangulation.ros.dds_profile import apply_profile  # noqa: E402
apply_profile()  # as run and play do (ros/dds_profile.py): before any participant exists

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import CameraInfo, FluidPressure  # noqa: E402

from wavy_triangulation.ros.player import BagPlayer, bag_topics, header_stamp, restamp  # noqa: E402

BAG = Path(__file__).resolve().parents[2] / 'bags' / 'pool'
INFO, PRESSURE = '/stereo/left/camera_info', '/rig/pressure'


def test_restamp_patches_only_the_header_stamp():
    msg = FluidPressure(fluid_pressure=102796.0, variance=1.0)
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 7, 5, 'rig'
    raw = serialize_message(msg)
    assert header_stamp(raw) == 7_000_000_005
    out = restamp(raw, 1_700_000_000_123_456_789)
    assert header_stamp(out) == 1_700_000_000_123_456_789 and len(out) == len(raw) and out[12:] == raw[12:]


def test_bag_topics():
    topics = bag_topics(BAG)
    assert topics[INFO] == 'sensor_msgs/msg/CameraInfo' and len(topics) == 6
    with pytest.raises(FileNotFoundError):
        bag_topics(BAG / 'nope')


@pytest.fixture
def rig():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    player, listener = Node('player', context=ctx), Node('listener', context=ctx)
    got: dict[str, list] = {INFO: [], PRESSURE: []}
    for topic, cls in ((INFO, CameraInfo), (PRESSURE, FluidPressure)):
        # sensor-data (best-effort) subscribers, as the node's: must match the player's publishers
        listener.create_subscription(cls, topic, lambda m, t=topic: got[t].append((time.time_ns(), m)),
                                     qos_profile_sensor_data)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(listener)
    threading.Thread(target=executor.spin, daemon=True).start()
    yield player, got
    executor.shutdown()
    rclpy.try_shutdown(context=ctx)


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_plays_in_real_time_with_live_stamps(rig):
    node, got = rig
    player = BagPlayer(node, BAG, rate=2.0, topics=[INFO, PRESSURE])
    assert player.wait_for_subscribers(5.0)
    t0 = time.monotonic()
    stats = player.play()
    elapsed = time.monotonic() - t0
    time.sleep(0.3)
    assert 0.4 < elapsed < 0.9  # a 0.97 s bag at 2x
    assert stats.per_topic == {INFO: 30, PRESSURE: 10}
    assert len(got[INFO]) >= 28 and len(got[PRESSURE]) >= 9
    for received, msg in got[INFO]:
        assert abs(received - _stamp(msg)) < 200_000_000  # stamps are "now"
    stamps = [_stamp(m) for _, m in got[INFO]]
    assert all(0.010 < (b - a) / 1e9 < 0.025 for a, b in zip(stamps, stamps[1:]))  # 33 ms / 2


def test_keep_stamps_and_loop(rig):
    node, got = rig
    player = BagPlayer(node, BAG, rate=4.0, topics=[PRESSURE], keep_stamps=True, loop=True)
    assert player.wait_for_subscribers(5.0)
    stop = threading.Event()
    threading.Timer(0.6, stop.set).start()
    stats = player.play(stop)
    time.sleep(0.2)
    assert stats.loops >= 2
    stamps = [_stamp(m) for _, m in got[PRESSURE]]
    assert min(stamps) >= 1_700_000_000_000_000_000 and min(stamps) < 1_700_000_001_000_000_000
    assert any(b < a for a, b in zip(stamps, stamps[1:]))  # recorded stamps: a loop goes back in time


def test_decompressed_images_are_the_decoded_pixels():
    # png CompressedImage CDR -> raw Image CDR (what --decompress publishes), pixel for pixel
    import numpy as np
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image

    from wavy_triangulation.bag.image_decode import decode_image
    from wavy_triangulation.bag.reader import read_messages
    from wavy_triangulation.ros.player import decompressed, raw_messages

    topic = '/stereo/left/image_raw/compressed'
    _, _, raw = next(iter(raw_messages(BAG, [topic])))
    want = decode_image(next(iter(read_messages(BAG, topics={topic}))).message)
    img = deserialize_message(decompressed(raw), Image)
    assert (img.encoding, img.height, img.width, img.step) == ('mono8', 480, 640, 640)
    np.testing.assert_array_equal(np.frombuffer(bytes(img.data), np.uint8).reshape(480, 640), want)
    assert header_stamp(decompressed(raw)) == header_stamp(raw)
    with pytest.raises(ValueError, match='decoded'):
        from wavy_triangulation.bag.writer import TYPESTORE, compressed_image
        bad = compressed_image(want, 5, 'left')
        bad.data = bad.data[:100]
        decompressed(bytes(TYPESTORE.serialize_cdr(bad, 'sensor_msgs/msg/CompressedImage')))

"""The real-time bag player: topics, QoS, timing, live stamps, --keep-stamps, --loop."""
from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

import numpy as np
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
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, FluidPressure, Imu  # noqa: E402

from wavy_triangulation.errors import BagReadError  # noqa: E402
from wavy_triangulation.ros.player import BagPlayer, bag_topics, header_stamp, restamp  # noqa: E402
from wavy_triangulation.errors import ImageDecodeError

BAG = Path(__file__).resolve().parents[2] / 'bags' / 'pool'
INFO, PRESSURE = '/stereo/left/camera_info', '/rig/pressure'
ODOM, IMU = '/rig/odom', '/rig/imu'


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
    with pytest.raises(BagReadError, match="bag not found"):
        bag_topics(BAG / 'nope')


@pytest.fixture
def rig():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    player, listener = Node('player', context=ctx), Node('listener', context=ctx)
    got: dict[str, list] = {INFO: [], PRESSURE: [], ODOM: [], IMU: []}
    for topic, cls in ((INFO, CameraInfo), (PRESSURE, FluidPressure), (ODOM, Odometry), (IMU, Imu)):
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


def test_the_rig_pose_inputs_are_played_with_live_stamps(rig, tmp_path):
    """A bag with the vehicle's Odometry and Imu (the pose sources): both played (every topic by default),
    restamped like the images, to sensor-data subscribers."""
    from wavy_triangulation.bag.writer import TYPESTORE, BagWriter, imu
    from wavy_triangulation.outputs.typestore import header
    t = TYPESTORE.types
    bag = tmp_path / 'pose_bag'
    with BagWriter(bag, command='test') as out:
        for k in range(5):
            stamp = 1_700_000_000_000_000_000 + k * 20_000_000
            odom = t['nav_msgs/msg/Odometry'](
                header=header(stamp, 'odom'), child_frame_id='rig',
                pose=t['geometry_msgs/msg/PoseWithCovariance'](pose=t['geometry_msgs/msg/Pose'](
                    position=t['geometry_msgs/msg/Point'](x=0.1 * k, y=0.0, z=-1.0),
                    orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)),
                    covariance=np.zeros(36)),
                twist=t['geometry_msgs/msg/TwistWithCovariance'](twist=t['geometry_msgs/msg/Twist'](
                    linear=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                    angular=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)), covariance=np.zeros(36)))
            out.write(ODOM, stamp, odom)
            out.write(IMU, stamp + 1_000_000, imu(np.array([0.0, 0.0, 0.0, 1.0]), stamp + 1_000_000, 'imu'))
    node, got = rig
    player = BagPlayer(node, bag)
    assert sorted(player.publishers) == [IMU, ODOM] and 'Odometry' in player.describe()
    assert player.wait_for_subscribers(5.0)
    stats = player.play()
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and (len(got[ODOM]) < 5 or len(got[IMU]) < 5):
        time.sleep(0.02)
    assert stats.per_topic == {ODOM: 5, IMU: 5} and len(got[ODOM]) == 5 and len(got[IMU]) == 5
    assert [m.pose.pose.position.x for _, m in got[ODOM]] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    for received, msg in got[ODOM] + got[IMU]:
        assert abs(received - _stamp(msg)) < 200_000_000  # stamps are "now"
    assert got[ODOM][0][1].header.frame_id == 'odom' and got[ODOM][0][1].child_frame_id == 'rig'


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

    from wavy_triangulation.frames.image_decode import decode_image
    from wavy_triangulation.bag.reader import read_messages
    from wavy_triangulation.ros.player import decompressed, raw_messages

    topic = '/stereo/left/image_raw/compressed'
    _, _, raw = next(iter(raw_messages(BAG, [topic])))
    want = decode_image(next(iter(read_messages(BAG, topics={topic}))).message)
    img = deserialize_message(decompressed(raw), Image)
    assert (img.encoding, img.height, img.width, img.step) == ('mono8', 480, 640, 640)
    np.testing.assert_array_equal(np.frombuffer(bytes(img.data), np.uint8).reshape(480, 640), want)
    assert header_stamp(decompressed(raw)) == header_stamp(raw)
    with pytest.raises(ImageDecodeError, match='decoded'):
        from wavy_triangulation.bag.writer import TYPESTORE, compressed_image
        bad = compressed_image(want, 5, 'left')
        bad.data = bad.data[:100]
        decompressed(bytes(TYPESTORE.serialize_cdr(bad, 'sensor_msgs/msg/CompressedImage')))


# ---------------------------------------------------------------- hostile and broken bags (issue 13)
REPO = Path(__file__).resolve().parents[2]
STRING_DEF = b'string data'


def _mcap(path: Path, channels: list[tuple[str, str]], messages: int = 3) -> Path:
    """A bare MCAP file: one channel per (topic, schema name), ``messages`` std_msgs/String CDRs on each."""
    from mcap.writer import Writer
    from std_msgs.msg import String

    raw = serialize_message(String(data='hello'))
    with path.open('wb') as stream:
        writer = Writer(stream)
        writer.start(profile='ros2', library='test')
        for k, (topic, schema) in enumerate(channels):
            sid = writer.register_schema(name=schema, encoding='ros2msg', data=STRING_DEF)
            cid = writer.register_channel(topic=topic, message_encoding='cdr', schema_id=sid)
            for i in range(messages):
                t = 1_700_000_000_000_000_000 + i * 10_000_000 + k
                writer.add_message(channel_id=cid, log_time=t, publish_time=t, data=raw)
        writer.finish()
    return path


def _sentinel_package(root: Path) -> Path:
    """A package ``evilpkg`` on sys.path whose import would write ``root/imported``."""
    pkg = root / 'evilpkg'
    pkg.mkdir()
    flag = root / 'imported'
    code = f'open({str(flag)!r}, "w").write("imported")\n'
    (pkg / '__init__.py').write_text(code)
    (pkg / 'msg.py').write_text(code + 'class X:\n    pass\n')
    return flag


def test_message_types_named_by_a_bag_are_never_imported(rig, tmp_path, monkeypatch):

    node, _ = rig
    flag = _sentinel_package(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    bag = _mcap(tmp_path / 'crafted.mcap', [
        ('/a/evil', 'evilpkg/msg/X'), ('/b/evil_legacy', 'evilpkg/X'), ('/c/os', 'os/msg/System'),
        ('/d/traversal', 'std_msgs/msg/../X'), ('/e/not_a_message', 'std_msgs/msg/Metaclass_String'),
        ('/z/ok', 'std_msgs/msg/String')])
    player = BagPlayer(node, bag)
    assert sorted(player.publishers) == ['/z/ok']
    assert player.stats.skipped_topics == ['/a/evil', '/b/evil_legacy', '/c/os', '/d/traversal', '/e/not_a_message']
    assert not flag.exists() and 'evilpkg' not in sys.modules and 'evilpkg.msg' not in sys.modules
    assert player.play().per_topic == {'/z/ok': 3}


def _play_cli(*args: str, timeout: float = 60.0):
    import subprocess

    env = {**os.environ, 'PYTHONPATH': str(REPO), 'ROS_DOMAIN_ID': str(DOMAIN)}
    return subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', 'play', *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_play_does_not_run_a_module_a_bag_names(tmp_path):
    # importing unittest.__main__ runs unittest's command line
    bag = _mcap(tmp_path / 'unittest.mcap', [('/a/unittest', 'unittest/__main__/X'), ('/z/ok', 'std_msgs/msg/String')])
    proc = _play_cli(str(bag), '--wait', '0')
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert 'Ran 0 tests' not in out and 'usage: python -m unittest' not in out and 'Traceback' not in out, out
    skipped = [line for line in proc.stderr.splitlines() if '/a/unittest' in line]
    assert len(skipped) == 1 and 'not played' in skipped[0], proc.stderr
    assert 'play: 3 messages on 1 topics' in proc.stdout, out


@pytest.mark.parametrize('kind', ['random', 'truncated', 'directory', 'metadata'])
def test_play_refuses_broken_bags_in_one_line(tmp_path, kind):
    import random

    if kind == 'random':
        bag = tmp_path / 'random.mcap'
        bag.write_bytes(random.Random(3).randbytes(5000))
    elif kind == 'truncated':  # the magic and the first chunk's start: the chunk breaks off
        bag = tmp_path / 'cut.mcap'
        bag.write_bytes((REPO / 'bags' / 'pool_rig_info' / 'pool_rig_info.mcap').read_bytes()[:30_000])
    elif kind == 'directory':
        bag = tmp_path / 'notabag'
        bag.mkdir()
        (bag / 'readme.txt').write_text('hello')
    else:
        bag = tmp_path / 'badmeta'
        bag.mkdir()
        (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    proc = _play_cli(str(bag), '--wait', '0')
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr and lines and lines[-1].startswith('wavy-triangulation play: error: ')
    assert str(bag) in lines[-1], lines


def test_a_bag_that_breaks_off_is_played_up_to_the_break(tmp_path):
    data = (REPO / 'bags' / 'pool_rig_info' / 'pool_rig_info.mcap').read_bytes()
    bag = tmp_path / 'cut.mcap'
    bag.write_bytes(data[:52_000])  # every chunk but the summary
    proc = _play_cli(str(bag), '--wait', '0', '--rate', '8')
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr, proc.stderr
    assert 'play: 140 messages on 3 topics' in proc.stderr and 'breaks off' in proc.stderr.splitlines()[-1]


def test_decompress_lists_and_names_the_raw_topics_it_publishes():
    left = '/stereo/left/image_raw'
    proc = _play_cli(str(BAG), '--decompress', '--topics', left + '/compressed', '--wait', '0.5')
    assert proc.returncode == 0, proc.stderr
    assert f'{left} (Image, decoded from {left}/compressed)' in proc.stdout
    warning = [line for line in proc.stderr.splitlines() if 'no subscriber' in line]
    assert len(warning) == 1 and f'on {left} after' in warning[0] and '/compressed' not in warning[0], proc.stderr


def test_no_subscriber_names_the_other_transport(rig):
    from sensor_msgs.msg import CompressedImage

    from wavy_triangulation.commands.play import _no_subscriber

    node, _ = rig
    left = '/stereo/left/image_raw'
    node.create_subscription(CompressedImage, left + '/compressed', lambda m: None, qos_profile_sensor_data)
    player = BagPlayer(node, BAG, topics=[left + '/compressed'], decompress=True)
    assert not player.wait_for_subscribers(0.3, player.image_topics())
    line = _no_subscriber(player, player.image_topics(), 0.3)
    assert f'on {left} after' in line and f'a subscriber is on {left}/compressed: play without --decompress' in line


def test_play_waits_for_a_subscriber_that_comes_late(rig):
    # Matching a participant takes up to ~3 s with Fast DDS here (measured 0-3.6 s), so a node
    # started with (or shortly after) play subscribes seconds into play's wait: the default
    # wait must cover that instead of warning "no subscriber" and playing into the void
    import subprocess

    from sensor_msgs.msg import CompressedImage

    node, _ = rig
    images = ['/stereo/left/image_raw/compressed', '/stereo/right/image_raw/compressed']
    env = {**os.environ, 'PYTHONPATH': str(REPO), 'ROS_DOMAIN_ID': str(DOMAIN)}
    proc = subprocess.Popen([sys.executable, '-m', 'wavy_triangulation.cli', 'play', str(BAG), '--topics', *images],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30.0
        while not all(node.count_publishers(t) for t in images) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert all(node.count_publishers(t) for t in images), 'play never created its publishers'
        time.sleep(2.2)  # play has been waiting longer than this already
        for topic in images:
            node.create_subscription(CompressedImage, topic, lambda m: None, qos_profile_sensor_data)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert 'no subscriber' not in err, err
    assert 'play: 60 messages on 2 topics' in out


def test_a_metadata_yaml_of_nested_aliases_is_not_expanded(tmp_path):
    # a 1 KB metadata.yaml whose file list expands to 10^9 names: refused, the storage file found by name
    import resource
    import subprocess

    bag = tmp_path / 'laughs'
    bag.mkdir()
    (bag / 'pool_rig_info.mcap').write_bytes((REPO / 'bags' / 'pool_rig_info' / 'pool_rig_info.mcap').read_bytes())
    lines = ['l0: &l0 [a, b, c, d, e, f, g, h, i, j]']
    lines += [f'l{n}: &l{n} [' + ', '.join([f'*l{n - 1}'] * 10) + ']' for n in range(1, 9)]
    lines += ['rosbag2_bagfile_information:', '  version: 9', '  storage_identifier: mcap',
              '  relative_file_paths: [*l8]']
    (bag / 'metadata.yaml').write_text('\n'.join(lines) + '\n')

    def cap_memory() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))

    env = {**os.environ, 'PYTHONPATH': str(REPO), 'ROS_DOMAIN_ID': str(DOMAIN)}
    try:
        proc = subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', 'play', str(bag), '--wait', '0',
                               '--rate', '4'], cwd=REPO, env=env, capture_output=True, text=True, timeout=45,
                              preexec_fn=cap_memory)
    except subprocess.TimeoutExpired:
        pytest.fail('play did not return within 45 s (the aliases were expanded)')
    assert proc.returncode == 0 and 'Traceback' not in proc.stderr, proc.stderr
    assert 'ignoring unreadable metadata.yaml' in proc.stderr and 'anchor' in proc.stderr
    assert 'play: 140 messages on 3 topics' in proc.stdout


def test_decompressing_a_damaged_png_is_one_error_and_libpng_prints_nothing(capfd) -> None:
    import cv2

    from wavy_triangulation.frames.image_decode import ImageDecodeError
    from wavy_triangulation.bag.writer import TYPESTORE, compressed_image
    from wavy_triangulation.ros.player import decompressed
    img = (np.random.default_rng(1).random((48, 64)) * 255).astype(np.uint8)
    msg = compressed_image(img, 1000, 'left_optical')
    good = bytes(TYPESTORE.serialize_cdr(msg, 'sensor_msgs/msg/CompressedImage'))
    back = TYPESTORE.deserialize_cdr(decompressed(good), 'sensor_msgs/msg/Image')
    assert np.array_equal(np.asarray(back.data).reshape(48, 64), img)
    data = bytearray(cv2.imencode('.png', img)[1].tobytes())
    data[60] ^= 0xFF
    msg.data = np.frombuffer(bytes(data), np.uint8)
    with pytest.raises(ImageDecodeError, match='CRC'):
        decompressed(bytes(TYPESTORE.serialize_cdr(msg, 'sensor_msgs/msg/CompressedImage')))
    assert 'libpng' not in ''.join(capfd.readouterr())

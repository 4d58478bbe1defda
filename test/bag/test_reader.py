"""The bag reader on our own bag and on bare .mcap files nobody here wrote."""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from wavy_triangulation.bag import BagReadError, read_messages
from wavy_triangulation.geometry import LensModel


def test_shipped_rig_bag_reads_in_time_order(repo: Path) -> None:
    items = list(read_messages(repo / 'bags' / 'pool_rig_info'))
    counts = Counter(i.topic for i in items)
    assert counts == {'/stereo/left/camera_info': 60, '/stereo/right/camera_info': 60, '/rig/pressure': 20}
    stamps = [i.log_time_ns for i in items]
    assert stamps == sorted(stamps)
    left = next(i for i in items if i.topic == '/stereo/left/camera_info')
    lens = LensModel.from_camera_info(left.message)
    assert (lens.width, lens.height, lens.model) == (640, 480, 'plumb_bob')


def test_topic_filter(repo: Path) -> None:
    items = list(read_messages(repo / 'bags' / 'pool_rig_info', topics=['/rig/pressure']))
    assert len(items) == 20 and all(i.msgtype == 'sensor_msgs/msg/FluidPressure' for i in items)


def test_bare_mcap_file_from_rosbag2(external: Path) -> None:
    path = external / 'mcap_rosbag2/rosbag2/rosbag2_cpp/test/rosbag2_cpp/bags/only_topics.mcap'
    if not path.exists():
        pytest.skip(f'{path} not present')
    from mcap.reader import make_reader

    with path.open('rb') as f:
        expected = sum(1 for _ in make_reader(f).iter_messages())
    assert expected > 0
    assert sum(1 for _ in read_messages(path)) == expected


def test_missing_and_broken_bags(tmp_path: Path) -> None:
    with pytest.raises(BagReadError, match="bag not found"):
        list(read_messages(tmp_path / 'nope'))
    broken = tmp_path / 'broken.mcap'
    broken.write_bytes(b'not an mcap file at all')
    with pytest.raises(BagReadError, match='broken.mcap'):
        list(read_messages(broken))
    empty_dir = tmp_path / 'empty_bag'
    empty_dir.mkdir()
    with pytest.raises(BagReadError, match='empty_bag'):
        list(read_messages(empty_dir))

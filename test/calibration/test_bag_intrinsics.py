"""``calibrate`` without ``--intrinsics``: each camera's in-air intrinsics from the bag's CameraInfo."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[2]
CHECKERBOARD = REPO / 'bags' / 'checkerboard'


def _cli(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300, env={'PYTHONPATH': str(REPO), 'PATH': '/usr/bin:/bin'})


def test_the_intrinsics_are_the_simulated_cameras_lenses() -> None:
    from wavy_triangulation.calibration.bag_intrinsics import intrinsics_from_bag

    truth = json.loads((CHECKERBOARD / 'ground_truth.json').read_text())['cameras']
    lenses = intrinsics_from_bag(CHECKERBOARD, ['/stereo/left/camera_info', '/stereo/right/camera_info'])
    for lens, cam in zip(lenses, truth, strict=True):
        np.testing.assert_allclose(lens.K, cam['K'])
        np.testing.assert_allclose(lens.D[:len(cam['D'])], cam['D'])
        assert [lens.width, lens.height] == cam['size']


def test_calibrate_runs_without_intrinsics_files(tmp_path: Path) -> None:
    out = tmp_path / 'rig.yaml'
    done = _cli('calibrate', str(CHECKERBOARD), '--board', '10x8', '--square', '0.03', '--distances', '0.005',
                '0.008', '--fix-layers', '1', '--max-poses', '3', '--quiet', '--output', str(out))
    assert done.returncode == 0, done.stderr
    assert 'in-air intrinsics from the bag' in done.stderr and '/stereo/left/camera_info' in done.stderr
    params = yaml.safe_load(out.read_text())['/**/triangulation_node']['ros__parameters']
    assert params['cameras'] == ['left', 'right']


def test_a_bag_without_camera_info_names_the_topic_and_the_option(tmp_path: Path) -> None:
    src = tmp_path / 'no_info'
    _copy_topics(CHECKERBOARD, src, {'/stereo/left/image_raw/compressed', '/stereo/right/image_raw/compressed'},
                 limit=4)
    done = _cli('calibrate', str(src), '--board', '10x8', '--square', '0.03', '--quiet',
                '--output', str(tmp_path / 'rig.yaml'))
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert '/stereo/left/camera_info' in lines[0] and '--intrinsics' in lines[0] and 'Traceback' not in done.stderr
    assert not (tmp_path / 'rig.yaml').exists()


def _copy_topics(src: Path, dst: Path, topics: set[str], *, limit: int) -> None:
    """The first ``limit`` messages per topic of ``topics`` of a bag, copied byte for byte by rosbags."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    written: dict[str, int] = {}
    with Reader(src) as reader, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=store)
                 for c in reader.connections if c.topic in topics}
        for conn, stamp, data in reader.messages([c for c in reader.connections if c.topic in topics]):
            if written.get(conn.topic, 0) < limit:
                writer.write(conns[conn.topic], stamp, data)
                written[conn.topic] = written.get(conn.topic, 0) + 1

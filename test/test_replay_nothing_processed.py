"""`replay` never reports success for a bag it could not process (issue 13 points 10 and 13).

Missing or wrong camera topics are named with the topics the bag has, before the output is
touched; a bag whose images all fail exits 2 naming why; a file that is not a bag says so;
per-frame problem lines are rate-limited.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.bag import read_messages
from wavy_triangulation.bag.writer import BagWriter
from wavy_triangulation.cli import main

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
POOL = REPO / 'bags' / 'pool'
LEFT, RIGHT = '/stereo/left/image_raw/compressed', '/stereo/right/image_raw/compressed'


def _replay(bag: Path, out: Path, params: Path = PARAMS) -> int:
    return main(['replay', str(bag), '--params', str(params), '--output', str(out), '--quiet'])


def _error(capsys: pytest.CaptureFixture[str]) -> str:
    err = [line for line in capsys.readouterr().err.splitlines() if 'error:' in line]
    assert len(err) == 1, err
    assert 'Traceback' not in err[0] and 'PosixPath' not in err[0] and 'np.' not in err[0]
    return err[0]


def _copy(tmp_path: Path, name: str, change) -> Path:  # type: ignore[no-untyped-def]
    out = tmp_path / name
    with BagWriter(out) as bag:
        for it in read_messages(POOL):
            msg = change(it.topic, it.message)
            if msg is not None:
                bag.write(it.topic, it.log_time_ns, msg)
    return out


def test_a_wrong_image_topic_is_named_with_the_topics_the_bag_has(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    params = tmp_path / 'params.yaml'
    params.write_text(PARAMS.read_text().replace('/stereo/right/image_raw', '/stereo/rigth/image_raw'))
    out = tmp_path / 'out'
    assert _replay(POOL, out, params) == 2
    err = _error(capsys)
    assert 'camera right' in err and '/stereo/rigth/image_raw' in err and RIGHT in err  # what it has
    assert not out.exists()


def test_a_bag_with_only_the_left_camera(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    left_only = _copy(tmp_path, 'left_only', lambda t, m: None if t.startswith('/stereo/right') else m)
    assert _replay(left_only, tmp_path / 'out') == 2
    err = _error(capsys)
    assert 'camera right' in err and LEFT in err and 'replayed 0 frames' not in capsys.readouterr().out


def test_rosbag2s_own_test_bag_has_no_camera_topics(external: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    talker = external / 'mcap_rosbag2/rosbag2/rosbag2_py/test/resources/mcap/talker'
    if not talker.is_dir():
        pytest.skip(f'rosbag2 test bag not present at {talker}')
    assert _replay(talker, tmp_path / 'out') == 2
    err = _error(capsys)
    assert 'nothing to replay' in err and '/topic' in err and 'std_msgs/msg/String' in err


def test_every_image_invalid_exits_2_and_the_lines_are_rate_limited(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    broken = np.frombuffer(b'\x89PNG\r\n\x1a\nbroken', np.uint8)
    bad = _copy(tmp_path, 'bad', lambda t, m: dataclasses.replace(m, data=broken) if t == LEFT else m)
    assert _replay(bad, tmp_path / 'out') == 2
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    errors = [line for line in err if 'error:' in line]
    assert len(errors) == 1 and 'camera(s) left' in errors[0] and 'decoded' in errors[0], errors
    per_image = [line for line in err if 'could not be decoded' in line and 'error:' not in line]
    assert 1 <= len(per_image) <= 5, per_image  # 30 bad images: the first few, then one count
    assert any('30 frames in all' in line for line in per_image), per_image


def test_a_file_that_is_not_a_bag_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    notes = tmp_path / 'notes.mcap'
    notes.write_text('just some text')
    assert _replay(notes, tmp_path / 'out') == 2
    err = _error(capsys)
    assert 'not a bag' in err and 'input ended early' not in err and str(notes) in err


def test_a_parameter_file_that_is_not_utf8_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    params = tmp_path / 'latin1.yaml'
    params.write_bytes(PARAMS.read_bytes().replace(b'# ', '# Größe '.encode('latin-1'), 1))
    assert _replay(POOL, tmp_path / 'out', params) == 2
    err = _error(capsys)
    assert str(params) in err and 'UTF-8' in err


def test_every_camera_info_refused_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A bag whose CameraInfos are all invalid (fx = 0): no camera can be built, no frame is measured;
    before, such a run said '0 estimates published' and exited 0."""
    def zero_fx(topic: str, msg):  # type: ignore[no-untyped-def]
        if topic.endswith('camera_info'):
            k = np.array(msg.k, dtype=np.float64)
            k[0] = 0.0
            return dataclasses.replace(msg, k=k)
        return msg
    bad = _copy(tmp_path, 'no_lens', zero_fx)
    assert _replay(bad, tmp_path / 'out') == 2
    line = _error(capsys)
    assert 'none of the 30 frames could be processed' in line, line

"""Replay keeps going through bad input: one clear line per problem, a valid output bag."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from wavy_triangulation.bag import read_messages
from wavy_triangulation.bag.writer import BagWriter, compressed_image, raw_image
from wavy_triangulation.cli import main
from wavy_triangulation.report.output_bag import read_output_bag

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
LEFT, RIGHT = '/stereo/left/image_raw/compressed', '/stereo/right/image_raw/compressed'


def _stamp(msg: object) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)  # type: ignore[attr-defined]


@pytest.fixture(scope='module')
def bad_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """bags/pool with: no CameraInfo before frame 2, a corrupt png (frame 5 left), a yuv422 raw image
    (frame 7 left, on the raw topic: a second transport, kept out), a half-size right image (frame 9), a dropped right frame (11), and frames 0-5 again
    at the end with their old stamps (a looped bag)."""
    items = list(read_messages(REPO / 'bags' / 'pool'))
    frame_of = {}
    lefts = sorted({_stamp(i.message) for i in items if i.topic == LEFT})
    for k, s in enumerate(lefts):
        frame_of[s] = k
        frame_of[s + 3_000_000] = k
    out = tmp_path_factory.mktemp('bad') / 'bad'
    with BagWriter(out) as bag:
        loop = []
        for it in items:
            msg, topic = it.message, it.topic
            f = frame_of.get(_stamp(msg)) if hasattr(msg, 'header') else None
            if topic.endswith('camera_info') and f is not None and f < 2:
                continue
            if topic == LEFT and f == 5:
                msg = dataclasses.replace(msg, data=np.frombuffer(b'\x89PNG\r\n\x1a\nbroken', np.uint8))
            if topic == LEFT and f == 7:
                img = cv2.imdecode(np.asarray(msg.data), cv2.IMREAD_GRAYSCALE)
                raw = raw_image(img, _stamp(msg), 'left_optical')
                bag.write('/stereo/left/image_raw', it.log_time_ns, dataclasses.replace(raw, encoding='yuv422'))
                continue
            if topic == RIGHT and f == 9:
                img = cv2.imdecode(np.asarray(msg.data), cv2.IMREAD_GRAYSCALE)
                msg = compressed_image(cv2.resize(img, (320, 240)), _stamp(msg), 'right_optical')
            if topic == RIGHT and f == 11:
                continue
            bag.write(topic, it.log_time_ns, msg)
            if f is not None and f <= 5 and not topic.startswith('/rig'):
                loop.append((topic, msg))
        end = items[-1].log_time_ns
        for k, (topic, msg) in enumerate(loop):
            bag.write(topic, end + 1000 * (k + 1), msg)
    return out


def test_every_problem_is_one_line_and_the_replay_completes(bad_bag: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'out'
    assert main(['replay', str(bad_bag), '--params', str(PARAMS), '--output', str(out), '--quiet']) == 0
    err = capsys.readouterr().err.splitlines()
    expected = {'no CameraInfo': 'CameraInfo', 'corrupt png': 'could not be decoded',
                'second transport': 'images on /stereo/left/image_raw too: kept /stereo/left/image_raw/compressed',
                'mismatched size': 'CameraInfo says 640x480',
                'looped bag': 'before the previous frame', 'dropped right frame': 'no partner within'}
    for what, text in expected.items():
        lines = [e for e in err if text in e]
        assert lines, f'{what}: no line with {text!r} in {err}'
        assert all(len(e) < 300 and 'Traceback' not in e for e in lines)
    assert not [e for e in err if e.startswith('[')], err  # no library chatter (OpenCV's own png warnings)
    assert len([e for e in err if 'could not be decoded' in e]) == 2  # once per corrupt png (it is in the loop too)
    frames = read_output_bag(out)
    n = frames.n_points
    assert n[-8] > 50 and n[-1] > 0  # estimating again after every problem, and after the loop restarted
    assert len(frames.clouds) >= 30  # the dropped right frame and the bad ones cost frames, not the bag

"""Replay of bags whose stamps misbehave: every message twice, stray stamps; the estimates must not suffer."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from wavy_triangulation.bag import read_messages
from wavy_triangulation.bag.writer import BagWriter
from wavy_triangulation.cli import main

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
POINTS = '/wavy_triangulation/points'


def _clouds(bag: Path) -> list[tuple[int, bytes]]:
    return [(i.log_time_ns, bytes(i.message.data)) for i in read_messages(bag, topics=[POINTS])]


@pytest.fixture(scope='module')
def original(tmp_path_factory: pytest.TempPathFactory) -> list[tuple[int, bytes]]:
    out = tmp_path_factory.mktemp('orig') / 'out'
    assert main(['replay', str(REPO / 'bags' / 'pool'), '--params', str(PARAMS), '--output', str(out),
                 '--quiet']) == 0
    return _clouds(out)


def test_a_bag_with_every_message_written_twice_gives_the_same_estimates(
        tmp_path: Path, original: list, capsys: pytest.CaptureFixture[str]) -> None:
    twice = tmp_path / 'twice'
    with BagWriter(twice) as bag:
        for it in read_messages(REPO / 'bags' / 'pool'):
            bag.write(it.topic, it.log_time_ns, it.message)
            bag.write(it.topic, it.log_time_ns, it.message)
    out = tmp_path / 'out'
    assert main(['replay', str(twice), '--params', str(PARAMS), '--output', str(out), '--quiet']) == 0
    assert _clouds(out) == original  # bit for bit: the copies are dropped, nothing restarts
    err = capsys.readouterr().err
    assert 'duplicate' in err and 'restarted' not in err


def test_stray_stamps_among_good_images_change_nothing(tmp_path: Path, original: list,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    # an extra left image stamped 0 and one an hour ahead, twice a second: dropped as strays
    odd = tmp_path / 'odd'
    with BagWriter(odd) as bag:
        lefts = 0
        for it in read_messages(REPO / 'bags' / 'pool'):
            bag.write(it.topic, it.log_time_ns, it.message)
            if it.topic == '/stereo/left/image_raw/compressed':
                lefts += 1
            if it.topic == '/stereo/left/image_raw/compressed' and lefts % 15 == 3:
                st = it.message.header.stamp
                for sec in (0, st.sec + 3600):
                    msg = dataclasses.replace(it.message, header=dataclasses.replace(
                        it.message.header, stamp=dataclasses.replace(st, sec=sec)))
                    bag.write(it.topic, it.log_time_ns, msg)
    out = tmp_path / 'out'
    assert main(['replay', str(odd), '--params', str(PARAMS), '--output', str(out), '--quiet']) == 0
    assert _clouds(out) == original
    err = capsys.readouterr().err
    assert 'from the other frames' in err and 'restarted' not in err

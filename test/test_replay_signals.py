"""Stopping `replay` (and `simulate`) with signals, in real subprocesses (issue 13 points 3 and 11).

SIGINT / SIGTERM: the frame in hand is finished, the bag closed (rosbags, mcap and `report`
read it), one line, exit 130 / 143, no traceback and no C++ abort, also in the first second
(while the modules are imported). SIGKILL: the bag is readable up to its last written frame.
"""
from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wavy_triangulation.bag import read_messages
from wavy_triangulation.bag.writer import BagWriter, header
from wavy_triangulation.report.output_bag import read_output_bag

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
LOOPS = 4  # bags/pool four times over (120 frames: long enough to be stopped in the middle)


@pytest.fixture(scope='module')
def long_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """bags/pool repeated with its stamps moved on: one continuous 4 s recording."""
    items = list(read_messages(REPO / 'bags' / 'pool'))
    span = items[-1].log_time_ns - items[0].log_time_ns + 33_333_333
    out = tmp_path_factory.mktemp('long') / 'long'
    with BagWriter(out) as bag:
        for k in range(LOOPS):
            for it in items:
                st = it.message.header.stamp
                stamp = int(st.sec) * 1_000_000_000 + int(st.nanosec) + k * span
                msg = dataclasses.replace(it.message, header=header(stamp, it.message.header.frame_id))
                bag.write(it.topic, it.log_time_ns + k * span, msg)
    return out


def _start(bag: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    return subprocess.Popen([sys.executable, '-m', 'wavy_triangulation.cli', 'replay', str(bag), '--params',
                             str(PARAMS), '--output', str(out), *extra], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_progress(proc: subprocess.Popen[str]) -> list[str]:
    """Stderr lines up to the first progress line (written once 10 % of the frames are done)."""
    lines = []
    assert proc.stderr is not None
    for line in proc.stderr:
        lines.append(line)
        if line.startswith('replay: ') and '%' in line:
            return lines
    pytest.fail(f'replay ended before its first progress line: {"".join(lines)}')


def _assert_clean(err: str) -> None:
    assert 'Traceback' not in err and 'terminate called' not in err and 'KeyboardInterrupt' not in err, err


def _readable_by_everyone(bag: Path) -> int:
    """Frames of an output bag, checked with rosbags, with the mcap library and with our report reader."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        n_rosbags = sum(1 for c, _, _ in reader.messages() if c.topic == '/wavy_triangulation/points')
    with next(bag.glob('*.mcap')).open('rb') as f:
        summary = make_reader(f).get_summary()
        assert summary is not None  # the footer and the summary were written
    frames = read_output_bag(bag)
    assert len(frames.clouds) == n_rosbags
    return n_rosbags


@pytest.mark.parametrize('signum, code', [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_stopped_replay_closes_its_bag_and_exits_cleanly(long_bag: Path, tmp_path: Path, signum: int,
                                                           code: int) -> None:
    out = tmp_path / 'out'
    proc = _start(long_bag, out)
    _wait_for_progress(proc)
    proc.send_signal(signum)
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    _assert_clean(err)
    stops = [line for line in err.splitlines() if 'stopped by' in line]
    assert len(stops) == 1 and signal.Signals(signum).name in stops[0] and str(out) in stops[0]
    n = _readable_by_everyone(out)
    assert 12 <= n < 30 * LOOPS  # at least the frames of the progress line, not all of them
    assert f'replayed {n} frames' in stdout


@pytest.mark.parametrize('signum, code', [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_in_the_first_second_stops_without_a_traceback(long_bag: Path, tmp_path: Path, signum: int,
                                                                code: int) -> None:
    out = tmp_path / 'out'
    proc = _start(long_bag, out, '--quiet')
    time.sleep(0.5)  # the commands' modules are still being imported
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    _assert_clean(err)
    assert len(err.strip().splitlines()) == 1 and 'stopped by' in err


def test_a_killed_replay_leaves_a_bag_readable_up_to_its_last_frame(long_bag: Path, tmp_path: Path) -> None:
    out = tmp_path / 'out'
    proc = _start(long_bag, out)
    _wait_for_progress(proc)
    proc.kill()
    proc.communicate(timeout=60)
    partial = tmp_path / 'out.partial'  # where the unfinished bag is written
    assert not out.exists()
    frames = read_output_bag(partial)
    assert len(frames.clouds) >= 12  # every frame before the progress line was flushed
    assert list(frames.stamps_ns) == sorted(frames.stamps_ns)
    # `report` reads it too, and the next replay replaces it only when asked to
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    report = subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', 'report', str(partial)], cwd=REPO,
                            env=env, capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stderr
    again = _start(REPO / 'bags' / 'pool', out, '--quiet')
    _, err = again.communicate(timeout=120)
    assert again.returncode == 2 and 'unfinished earlier run' in err and partial.exists()

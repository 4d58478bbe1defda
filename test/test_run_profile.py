"""``replay --profile``: the stages of every pair and each thread's CPU, against the run's own clock."""
from __future__ import annotations

import re
import threading
import time
from pathlib import Path

import pytest

from wavy_triangulation.cli import main
from wavy_triangulation.run_profile import RunProfile, thread_cpu_s

REPO = Path(__file__).resolve().parents[1]


def test_thread_cpu_sees_a_busy_thread_by_its_name() -> None:
    """A thread that spins is seen under its name with CPU time growing, up to what it spent itself
    (``time.thread_time`` in the thread: the independent clock); polled, as a loaded machine may give
    it the CPU late."""
    done, spent = threading.Event(), []

    def spin() -> None:
        t = time.thread_time()
        while not done.is_set():
            pass
        spent.append(time.thread_time() - t)

    before = thread_cpu_s().get('spinner', 0.0)
    worker = threading.Thread(target=spin, name='spinner')
    worker.start()
    deadline, during = time.monotonic() + 20.0, 0.0
    while during < 0.05 and time.monotonic() < deadline:
        time.sleep(0.05)
        during = thread_cpu_s().get('spinner', 0.0)
    done.set()
    worker.join()
    assert before == 0.0 and 0.05 <= during <= spent[0] + 0.01


def test_profile_table_orders_and_averages_the_stages() -> None:
    prof = RunProfile()
    prof.start()
    for _ in range(4):
        prof.add({'pipeline': 10.0, 'follow': 6.0, 'tracking': 5.0, 'write': 2.0, 'front_end': 6.0, 'new_stage': 1.0})
    t = time.thread_time()
    while time.thread_time() - t < 0.05:
        pass
    prof.stop()
    lines = prof.table(0.1).splitlines()
    assert lines[0].startswith('profile over 4 pairs, 25.0 ms wall')
    stages = lines[2:lines.index('thread (CPU)                      ms/pair')]
    names = [ln.split()[0] for ln in stages]
    assert names == ['pipeline', 'follow', 'tracking', 'write', 'new_stage']  # a frame's order, then the others
    assert stages[2].startswith('      tracking')  # under follow, under pipeline
    assert 'front_end' not in names  # a sum of other stages is not listed beside them
    assert any(re.match(r'\s+pipeline\s+10\.00$', ln) for ln in lines)
    main_cpu = [float(ln.split()[-1]) for ln in lines if ln.strip().startswith('MainThread')]
    assert main_cpu and main_cpu[0] >= 10.0  # >= 50 ms of CPU over 4 pairs


def test_replay_profile_accounts_for_the_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['replay', str(REPO / 'bags' / 'pool'), '--params', str(REPO / 'config' / 'pool_rig.yaml'),
                 '--output', str(tmp_path / 'out'), '--quiet', '--profile']) == 0
    out = capsys.readouterr().out
    head = re.search(r'profile over (\d+) pairs, ([\d.]+) ms wall and ([\d.]+) ms CPU per pair', out)
    assert head and int(head.group(1)) == 30
    wall = float(head.group(2))
    stage = {m.group(1): float(m.group(2)) for m in re.finditer(r'^\s+(\w+)\s+([\d.]+)$', out, re.M)}
    for name in ('pipeline', 'follow', 'tracking', 'accumulator', 'shared_distortion', 'write', 'MainThread'):
        assert name in stage, name
    # the frame thread's stages are parts of the wall time per pair
    assert stage['pipeline'] + stage['write'] + stage['input_wait'] <= wall * 1.01
    assert stage['follow'] + stage['accumulator'] + stage['shared_distortion'] <= stage['pipeline'] * 1.01
    assert stage['MainThread'] <= float(head.group(3)) * 1.01

"""``triangulation_node``'s command line (issue 13.15) and Ctrl-C at any moment of ``run`` (13.11).

Run as subprocesses with this checkout on PYTHONPATH, as ``ros2 run`` / a terminal would.
Ctrl-C is SIGINT to the whole process group (``os.killpg``), which is what a terminal sends:
it reaches the node and, before the fix, its birth worker process too.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
DOMAIN = 20 + (os.getpid() + 35) % 70
NODE = [sys.executable, '-m', 'wavy_triangulation.ros.node']
RUN = [sys.executable, '-m', 'wavy_triangulation.cli', 'run', '--params', str(PARAMS)]


def _env() -> dict[str, str]:
    return {**os.environ, 'PYTHONPATH': str(REPO), 'ROS_DOMAIN_ID': str(DOMAIN),
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}


def _node(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*NODE, *args], cwd=REPO, env=_env(), capture_output=True, text=True, timeout=60)


def test_help_prints_the_usage():
    for flag in ('--help', '-h'):
        res = _node(flag)
        assert res.returncode == 0, res
        assert res.stdout.startswith('usage: triangulation_node') and '--params-file' in res.stdout, res.stdout
        assert 'missing' not in res.stdout + res.stderr and res.stderr == '', res


def test_no_parameter_file_is_said_as_such():
    res = _node()
    assert res.returncode == 2, res
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and 'no parameter file given' in lines[0] and '--params-file' in lines[0], res.stderr
    assert 'missing' not in res.stderr and 'Traceback' not in res.stderr


def test_bad_arguments_one_line():
    res = _node('--ros-args', '--params-file', str(REPO / 'no_such_file.yaml'))
    assert res.returncode == 2 and res.stderr.strip().splitlines() == [
        f'triangulation_node: error: parameter file {REPO / "no_such_file.yaml"} not found'], res.stderr
    res = _node('--params', str(PARAMS))  # `run`'s option given to the node
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert 'unexpected argument' in res.stderr and '--ros-args' in res.stderr


def test_a_parameter_file_that_would_expand_is_refused_before_rcl_reads_it(tmp_path):
    # rcl expands aliases (a 2 KB billion-laughs file eats the machine) and hangs on a 50 MB list;
    # `ros2 run ... --params-file` goes straight to the node, so the node checks the file first
    bomb = tmp_path / 'bomb.yaml'
    lines = ['triangulation_node:', '  ros__parameters:', '    a0: &a0 [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]']
    lines += [f'    a{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}]' for i in range(1, 12)]
    bomb.write_text('\n'.join(lines) + '\n')
    try:
        res = _node('--ros-args', '--params-file', str(bomb))
    except subprocess.TimeoutExpired:
        pytest.fail('the node expanded the aliases')
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert 'anchor' in res.stderr and str(bomb) in res.stderr and 'Traceback' not in res.stderr


def _start_run() -> subprocess.Popen:
    return subprocess.Popen(RUN, cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _ctrl_c(proc: subprocess.Popen) -> tuple[str, str]:
    """SIGINT to the process group, as a terminal's Ctrl-C; the output."""
    os.killpg(proc.pid, signal.SIGINT)
    try:
        return proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.parametrize('delay_s', [0.2, 0.7, 1.4])
def test_ctrl_c_while_run_starts_prints_no_traceback(delay_s):
    """During the imports, rclpy.init and the node's construction (timing varies with the load:
    three moments across the first second or two)."""
    proc = _start_run()
    time.sleep(delay_s)
    out, err = _ctrl_c(proc)
    assert 'Traceback' not in out + err, err
    assert proc.returncode in (0, 130), (proc.returncode, err)


@pytest.mark.parametrize('delay_s', [0.2, 0.7])
def test_ctrl_c_while_the_console_script_starts_prints_no_traceback(delay_s):
    """``triangulation_node`` as ``ros2 run`` starts it (the console script's entry point)."""
    # SIGINT as a terminal leaves it (a suite started as a background job inherits it ignored, and so would
    # the child: then the Ctrl-C below would be lost before the node installs its own handler)
    script = ('import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); '
              'from wavy_triangulation.entry_points import triangulation_node; sys.exit(triangulation_node())')
    proc = subprocess.Popen([sys.executable, '-c', script, '--ros-args', '--params-file', str(PARAMS)], cwd=REPO,
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    time.sleep(delay_s)
    out, err = _ctrl_c(proc)
    assert 'Traceback' not in out + err, err
    assert proc.returncode in (0, 130), (proc.returncode, err)


def _birth_workers_of(pid: int) -> list[int]:
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
            cmdline = (entry / 'cmdline').read_bytes()
        except OSError:
            continue
        ppid = int(stat.rsplit(')', 1)[1].split()[1])
        if ppid == pid and b'wavy_triangulation.vision.birth_worker' in cmdline:
            found.append(int(entry.name))
    return found


@pytest.mark.skipif(not Path('/proc/self/stat').exists(), reason='needs /proc to find the birth worker process')
def test_ctrl_c_to_the_process_group_of_a_running_node():
    """The node up, its birth worker started: no KeyboardInterrupt traceback from either, the
    worker gone with the node."""
    proc = _start_run()
    try:
        deadline, workers = time.monotonic() + 30, []
        while not workers and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
            workers = _birth_workers_of(proc.pid)
        assert workers, 'the node started no birth worker'
        time.sleep(1.5)  # the worker's imports done: it waits for jobs on its stdin
    finally:
        out, err = _ctrl_c(proc)
    assert 'Traceback' not in out + err and 'KeyboardInterrupt' not in err, err
    assert proc.returncode in (0, 130), (proc.returncode, err)
    deadline = time.monotonic() + 10
    alive = workers
    while alive and time.monotonic() < deadline:
        time.sleep(0.1)
        alive = [w for w in alive if Path(f'/proc/{w}').exists() and 'Z' not in _state(w)]
    assert not alive, f'birth worker(s) {alive} still running after the node stopped'


def _state(pid: int) -> str:
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return 'Z'


_PROBE = '''
import time, rclpy
rclpy.init()
node = rclpy.create_node('namespace_probe')
deadline = time.monotonic() + 40
while time.monotonic() < deadline:
    names = dict(node.get_topic_names_and_types())
    # the node's publishers are discovered one by one: wait for all three outputs and its diagnostics
    if all(f'/rig1/wavy_triangulation/{t}' in names for t in ('points', 'boxes', 'track_pixels')) \
            and '/diagnostics' in names:
        print('\\n'.join(sorted(names)))
        break
    time.sleep(0.2)
rclpy.shutdown()
'''


def test_run_in_a_namespace_with_the_shipped_parameter_file():
    """``run --params config/pool_rig.yaml -- -r __ns:=/rig1`` (the ``run`` docstring's example): the
    shipped file's key matches the node in any namespace, the outputs move under /rig1."""
    proc = subprocess.Popen([*RUN, '--', '-r', '__ns:=/rig1'], cwd=REPO, env=_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        probe = subprocess.run([sys.executable, '-c', _PROBE], env=_env(), capture_output=True, text=True,
                               timeout=90)
    finally:
        out, err = _ctrl_c(proc)
    topics = probe.stdout.split()
    assert '/rig1/wavy_triangulation/points' in topics, (probe.stdout, probe.stderr, err)
    assert '/rig1/wavy_triangulation/boxes' in topics and '/diagnostics' in topics
    assert '/wavy_triangulation/points' not in topics

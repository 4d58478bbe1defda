"""Every shell command in the README's ```bash blocks runs as written.

The commands are parsed from README.md (not copied here), in order, each ``&&``/``;``/line a
command, and run by bash from the repository root with these substitutions:

* ``.venv/bin/wavy-triangulation`` -> ``<this Python> -m wavy_triangulation.cli`` and
  ``.venv/bin/python`` / ``python3`` -> this Python, with PYTHONPATH the repository: the venv
  the README creates is the one running this test (CI made it with the README's own
  ``python3 -m venv .venv && .venv/bin/pip install ...`` prefix, which is skipped here);
* every ``/tmp/...`` path -> the same path under the test's ``tmp_path``.

Long-running commands (``run``, ``play --loop``) are started, must stay alive for a few
seconds while a probe checks that PointCloud2 messages flow, and are stopped with SIGINT
(no traceback). Skipped, each with its reason in ``SKIPPED``: the venv/pip prefix (done by
CI), the test-suite command (this very suite: running it here would recurse), benchmarks
(minutes each, figures rather than checks) and ``colcon``/``ros2`` lines (no ROS install
here; ``.ci/run`` builds the package with colcon). A command the test does not recognise
fails it, so a new kind of README command needs a decision here.
"""
from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, '-m', 'wavy_triangulation.cli']
OPERATORS = {'&&', ';', '||', '|', '>', '>>', '<', '2>', '&'}
SKIPPED = {
    'venv': 'creating the venv: CI already did (it is the one running this test)',
    'pip': 'installing into the venv: CI already did',
    'pytest': 'the test suite itself (this test is part of it: running it here would recurse)',
    'bench': 'a benchmark (minutes each, prints figures rather than checking)',
    'ros': 'colcon / ros2 CLI: no ROS install here (.ci/run checks the colcon build)',
}
ALIVE_S = 3.0  # a long-running command must survive this long
CLOUD_WAIT_S = 60.0  # first PointCloud2 of `run` fed by `play --loop` (2 shared cores: slow start)

PROBE = '''
import sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import PointCloud2
rclpy.init()
node = Node('readme_probe')
got = []
node.create_subscription(PointCloud2, '/wavy_triangulation/points', got.append, qos_profile_sensor_data)
deadline = time.monotonic() + float(sys.argv[1])
while len(got) < 3 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
print(len(got))
'''


@dataclass(frozen=True)
class Command:
    """One README command: its tokens as written and the bash block it came from."""

    tokens: tuple[str, ...]
    block: int

    @property
    def text(self) -> str:
        return ' '.join(self.tokens)

    @property
    def argv(self) -> tuple[str, ...]:
        """The tokens after any leading ``VAR=value`` environment assignments."""
        i = 0
        while i < len(self.tokens) and re.fullmatch(r'[A-Za-z_][A-Za-z0-9_]*=.*', self.tokens[i]):
            i += 1
        return self.tokens[i:]


def bash_blocks(readme: str) -> list[str]:
    """The bodies of the ```bash fenced blocks, in order."""
    blocks, body, inside = [], [], False
    for line in readme.splitlines():
        fence = line.strip()
        if not inside and fence.startswith('```') and fence[3:].strip() in ('bash', 'sh', 'shell', 'console'):
            inside, body = True, []
        elif inside and fence.startswith('```'):
            inside = False
            blocks.append('\n'.join(body))
        elif inside:
            body.append(line)
    assert not inside, 'README.md: unterminated ```bash block'
    return blocks


def commands(readme: str) -> Iterator[Command]:
    """Every command of every bash block: lines joined at a trailing backslash, comments dropped,
    split at newlines, ``&&`` and ``;``."""
    for b, block in enumerate(bash_blocks(readme)):
        for line in block.replace('\\\n', ' ').splitlines():
            lex = shlex.shlex(line, posix=True, punctuation_chars=True)
            lex.whitespace_split = True
            current: list[str] = []
            for token in [*lex, ';']:
                if token in ('&&', ';'):
                    if current:
                        yield Command(tuple(current), b)
                    current = []
                else:
                    current.append(token)


def kind(cmd: Command) -> str:
    """'cli', 'python' (a script or module run by the venv's Python) or a key of SKIPPED."""
    t = cmd.argv
    prog = Path(t[0]).name if t else ''
    if prog.startswith('python') and t[1:3] == ('-m', 'venv'):
        return 'venv'
    if prog in ('pip', 'pip3') or (prog.startswith('python') and t[1:3] == ('-m', 'pip')):
        return 'pip'
    if prog.startswith('python') and t[1:3] == ('-m', 'pytest'):
        return 'pytest'
    if prog.startswith('python') and len(t) > 1 and t[1].startswith('bench/'):
        return 'bench'
    if prog in ('colcon', 'ros2'):
        return 'ros'
    if prog == 'wavy-triangulation':
        return 'cli'
    if prog.startswith('python'):
        return 'python'
    raise AssertionError(f'README command not understood by test/test_readme.py (add a rule): {cmd.text}')


def long_running(cmd: Command) -> bool:
    """``run`` (the node, until Ctrl-C) and ``play --loop``."""
    args = cmd.argv[1:]
    return bool(args) and (args[0] == 'run' or (args[0] == 'play' and '--loop' in args))


def shell_line(cmd: Command, tmp: Path) -> str:
    """The command for bash, with this Python and the /tmp paths moved under ``tmp``."""
    out: list[str] = []
    first = len(cmd.tokens) - len(cmd.argv)  # the program, after any VAR=value
    for i, token in enumerate(cmd.tokens):
        if i == first and Path(token).name == 'wavy-triangulation':
            out += [shlex.quote(p) for p in CLI]
        elif i == first and Path(token).name.startswith('python'):
            out.append(shlex.quote(sys.executable))
        elif token in OPERATORS:
            out.append(token)
        elif token.startswith('/tmp/'):
            out.append(shlex.quote(str(tmp / token.removeprefix('/tmp/'))))
        elif i < first:  # VAR=value: the value may be a /tmp path too
            var, _, value = token.partition('=')
            value = str(tmp / value.removeprefix('/tmp/')) if value.startswith('/tmp/') else value
            out.append(f'{var}={shlex.quote(value)}')
        else:
            out.append(shlex.quote(token))
    return ' '.join(out)


def _env() -> dict[str, str]:
    # a ROS domain of this test only, discovery on this host: the concurrent tests stay apart
    return {**os.environ, 'PYTHONPATH': str(REPO), 'ROS_DOMAIN_ID': str(1 + os.getpid() % 99),
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'PYTHONUNBUFFERED': '1'}


def _run_live(group: list[Command], tmp: Path) -> None:
    """Start the long-running commands of one block together, check them, stop them with SIGINT."""
    procs = []
    for i, cmd in enumerate(group):
        log = (tmp / f'live_{i}.log').open('w+')
        procs.append((cmd, log, subprocess.Popen(['bash', '-o', 'pipefail', '-c', 'exec ' + shell_line(cmd, tmp)],
                                                 cwd=REPO, env=_env(), stdout=log, stderr=subprocess.STDOUT,
                                                 start_new_session=True)))
        time.sleep(1.0)  # in README order: the node first, then what feeds it
    try:
        probe = None
        if any(c.argv[1] == 'run' for c in group) and any(c.argv[1] == 'play' for c in group):
            probe = subprocess.run([sys.executable, '-c', PROBE, str(CLOUD_WAIT_S)], cwd=REPO, env=_env(),
                                   capture_output=True, text=True, timeout=CLOUD_WAIT_S + 30)
        else:
            time.sleep(ALIVE_S)
        for cmd, log, proc in procs:
            log.seek(0)
            assert proc.poll() is None, f'README command exited early (rc {proc.returncode}): {cmd.text}\n{log.read()}'
        if probe is not None:
            print(f'clouds seen by the probe: {probe.stdout.strip()}')
            assert probe.returncode == 0, probe.stderr
            assert int(probe.stdout.split()[-1]) > 0, \
                f'no PointCloud2 in {CLOUD_WAIT_S:.0f} s from: {"; ".join(c.text for c in group)}'
    finally:
        for _, _, proc in reversed(procs):
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for cmd, log, proc in procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                pytest.fail(f'README command did not stop on SIGINT within 30 s: {cmd.text}')
            log.seek(0)
            text = log.read()
            log.close()
            assert 'Traceback' not in text, f'{cmd.text} after SIGINT:\n{text}'
            assert proc.returncode in (0, 130), f'{cmd.text}: rc {proc.returncode} after SIGINT\n{text}'


def test_commands_are_parsed_in_order() -> None:
    readme = ('x\n```bash\npython3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/wavy-triangulation '
              'replay a --output /tmp/o\n```\n```python\nnot shell\n```\n```bash\n.venv/bin/wavy-triangulation '
              'calibrate b \\\n    --output /tmp/r.yaml   # a comment\n.venv/bin/python bench/x.py  # c\n'
              '.venv/bin/python bench/y.py\nA=/tmp/b .venv/bin/wavy-triangulation describe-rig x | head -1\n```\n')
    cmds = list(commands(readme))
    assert [c.tokens[0] for c in cmds] == ['python3', '.venv/bin/pip', '.venv/bin/wavy-triangulation',
                                           '.venv/bin/wavy-triangulation', '.venv/bin/python', '.venv/bin/python', 'A=/tmp/b']
    assert [kind(c) for c in cmds] == ['venv', 'pip', 'cli', 'cli', 'bench', 'bench', 'cli']
    assert cmds[3].tokens == ('.venv/bin/wavy-triangulation', 'calibrate', 'b', '--output', '/tmp/r.yaml')
    assert shell_line(cmds[3], Path('/x')).endswith("--output /x/r.yaml")
    piped = cmds[-1]
    assert kind(piped) == 'cli' and piped.argv[:2] == ('.venv/bin/wavy-triangulation', 'describe-rig')
    assert shell_line(piped, Path('/x')) == f"A=/x/b {shlex.join(CLI)} describe-rig x | head -1"


def test_every_readme_command_runs(tmp_path: Path) -> None:
    cmds = list(commands((REPO / 'README.md').read_text(encoding='utf-8')))
    ran, skipped, live = [], [], []
    for cmd in cmds:
        if live and live[-1].block != cmd.block:  # a block's long-running commands run together
            _run_live(live, tmp_path)
            live = []
        k = kind(cmd)
        if k in SKIPPED:
            skipped.append(f'{cmd.text}: {SKIPPED[k]}')
            continue
        if k == 'cli' and long_running(cmd):
            live.append(cmd)
            continue
        t0 = time.monotonic()
        done = subprocess.run(['bash', '-o', 'pipefail', '-c', shell_line(cmd, tmp_path)], cwd=REPO, env=_env(),
                              capture_output=True, text=True, timeout=600)
        print(f'{time.monotonic() - t0:6.1f} s  {cmd.text}')
        assert done.returncode == 0, f'README command failed (rc {done.returncode}): {cmd.text}\n{done.stderr[-3000:]}'
        assert 'Traceback' not in done.stderr, f'{cmd.text}:\n{done.stderr}'
        ran.append(cmd.text)
    if live:
        _run_live(live, tmp_path)
    print('\nran:', *ran, *(c.text for c in cmds if kind(c) == 'cli' and long_running(c)), sep='\n  ')
    print('skipped:', *skipped, sep='\n  ')
    subcommands = {c.argv[1] for c in cmds if kind(c) == 'cli' and len(c.argv) > 1}
    assert {'replay', 'report', 'calibrate', 'run', 'play'} <= subcommands, subcommands  # the parse found them

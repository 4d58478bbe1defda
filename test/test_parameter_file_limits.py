"""Hostile parameter files (issue 13, point 9): refused in one line, rc 2, before anything expands them.

Every command that reads a parameter file is run as a user would (a subprocess of the CLI). A
"billion laughs" file (nested YAML mapping aliases, 2 KB, 10^9 leaves once expanded) never
finishes where aliases are expanded, so a run that does not return within the timeout is the
failure; the address space of the child is capped so such a run cannot eat the machine.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
POOL_RIG = REPO / 'config' / 'pool_rig.yaml'
INFO_BAG = REPO / 'bags' / 'pool_rig_info'
TIMEOUT_S = 45
ADDRESS_SPACE = 3 << 30


def _cap_memory() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


def _cli(*args: str, tmp_path: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, 'PYTHONPATH': str(REPO), 'ROS_DOMAIN_ID': str(150 + os.getpid() % 50),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    try:
        return subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', *args], cwd=REPO, env=env,
                              capture_output=True, text=True, timeout=TIMEOUT_S, preexec_fn=_cap_memory)
    except subprocess.TimeoutExpired:
        pytest.fail(f'{args[0]} did not return within {TIMEOUT_S} s (the aliases were expanded)')


def _rig_lines() -> list[str]:
    """pool_rig.yaml's own lines (its ros__parameters block), to which hostile keys are added."""
    return POOL_RIG.read_text().splitlines()


def _with_parameter(tmp_path: Path, preamble: list[str], key_lines: list[str],
                    lines: list[str] | None = None) -> Path:
    """pool_rig.yaml (or ``lines`` of it) with ``preamble`` at the top and ``key_lines`` last under
    its ros__parameters (the file ends inside that block)."""
    lines = _rig_lines() if lines is None else lines
    indent = ' ' * 4
    assert lines[-1].startswith(indent + ' ')  # the last line is inside ros__parameters
    path = tmp_path / 'hostile.yaml'
    path.write_text('\n'.join([*preamble, *lines, *(indent + k for k in key_lines)]) + '\n')
    return path


def billion_laughs(tmp_path: Path, levels: int = 9, width: int = 10) -> Path:
    keys = [chr(ord('a') + i) for i in range(width)]
    pre = ['l0: &l0 {' + ', '.join(f'{k}: 1' for k in keys) + '}']
    pre += [f'l{n}: &l{n} {{' + ', '.join(f'{k}: *l{n - 1}' for k in keys) + '}' for n in range(1, levels)]
    path = _with_parameter(tmp_path, pre, [f'laughs: *l{levels - 1}'])
    assert path.stat().st_size < 4096
    return path


def _assert_refused(proc: subprocess.CompletedProcess, path: Path, *words: str) -> None:
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert len(lines) == 1 and 'Traceback' not in proc.stderr, proc.stderr[-2000:]
    assert str(path) in lines[0] and all(w in lines[0] for w in words), lines[0]


@pytest.mark.parametrize('command', [
    ['replay', str(INFO_BAG), '--quiet'],
    ['describe-rig', str(INFO_BAG)],
    ['learn-distortion', str(INFO_BAG)],
    ['run'],
])
def test_billion_laughs_is_refused_by_every_reader(tmp_path: Path, command: list[str]) -> None:
    path = billion_laughs(tmp_path)
    extra = ['--output', str(tmp_path / 'out')] if command[0] in ('replay', 'learn-distortion') else []
    proc = _cli(*command, '--params', str(path), *extra, tmp_path=tmp_path)
    _assert_refused(proc, path, 'alias' if 'alias' in proc.stderr else 'anchor')
    assert not (tmp_path / 'out').exists()


def test_list_aliases_do_not_reach_rcl(tmp_path: Path) -> None:
    # a list anchored in one key and aliased in another: rcl's own parser raised an RCLError traceback
    lines = [line.replace('position: [-0.1375', 'position: &p [-0.1375') for line in _rig_lines()]
    path = _with_parameter(tmp_path, [], ['spare_position: *p'], lines)
    assert '&p' in path.read_text()
    proc = _cli('run', '--params', str(path), tmp_path=tmp_path)
    _assert_refused(proc, path, 'anchor &p', 'left.position')


def test_a_list_beyond_the_limit_is_refused_naming_the_key(tmp_path: Path) -> None:
    path = _with_parameter(tmp_path, [], ['huge: [' + ', '.join(['0.5'] * 10_001) + ']'])
    proc = _cli('run', '--params', str(path), tmp_path=tmp_path)
    _assert_refused(proc, path, 'ros__parameters.huge', '10000')


def test_a_file_beyond_the_size_limit_is_refused(tmp_path: Path) -> None:
    path = _with_parameter(tmp_path, ['# ' + 'x' * (1 << 20)], [])
    proc = _cli('describe-rig', str(INFO_BAG), '--params', str(path), tmp_path=tmp_path)
    _assert_refused(proc, path, '1 MB')

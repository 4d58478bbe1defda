"""The console scripts of setup.py in a Python without the requirements (colcon in its own venv):
one line naming the missing module, that Python and the fix, no traceback."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def console_scripts() -> list[tuple[str, str, str]]:
    """(script, module, function) of every console script setup.py declares."""
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == 'entry_points':
            scripts = ast.literal_eval(node.value)['console_scripts']
            out = []
            for line in scripts:
                name, _, target = (s.strip() for s in line.partition('='))
                module, _, func = target.partition(':')
                out.append((name, module.strip(), func.strip()))
            return out
    raise AssertionError('setup.py declares no entry_points')


def _script(module: str, func: str) -> str:
    # what pip and colcon write into the console script, with the checkout importable
    return (f'import sys; sys.path.insert(0, {str(REPO)!r}); from {module} import {func}; '
            f'sys.exit({func}())')


@pytest.mark.parametrize(('name', 'module', 'func'), console_scripts())
def test_a_python_without_numpy_gets_one_line(name: str, module: str, func: str) -> None:
    # -I -S: no site-packages, so none of requirements.txt is importable (numpy first); 'replay --help' needs
    # the command's module (the top-level --help lists the commands without importing any)
    args = ['replay', '--help'] if name == 'wavy-triangulation' else ['--help']
    done = subprocess.run([sys.executable, '-I', '-S', '-c', _script(module, func), *args],
                          capture_output=True, text=True, timeout=60, cwd='/')
    lines = done.stderr.strip().splitlines()
    assert done.returncode in (1, 2) and len(lines) == 1, done.stderr
    line = lines[0]
    assert line.startswith(f'{name}: ') and ' is not importable by ' in line, line
    assert sys.executable in line and 'requirements.txt' in line and 'colcon' in line and 'README' in line


def test_the_scripts_still_run_with_the_requirements() -> None:
    scripts = {n: (m, f) for n, m, f in console_scripts()}
    assert set(scripts) == {'wavy-triangulation', 'triangulation_node'}
    done = subprocess.run([sys.executable, '-c', _script(*scripts['wavy-triangulation']), '--version'],
                          capture_output=True, text=True, timeout=60, cwd='/')
    assert done.returncode == 0 and done.stdout.startswith('wavy-triangulation '), done.stderr


def test_ctrl_c_inside_a_c_extensions_initialisation_is_a_stop(monkeypatch: pytest.MonkeyPatch) -> None:
    """pybind11 turns a KeyboardInterrupt during a module's initialisation (rclpy's ``_rclpy_pybind11``, hit by
    a Ctrl-C 0.2 s into ``triangulation_node``) into ``ImportError: initialization failed`` raised from it."""
    from wavy_triangulation import entry_points

    def interrupted(name: str):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError('initialization failed') from exc

    monkeypatch.setattr(entry_points.importlib, 'import_module', interrupted)
    assert entry_points.triangulation_node() == 130

    def broken(name: str):
        raise ImportError('initialization failed')  # a real failure: still a traceback

    monkeypatch.setattr(entry_points.importlib, 'import_module', broken)
    with pytest.raises(ImportError, match='initialization failed'):
        entry_points.triangulation_node()

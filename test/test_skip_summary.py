"""Without the third-party data the run says how many tests skipped and why, one line per reason."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

TINY = '''
import pytest

def test_a(external): pass
def test_b(external): pass
def test_c(): pytest.skip('no GPU here')
def test_d(): pass
'''


def test_the_summary_names_each_skip_reason(tmp_path: Path) -> None:
    (tmp_path / 'test_tiny.py').write_text(TINY)
    absent = tmp_path / 'no_external'
    env = {**os.environ, 'WAVY_TRIANGULATION_EXTERNAL': str(absent),
           'PYTHONPATH': os.pathsep.join([str(REPO / 'test'), str(REPO)])}
    # -p conftest: this repository's test/conftest.py as a plugin for a test outside the tree
    done = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'conftest', '-p', 'no:cacheprovider',
                           '--rootdir', str(tmp_path), str(tmp_path / 'test_tiny.py')],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    external = [ln for ln in lines if ln.startswith('2 skipped: ')]
    assert len(external) == 1, done.stdout
    assert str(absent) in external[0] and 'shared/external' in external[0] and 'README' in external[0]
    assert '1 skipped: no GPU here' in lines, done.stdout
    assert lines[-1].startswith('1 passed, 3 skipped'), done.stdout

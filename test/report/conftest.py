"""One replay of bags/pool (and of bags/lab_tank, another scene) per session for the report's tests."""
from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PARAMS = REPO / 'config' / 'pool_rig.yaml'


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    """``wavy-triangulation ARGS`` of this checkout, in a subprocess (rc, stdout, stderr as text)."""
    return subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', *args], cwd=REPO, capture_output=True,
                          text=True, timeout=300, env={**os.environ, 'PYTHONPATH': str(REPO)})


@pytest.fixture
def run_cli() -> Callable[..., subprocess.CompletedProcess[str]]:
    """:func:`cli` as a fixture (tests cannot import this conftest by name)."""
    return cli


def _replay(bag: str, out: Path, *extra: str) -> Path:
    done = cli('replay', str(REPO / 'bags' / bag), '--params', str(PARAMS), '--output', str(out), '--quiet', *extra)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope='session')
def pool_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """bags/pool replayed (output topics only: no CameraInfo in it)."""
    return _replay('pool', tmp_path_factory.mktemp('report') / 'pool_out')


@pytest.fixture(scope='session')
def lab_out_with_inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """bags/lab_tank replayed with its input topics copied (its CameraInfo are in the output)."""
    return _replay('lab_tank', tmp_path_factory.mktemp('report') / 'lab_out', '--with-inputs')


@pytest.fixture(scope='session')
def lab_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """bags/lab_tank replayed, output topics only."""
    return _replay('lab_tank', tmp_path_factory.mktemp('report') / 'lab_out_only')

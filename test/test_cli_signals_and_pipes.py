"""The command line on a closed pipe and on signals before any command runs (issue 13 points 11, 19)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _popen(*args: str, **kwargs: object) -> subprocess.Popen[bytes]:
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    return subprocess.Popen([sys.executable, '-m', 'wavy_triangulation.cli', *args], cwd=REPO, env=env,
                            **kwargs)  # type: ignore[call-overload]


def test_a_closed_stdout_pipe_ends_quietly() -> None:
    """``describe-rig ... | head -1``: the reader has gone before the output is written."""
    read_end, write_end = os.pipe()
    proc = _popen('describe-rig', 'bags/pool_rig_info', '--params', 'config/pool_rig.yaml',
                  stdout=write_end, stderr=subprocess.PIPE)
    os.close(write_end)
    os.close(read_end)  # like `head` after its line, before anything is printed here
    _, err = proc.communicate(timeout=120)
    text = err.decode()
    assert 'Broken pipe' not in text and 'Traceback' not in text and 'Exception ignored' not in text, text
    assert text.strip() == '' and proc.returncode == 141


@pytest.mark.parametrize('signum, code', [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_while_the_modules_load_is_one_line(signum: int, code: int, tmp_path: Path) -> None:
    proc = _popen('describe-rig', 'bags/pool_rig_info', '--params', 'config/pool_rig.yaml',
                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    time.sleep(0.4)  # numpy, OpenCV, rosbags ... are being imported
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=120)
    text = err.decode()
    assert proc.returncode == code, text
    assert 'Traceback' not in text and len(text.strip().splitlines()) == 1 and 'stopped by' in text

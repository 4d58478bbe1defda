"""`simulate --quiet` prints no progress; `--stats` names the views as `learn-distortion` does."""
from __future__ import annotations

from pathlib import Path

import pytest

from wavy_triangulation.cli import main

TINY = Path(__file__).with_name('tiny_scenario.yaml')


def test_quiet_and_camera_names(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'tiny'
    assert main(['simulate', str(TINY), '--output', str(out), '--supersample', '1', '--quiet', '--stats',
                 '--stats-frames', '4']) == 0
    captured = capsys.readouterr()
    assert captured.err == ''  # no progress bar at all
    assert '  left: sigma = ' in captured.out and '  right: sigma = ' in captured.out
    assert 'view 0' not in captured.out and 'view 1' not in captured.out

"""Replay of a bag that breaks off: the output holds everything before the break."""
from __future__ import annotations

from pathlib import Path

import pytest

from wavy_triangulation.cli import main
from wavy_triangulation.report.output_bag import read_output_bag

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'


def test_a_truncated_input_still_gives_a_readable_output_up_to_the_break(tmp_path: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    src = REPO / 'bags' / 'pool'
    cut = tmp_path / 'cut'
    cut.mkdir()
    data = next(src.glob('*.mcap')).read_bytes()
    (cut / 'cut.mcap').write_bytes(data[:len(data) // 2])
    out = tmp_path / 'out'
    code = main(['replay', str(cut), '--params', str(PARAMS), '--output', str(out), '--quiet'])
    err = capsys.readouterr().err
    frames = read_output_bag(out)
    assert 5 <= len(frames.clouds) < 30  # what came before the break was processed and written
    if code != 0:
        assert 'replay: error:' in err or 'error' in err.splitlines()[-1]
        assert len(err.strip().splitlines()[-1]) < 400

"""Replay of the shipped bags end to end against their ground truth, and the report on its output."""
from __future__ import annotations

import json
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.bag import read_messages
from wavy_triangulation.cli import main
from wavy_triangulation.report.ground_truth import error_table, true_points
from wavy_triangulation.report.output_bag import read_output_bag

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'


@pytest.fixture(scope='module')
def pool_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('replay') / 'pool_out'
    assert main(['replay', str(REPO / 'bags' / 'pool'), '--params', str(PARAMS), '--output', str(out), '--quiet']) == 0
    return out


def test_replay_writes_every_output_topic_once_per_frame(pool_out: Path) -> None:
    counts = Counter(m.topic for m in read_messages(pool_out))
    truth = json.loads((REPO / 'bags' / 'pool' / 'ground_truth.json').read_text())
    for topic in ('/wavy_triangulation/points', '/wavy_triangulation/boxes', '/wavy_triangulation/track_pixels'):
        assert counts[topic] == truth['frames'], topic
    # /diagnostics: the pipeline's status and the distortion statistics in use, per frame
    assert counts['/diagnostics'] == 2 * truth['frames']


def test_replay_estimates_match_the_ground_truth(pool_out: Path) -> None:
    frames = read_output_bag(pool_out)
    table = error_table(frames, true_points(frames, REPO / 'bags' / 'pool' / 'ground_truth.json'))
    late = table.n_frames >= 16
    assert late.sum() > 100
    assert np.median(table.relative[late]) < 0.025  # the paper's pool was 3-7 % off (Table 1)
    assert table.inside[late].mean() > 0.85
    first = table.n_frames == 3
    assert np.median(table.relative[late]) < np.median(table.relative[first])  # more frames, better


def test_replay_is_deterministic(pool_out: Path, tmp_path: Path) -> None:
    again = tmp_path / 'again'
    assert main(['replay', str(REPO / 'bags' / 'pool'), '--params', str(PARAMS), '--output', str(again),
                 '--quiet']) == 0
    a, b = read_output_bag(pool_out), read_output_bag(again)
    assert all(np.array_equal(x, y) for x, y in zip(a.clouds, b.clouds)) and len(a.clouds) == len(b.clouds)


def test_report_writes_the_table_and_plots(pool_out: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'report'
    assert main(['report', str(pool_out), '--truth', str(REPO / 'bags' / 'pool' / 'ground_truth.json'),
                 '--output', str(out)]) == 0
    text = capsys.readouterr().out
    assert '| 16 |' in text and 'truth in box' in text
    for name in ('summary.md', 'summary.json', 'points_and_boxes.png', 'uncertainty_over_time.png',
                 'error_vs_frames.png'):
        assert (out / name).stat().st_size > 0
    nums = json.loads((out / 'summary.json').read_text())
    assert nums['relative_error_median_at_16'] < 0.025


def test_bad_params_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text(PARAMS.read_text().replace('frame_id: rig', 'frame_id: rig\n    slop: fast'))
    assert main(['replay', str(REPO / 'bags' / 'pool'), '--params', str(bad), '--output', str(tmp_path / 'o')]) == 2
    err = capsys.readouterr().err.strip()
    assert 'slop' in err and len(err.splitlines()) == 1
    bad.write_text(PARAMS.read_text().replace('frame_id: rig', 'frame_id: rig\n    max_tracks: 0'))
    assert main(['replay', str(REPO / 'bags' / 'pool'), '--params', str(bad), '--output', str(tmp_path / 'o')]) == 2
    assert 'max_tracks' in capsys.readouterr().err
    shutil.rmtree(tmp_path / 'o', ignore_errors=True)

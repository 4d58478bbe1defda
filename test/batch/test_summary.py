"""``batch.summary``: a bag's saved state, its report and the table over all bags.

Truth: outcomes built here with known counts (the sums, means and rows are computed by hand), and the
files the functions write, read back.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from wavy_triangulation.batch.summary import (DONE, FAILED, REPORT_FILE, SKIPPED, STATE_FILE, SUMMARY_FILE, BagOutcome,
                                              bag_report, load_state, save_state, summary_table, write_reports)


def full_outcome() -> BagOutcome:
    return BagOutcome('pool-1a2b3c4d', '/data/bags/pool', 'ab' * 32, DONE, frames=300, published_frames=290,
                      estimates=1450, seconds=12.5, chunks=3, continued=[12, 9],
                      problems={'frame dropped': [4, 'frame at 1.000 s is 2.0 ms older: frame dropped'],
                                'no pair': [1, 'left image without a right one']},
                      reason=None, output='/out/pool-1a2b3c4d/bag')


def test_save_state_then_load_state_gives_the_outcome_back(tmp_path: Path) -> None:
    """Every field survives the round trip through batch.json (a folder made as needed, no temporary file
    left behind); saving again replaces it."""
    outcome = full_outcome()
    save_state(tmp_path / 'new' / 'pool', outcome)
    assert sorted(p.name for p in (tmp_path / 'new' / 'pool').iterdir()) == [STATE_FILE]
    assert load_state(tmp_path / 'new' / 'pool') == outcome
    failed = BagOutcome('x', '/x', 'cd' * 32, FAILED, reason='input ended early: cut at 3 s')
    save_state(tmp_path / 'new' / 'pool', failed)
    assert load_state(tmp_path / 'new' / 'pool') == failed


@pytest.mark.parametrize('content', [b'{"name": "pool", "bag": "/b", "ke', b'[1, 2]', b'null', b'"text"',
                                     b'{"name": "pool"}', b'\xff\xfe not utf-8',
                                     b'{"name": "a", "bag": "b", "key": "k", "status": "done", "extra": 1}'])
def test_load_state_of_a_corrupt_file_is_none(tmp_path: Path, content: bytes) -> None:
    """A truncated, non-object, incomplete, non-UTF-8 or foreign batch.json: None (the bag is replayed
    again), never an exception."""
    (tmp_path / STATE_FILE).write_bytes(content)
    assert load_state(tmp_path) is None


def test_load_state_without_a_file_is_none(tmp_path: Path) -> None:
    """No batch.json (or no folder at all): None."""
    assert load_state(tmp_path) is None and load_state(tmp_path / 'missing') is None


def test_outcome_rates() -> None:
    """Throughput: frames over task seconds (300 / 12.5 = 24); points per published frame 1450 / 290 = 5;
    problems counted over kinds (4 + 1); 0 when nothing ran."""
    o = full_outcome()
    assert (o.throughput, o.points_per_frame, o.problem_count) == (24.0, 5.0, 5)
    empty = BagOutcome('e', '/e', 'k', FAILED)
    assert (empty.throughput, empty.points_per_frame, empty.problem_count) == (0.0, 0.0, 0)


def table_rows(text: str) -> list[list[str]]:
    """The cells of each row of the markdown table in ``text`` (header and separator left out)."""
    lines = [ln for ln in text.splitlines() if ln.startswith('|')]
    return [[c.strip() for c in ln.strip('|').split('|')] for ln in lines[2:]]


def outcomes() -> list[BagOutcome]:
    return [
        BagOutcome('pool', '/b/pool', 'k1', DONE, frames=30, published_frames=28, estimates=120, seconds=3.0,
                   problems={'frame dropped': [2, 'frame dropped first']}),
        BagOutcome('lab_tank', '/b/lab_tank', 'k2', DONE, frames=20, published_frames=20, estimates=50, seconds=4.0),
        BagOutcome('static', '/b/static', 'k3', SKIPPED, frames=30, published_frames=30, estimates=90, seconds=10.0,
                   problems={'no pair': [3, 'left without right']}),
        BagOutcome('checkerboard', '/b/checkerboard', 'k4', FAILED, frames=5, seconds=1.0,
                   problems={'bag cut': [1, 'input ended early: cut']}, reason='input ended early: cut at 0.2 s'),
    ]


def test_summary_table_has_a_row_per_bag_and_a_total() -> None:
    """One row per bag in order (name, status, frames, points, pairs/s, problems; a failed bag's reason in
    place of its problems) and a total: 4 bags, 2 done 1 skipped 1 failed, the frames (30 + 20) and points
    (120 + 50) of the bags replayed, the mean of their throughputs ((10 + 5) / 2), every problem (2 + 3 + 1);
    and the batch's frames over its wall time (50 / 2 s)."""
    text = summary_table(outcomes(), wall_s=2.0)
    rows = table_rows(text)
    assert len(rows) == 5 and all(len(r) == 6 for r in rows)
    assert rows[:4] == [['pool', 'done', '30', '120', '10.0', '2 (1 kinds)'],
                        ['lab_tank', 'done', '20', '50', '5.0', '0'],
                        ['static', 'skipped', '30', '90', '3.0', '3 (1 kinds)'],
                        ['checkerboard', 'failed', '5', '0', '5.0', 'input ended early: cut at 0.2 s']]
    assert rows[4] == ['**4 bags**', '2 done, 1 skipped, 1 failed', '50', '170', '7.5 mean', '6']
    assert text.rstrip().endswith('25.0 pairs/s over the batch (2.0 s)')


def test_summary_table_of_skipped_bags_only_has_no_batch_rate() -> None:
    """Nothing replayed this run (every bag skipped): totals 0 and no pairs/s line."""
    skipped = [o for o in outcomes() if o.status == SKIPPED]
    text = summary_table(skipped, wall_s=0.5)
    assert table_rows(text)[-1] == ['**1 bags**', '0 done, 1 skipped, 0 failed', '0', '0', '0.0 mean', '3']
    assert 'over the batch' not in text


def test_bag_report_says_status_reason_and_problems_by_count() -> None:
    """report.md: the status with a failed bag's reason, the output bag (or none), the counts, the boundaries'
    continued landmarks and the problems, most frequent first."""
    text = bag_report(full_outcome())
    assert text.startswith('# pool-1a2b3c4d\n')
    assert '- status: done\n' in text and '- output bag: `/out/pool-1a2b3c4d/bag`' in text
    assert '- frames replayed: 300 (290 with estimates published)' in text
    assert '- estimates published: 1450 (5.0 points per frame)' in text
    assert '- landmarks continued across each chunk boundary (ids kept, estimates joined): 12, 9' in text
    problems = text.split('## Problems')[1]
    assert problems.index('| 4 | frame at') < problems.index('| 1 | left image')
    failed = bag_report(outcomes()[3])
    assert '- status: failed -- input ended early: cut at 0.2 s' in failed and '- output bag: none' in failed


def test_write_reports_writes_this_runs_reports_and_the_summary(tmp_path: Path) -> None:
    """Each bag of this run (not a skipped one) gets OUT/<name>/report.md; OUT/summary.md is the table under
    a heading, and its text is returned."""
    text = write_reports(tmp_path, outcomes(), wall_s=2.0)
    assert sorted(p.parent.name for p in tmp_path.glob(f'*/{REPORT_FILE}')) == ['checkerboard', 'lab_tank', 'pool']
    assert (tmp_path / SUMMARY_FILE).read_text() == '# replay-batch\n\n' + text
    assert (tmp_path / 'pool' / REPORT_FILE).read_text() == bag_report(outcomes()[0])
    assert json.loads(json.dumps(text))  # plain text

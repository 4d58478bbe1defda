"""Per-frame problem lines rate-limited per kind (issue 13 point 13)."""
from __future__ import annotations

import io

import pytest

from wavy_triangulation.problem_log import ProblemLog, problem_kind


def test_lines_differing_only_in_numbers_are_one_kind() -> None:
    assert problem_kind('/a at 12.5 s: 640x480') == problem_kind('/a at 13.25 s: 320x240')
    assert problem_kind('/a: black') != problem_kind('/a: frozen')


def test_first_few_then_counts_then_a_summary() -> None:
    out = io.StringIO()
    log = ProblemLog('replay', stream=out, first=3, every=100)
    for k in range(1000):
        log.report(f'{k / 30:.3f} s', f'/stereo/left at {k} s: png could not be decoded')
        log.report(f'{k / 30:.3f} s', 'view right rejected: black')
    log.finish()
    lines = out.getvalue().splitlines()
    assert log.total == 2000
    for text in ('could not be decoded', 'black'):
        mine = [line for line in lines if text in line]
        assert mine[0].startswith('replay: 0.000 s: ') and len(mine[:3]) == 3
        counts = [line for line in mine if 'similar' in line]
        assert len(counts) == 9 and all('(+99 similar' in line for line in counts)  # 997 more: 9 per 100
        assert mine[-1].startswith('replay: 1000 frames in all with: ') and '(first at 0.000 s)' in mine[-1]
        assert len(mine) == 3 + 9 + 1
    with pytest.raises(ValueError):
        ProblemLog('x', first=0)

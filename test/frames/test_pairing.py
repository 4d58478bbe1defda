"""Approximate-time pairing: slop, orphans, duplicates, reordering, strays, gaps and loops."""
from __future__ import annotations

import numpy as np

from wavy_triangulation.frames.pairing import ApproximateTimePairer


def test_pairer_pairs_within_slop_drops_orphans_and_restarts_on_time_jumps() -> None:
    p = ApproximateTimePairer(2, slop_ns=5, jump_ns=1000)
    assert p.add(0, 100, 'a') == []
    assert p.add(1, 103, 'b') == [([100, 103], ['a', 'b'])]
    assert p.add(0, 200, 'c') == []
    assert p.add(1, 230, 'd') == []  # 200 can never be paired: dropped
    assert p.stats.dropped == 1
    assert p.add(0, 231, 'e') == [([231, 230], ['e', 'd'])]
    assert 'no partner' in p.stats.problems[0]
    # a loop back in time: believed once every view is on the new time line, then pairing goes on
    assert p.add(0, -5000, 'f') == [] and p.stats.time_jumps == 0
    assert p.add(1, -4998, 'g') == [] and p.add(0, -4900, 'h') == []
    assert p.add(1, -4898, 'i') == [([-5000, -4998], ['f', 'g']), ([-4900, -4898], ['h', 'i'])]
    assert p.stats.time_jumps == 1 and 'went back' in p.stats.problems[-1]


MS = 1_000_000


def _stream(n: int, period: int = 33 * MS, delay: int = 3 * MS) -> list[tuple[int, int]]:
    """(view, stamp) of n stereo frames in arrival order."""
    return [(v, k * period + v * delay) for k in range(n) for v in (0, 1)]


def _pair_all(p: ApproximateTimePairer, msgs: list[tuple[int, int]]) -> list[list[int]]:
    return [stamps for v, s in msgs for stamps, _ in p.add(v, s, s)]


def test_pairer_drops_duplicates_without_restarting() -> None:
    p = ApproximateTimePairer(2, slop_ns=10 * MS)
    twice = [m for m in _stream(20) for _ in range(2)]  # a bag with every message written twice
    sets = _pair_all(p, twice)
    assert sets == [[k * 33 * MS, (k * 33 + 3) * MS] for k in range(20)]
    assert p.stats.time_jumps == 0 and p.stats.dropped == 0
    assert p.stats.duplicates == 40
    assert all('duplicate' in line for line in p.take_problems()) and not p.stats.problems


def test_pairer_tolerates_reordering_inside_the_pairing_window() -> None:
    # two publishers on the left topic, stamps 5 ms apart, arriving in either order (a few ms out of
    # order, inside the 10 ms slop); the right camera's one publisher 3 ms after the first
    rng = np.random.default_rng(3)
    msgs = []
    for k in range(30):
        left = [(0, 33 * k * MS), (0, (33 * k + 5) * MS)]
        if rng.random() < 0.5:
            left.reverse()
        msgs += left + [(1, (33 * k + 3) * MS)]
    p = ApproximateTimePairer(2, slop_ns=10 * MS)
    sets = _pair_all(p, msgs)
    assert p.stats.time_jumps == 0
    assert len(sets) == 30 and all(abs(b - a) <= 10 * MS for a, b in sets)  # every right image paired
    assert [b for _, b in sets] == [(33 * k + 3) * MS for k in range(30)]  # in time order
    assert p.stats.strays == 0
    assert p.stats.dropped + p.stats.late == 29  # the surplus left images, counted (the last still queued)


def test_pairer_drops_stray_stamps_and_keeps_pairing() -> None:
    # one image stamped 0, or an hour ahead, once in a while among good ones: dropped, nothing restarts
    base = 1_700_000_000_000_000_000
    msgs = [(v, base + s) for v, s in _stream(40)]
    strays = {10: 0, 30: base + 3_600_000_000_000, 50: 0}
    arriving = []
    for i, m in enumerate(msgs):
        arriving.append(m)
        if i in strays:
            arriving.append((0, strays[i]))
    p = ApproximateTimePairer(2, slop_ns=10 * MS)
    sets = _pair_all(p, arriving)
    assert len(sets) == 40 and p.stats.time_jumps == 0
    assert p.stats.strays == 3
    assert sum('from the other frames' in line for line in p.stats.problems) == 3


def test_pairer_follows_a_genuine_gap_ahead() -> None:
    p = ApproximateTimePairer(2, slop_ns=10 * MS)
    msgs = _stream(5) + [(v, s + 20_000 * MS) for v, s in _stream(5)]
    sets = _pair_all(p, msgs)
    assert len(sets) == 10 and p.stats.gaps == 1 and p.stats.time_jumps == 0 and p.stats.strays == 0


def test_bad_pairing_settings_are_parameter_errors() -> None:
    import pytest

    from wavy_triangulation.errors import ParameterError
    for kw, text in (({'slop_ns': -1}, 'slop'), ({'queue_size': 0}, 'queue_size'),
                     ({'slop_ns': 10, 'jump_ns': 10}, 'larger than the slop')):
        with pytest.raises(ParameterError, match=text):
            ApproximateTimePairer(2, **kw)

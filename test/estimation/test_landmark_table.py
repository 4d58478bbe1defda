"""The landmark table: lifecycle by stamps (live / stale / dormant / evicted, ages in closed form),
probation, the max_landmarks bound, attach and lose, unknown ids, the parameters."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation.landmark_table import LandmarkCounts, LandmarkParams, LandmarkTable
from wavy_triangulation.settings.table import BY_NAME

S = 1_000_000_000  # ns per s
T0 = 1_700_000_000 * S  # a realistic epoch: ages are differences of large int64 stamps
PATCH = 11


def _tpl(n: int, value: float = 0.0) -> np.ndarray:
    return np.full((n, 2, PATCH, PATCH), value, np.float32)


def _table(publish_lost_s: float = 1.0, retain_s: float = 3.0, max_landmarks: int = 1000) -> LandmarkTable:
    return LandmarkTable(2, PATCH, LandmarkParams(publish_lost_s=publish_lost_s, retain_s=retain_s,
                                                  max_landmarks=max_landmarks))


def test_the_state_follows_the_age_since_the_last_measurement() -> None:
    # born at T0, measured until T0 + 2 s, lost then: age = stamp - (T0 + 2 s); publish_lost 1 s, retain 3 s
    t = _table()
    lm = t.start(np.array([7]), T0)
    for k in range(1, 5):
        t.measured(lm, T0 + k * S // 2, _tpl(1))
    last = T0 + 2 * S
    t.lose(np.array([7]), _tpl(1))
    expected = [  # (age in ns, stale?, dormant (non-live, may be continued)?, evicted?)
        (0, True, True, False), (S // 2, True, True, False), (S, True, True, False),  # age <= publish_lost: stale
        (S + 1, False, True, False), (3 * S, False, True, False),  # publish_lost < age <= retain: dormant
    ]
    for age, stale, dormant, _ in expected:
        now = last + age
        assert (lm[0] in t.stale(now)) == stale, age
        assert (lm[0] in t.dormant(now)) == dormant, age
        assert t.counts(now) == (0, int(stale), int(dormant and not stale)), age
        assert not len(t.expire(now)) and len(t) == 1, age  # nothing older than retain yet
    assert t.first_ns(lm)[0] == T0
    np.testing.assert_array_equal(t.expire(last + 3 * S + 1), lm)  # age > retain: evicted
    assert len(t) == 0 and t.counts(last + 3 * S + 1) == (0, 0, 0)


def test_a_live_landmark_never_ages_out() -> None:
    t = _table(publish_lost_s=0.0, retain_s=0.0)
    lm = t.start(np.array([1, 2]), T0)
    later = T0 + 3600 * S  # an hour without a measurement, still fed by its track
    assert not len(t.stale(later)) and not len(t.dormant(later)) and not len(t.expire(later))
    assert t.counts(later) == (2, 0, 0)
    np.testing.assert_array_equal(t.of_tracks(np.array([2, 1])), lm[::-1])
    # publish_lost = retain = 0: lost at its last stamp, stale at that instant only, then evicted
    t.lose(np.array([1]), _tpl(1))
    assert list(t.stale(T0)) == [lm[0]] and not len(t.stale(T0 + 1))
    np.testing.assert_array_equal(t.expire(T0 + 1), lm[:1])
    assert t.counts(T0 + 1) == (1, 0, 0)


def test_ids_are_consecutive_and_never_reused() -> None:
    t = _table(retain_s=1.0)
    a = t.start(np.array([10, 11, 12]), T0)
    np.testing.assert_array_equal(a, [0, 1, 2])
    t.lose(np.array([10, 11, 12]), _tpl(3))
    assert len(t.expire(T0 + 2 * S)) == 3 and len(t) == 0
    b = t.start(np.array([13]), T0 + 2 * S)
    t.reset()  # a restart forgets the landmarks, not the count
    c = t.start(np.array([14]), T0 + 3 * S)
    assert b[0] == 3 and c[0] == 4 and len(t) == 1


def test_probation_is_never_published_and_fewer_than_min_frames() -> None:
    t = _table()
    lm = t.start(np.arange(4), T0)  # a start is not a measurement: 0 frames
    for k, n in enumerate((0, 1, 2, 5)):
        for f in range(n):
            t.measured(lm[k:k + 1], T0 + (f + 1) * S // 30, _tpl(1))
    np.testing.assert_array_equal(t.on_probation(lm, 3), [True, True, True, False])
    np.testing.assert_array_equal(t.on_probation(lm, 1), [True, False, False, False])
    t.mark_published(lm[1:2])  # published once: off probation for good, whatever its frame count
    np.testing.assert_array_equal(t.on_probation(lm, 3), [True, False, True, False])
    # a probation eviction is what the pipeline does with a birth it lost: only non-live rows go
    t.evict(lm[:2])  # both live: nothing happens
    assert len(t) == 4
    t.lose(np.array([0]), _tpl(1))
    t.evict(lm[:2])
    np.testing.assert_array_equal(np.sort(t.ids), lm[1:])


def test_max_landmarks_evicts_the_oldest_idle_first() -> None:
    t = _table(retain_s=100.0, max_landmarks=5)
    lm = t.start(np.arange(8), T0)
    # tracks 0..4 are lost with last measurements at T0 + (5 - k) s: landmark 4 is the oldest, 0 the newest
    for k in range(8):
        t.measured(lm[k:k + 1], T0 + (5 - k if k < 5 else 10) * S, _tpl(1))
    t.lose(np.arange(5), _tpl(5))
    gone = t.expire(T0 + 10 * S)  # 8 kept, bound 5: the three oldest idle go
    np.testing.assert_array_equal(np.sort(gone), [2, 3, 4])
    np.testing.assert_array_equal(np.sort(t.ids), [0, 1, 5, 6, 7])
    # the live ones are never evicted, even when they alone exceed the bound
    more = t.start(np.arange(8, 12), T0 + 11 * S)
    gone = t.expire(T0 + 11 * S)
    np.testing.assert_array_equal(np.sort(gone), [0, 1])
    np.testing.assert_array_equal(np.sort(t.ids), np.r_[5, 6, 7, more])
    # the age bound is applied first and counts towards the excess
    t.lose(np.array([5, 6]), _tpl(2))
    gone = t.expire(T0 + 10 * S + 100 * S + 1)  # 5 and 6 (last T0 + 10 s) are older than retain
    np.testing.assert_array_equal(np.sort(gone), [5, 6])


def test_attach_continues_a_lost_landmark_and_refuses_a_live_one() -> None:
    t = _table()
    lm = t.start(np.array([1, 2]), T0)
    t.measured(lm, T0 + S, _tpl(2, 5.0))
    t.lose(np.array([1]), _tpl(1, 9.0))
    assert (t.templates(lm[:1]) == 9.0).all() and (t.templates(lm[1:]) == 5.0).all()  # the look when lost
    with pytest.raises(ValueError, match='live landmark'):
        t.attach(np.array([3]), lm[1:])  # track 2 still feeds it
    t.attach(np.array([3]), lm[:1])
    assert t.of_tracks(np.array([3]))[0] == lm[0] and t.counts(T0 + 2 * S) == (2, 0, 0)
    with pytest.raises(ValueError, match='live landmark'):
        t.attach(np.array([4]), lm[:1])  # now track 3 feeds it
    # the continuation ages from its new measurements; its first stamp is the landmark's birth
    t.measured(lm[:1], T0 + 5 * S, _tpl(1))
    t.lose(np.array([3]), _tpl(1))
    assert lm[0] in t.stale(T0 + 6 * S) and t.first_ns(lm[:1])[0] == T0


def test_unknown_ids_are_key_errors() -> None:
    t = _table()
    for call in (lambda: t.first_ns(np.array([3])), lambda: t.templates(np.array([3])),
                 lambda: t.on_probation(np.array([3]), 3)):
        with pytest.raises(KeyError, match='unknown landmark ids'):  # empty table
            call()
    lm = t.start(np.array([5]), T0)
    with pytest.raises(KeyError, match=r'unknown landmark ids \[3\]'):
        t.measured(np.array([lm[0], 3]), T0, _tpl(2))
    with pytest.raises(KeyError, match='unknown landmark ids'):
        t.attach(np.array([6]), np.array([lm[0] + 1]))
    with pytest.raises(KeyError):
        t.of_tracks(np.array([6]))  # no track 6
    with pytest.raises(KeyError):
        t.lose(np.array([6]), _tpl(1))


@pytest.mark.parametrize(('kwargs', 'message'), [
    ({'publish_lost_s': -1.0}, 'publish_lost_s must be >= 0'),
    ({'retain_s': float('nan')}, 'retain_s must be >= 0'),
    ({'publish_lost_s': 2.0, 'retain_s': 1.0}, r'retain_s \(1.0\) must be >= publish_lost_s \(2.0\)'),
    ({'max_landmarks': 0}, 'max_landmarks must be an integer >= 1'),
    ({'max_landmarks': 2.5}, 'max_landmarks must be an integer >= 1'),
    ({'mass_loss_fraction': 0.0}, r'mass_loss_fraction must be in \(0, 1\]'),
])
def test_params_are_validated(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        LandmarkParams(**kwargs)


def test_the_defaults_are_the_tables() -> None:
    p = LandmarkParams()
    assert p.publish_lost_s == BY_NAME['landmarks.publish_lost'].default
    assert p.retain_s == BY_NAME['landmarks.retain'].default
    assert p.max_landmarks == BY_NAME['landmarks.max_landmarks'].default


def test_counts_as_diagnostic_values() -> None:
    c = LandmarkCounts(live=3, stale=2, dormant=1, born=4, reassociated=1, redetected=2, evicted=5, rejected=1,
                       lost={'fb': 2, 'stereo': 3}, rescued=7, median_age_s=1.234)
    assert c.lost_total == 5
    assert c.as_values() == {'landmarks_live': 3, 'landmarks_stale': 2, 'landmarks_dormant': 1, 'landmarks_born': 4,
                             'landmarks_reassociated': 1, 'landmarks_redetected': 2, 'landmarks_withdrawn': 0, 'landmarks_evicted': 5,
                             'landmarks_rejected': 1, 'tracks_lost': 5, 'tracks_rescued': 7, 'lost_fb': 2, 'lost_stereo': 3,
                             'landmark_median_age_s': '1.23'}

"""LandmarkTable's later looks: taken every looks_every frames, oldest replaced, birth template first."""
import numpy as np
import pytest

from wavy_triangulation.estimation.landmark_table import LandmarkParams, LandmarkTable


def test_looks_are_taken_on_schedule_and_cycle():
    t = LandmarkTable(2, 5, LandmarkParams(looks=3, looks_every=2))
    lm = t.start(np.array([7]), 0)
    birth = np.full((1, 2, 5, 5), 1.0, np.float32)
    taken = []
    for k in range(1, 9):
        t.measured(lm, k, birth)
        due = t.looks_due(lm)
        if due.any():
            t.add_looks(lm[due], np.full((1, 2, 5, 5), float(10 + k), np.float32))
            taken.append(k)
    assert taken == [2, 4, 6, 8]
    looks = t.appearance(lm)
    assert looks.shape == (1, 2, 3, 5, 5)
    assert looks[0, 0, 0, 0, 0] == 1.0                     # the birth template first
    assert sorted(looks[0, 0, 1:, 0, 0].tolist()) == [16.0, 18.0]  # the two latest; 12 and 14 replaced


def test_one_look_is_the_birth_template_only():
    t = LandmarkTable(1, 5, LandmarkParams(looks=1))
    lm = t.start(np.array([1]), 0)
    t.measured(lm, 1, np.ones((1, 1, 5, 5), np.float32))
    assert not t.looks_due(lm).any()
    assert t.appearance(lm).shape == (1, 1, 1, 5, 5)


@pytest.mark.parametrize('kw', [{'looks': 0}, {'looks_every': 0}])
def test_parameters_are_validated(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        LandmarkParams(**kw)

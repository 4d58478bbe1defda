"""The true distortion sigma per frame and view (``distortion_sigma_px`` of the sidecar): its definition,
its reader, and on a tiny render with a wave-height ramp, that it grows as the ramp."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.errors import InputError
from wavy_triangulation.report.truth_file import load_truth
from wavy_triangulation.sim.distortion_sigma import (distortion_sigma, points_per_side, rms_distortion,
                                                     scenario_frame_sigma, sigma_points)
from wavy_triangulation.sim.renderer import RenderSettings
from wavy_triangulation.sim.scenario import load_scenario, scenario_from_spec
from wavy_triangulation.sim.simulate import simulate
from wavy_triangulation.sim.wave_ramp import RampedSurface

TINY = Path(__file__).with_name('tiny_scenario.yaml')
FACTOR = 4.0


def tiny_ramped() -> dict:
    """The tiny lab-ripple scene, its ripples a quarter as high (sigma ~1 px: the distortion is about linear in
    the slopes up to 4x that), with their elevation ramped 1 -> 4 over its 3 frames (0 .. 2/30 s)."""
    spec = dict(load_scenario(TINY).spec)
    ripples = [[a / FACTOR, length, direction, phase] for a, length, direction, phase in spec['waves']['ripples']]
    return {**spec, 'waves': {**spec['waves'], 'ripples': ripples,
                              'ramp': {'start_s': 0.0, 'duration_s': 2 / 30, 'factor': FACTOR}}}


@pytest.fixture(scope='module')
def ramped_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('sigma') / 'ramped'
    simulate(scenario_from_spec(tiny_ramped()), out, settings=RenderSettings(supersample=1), show_progress=False)
    return out


def test_the_sigma_is_the_rms_distortion_over_the_points_seen() -> None:
    flat = np.zeros((2, 4, 2))
    distorted = np.array([[[1.0, 2.0], [-1.0, 0.0], [3.0, np.nan], [100.0, 100.0]]] * 2)
    seen = np.array([[True, True, True, False], [False, False, False, False]])
    got = rms_distortion(flat, distorted, seen)
    np.testing.assert_allclose(got[0], [np.sqrt((1 + 1 + 9) / 3), np.sqrt(4 / 2)])  # NaN and unseen left out
    assert np.isnan(got[1]).all()  # no point seen: NaN
    assert points_per_side(4) == 8 and points_per_side(1) == 16 and len(sigma_points(load_scenario(TINY), 0)) == 256


def test_the_sidecar_sigma_grows_with_the_ramp(ramped_bag: Path) -> None:
    sigma = distortion_sigma(ramped_bag)  # the bag directory, or its ground_truth.json
    assert sigma.shape == (3, 2, 2) and np.isfinite(sigma).all() and (sigma > 0.5).all()
    growth = sigma[2] / sigma[0]  # a = 1 -> 4; the ripples' travel over the 67 ms alone changes it by ~15 %
    assert np.all((0.75 * FACTOR < growth) & (growth < 1.25 * FACTOR)), growth
    sc = scenario_from_spec(tiny_ramped())
    np.testing.assert_allclose(sigma[1], scenario_frame_sigma(sc, 1), rtol=1e-9)  # the sidecar's = recomputed
    # against the same frames unramped: the ratio is a(t) (1, 2.5, 4)
    still = dataclasses.replace(sc, surface=sc.surface.surface)
    ratio = sigma / np.stack([scenario_frame_sigma(still, f) for f in range(3)])
    np.testing.assert_allclose(ratio, np.array([1.0, 2.5, 4.0])[:, None, None] * np.ones((3, 2, 2)), rtol=0.05)


def test_the_sidecar_with_a_ramp_is_a_valid_truth_that_rebuilds_the_ramp(ramped_bag: Path) -> None:
    truth = load_truth(ramped_bag / 'ground_truth.json')
    assert isinstance(truth.scenario.surface, RampedSurface) and truth.scenario.surface.ramp.factor == FACTOR
    raw = json.loads((ramped_bag / 'ground_truth.json').read_text())
    np.testing.assert_array_equal(distortion_sigma(raw), distortion_sigma(truth.path))


def test_the_reader_refuses_a_sidecar_without_or_with_a_malformed_sigma() -> None:
    with pytest.raises(InputError, match="no 'distortion_sigma_px'"):
        distortion_sigma({'frames': 1, 'views': ['left', 'right']})
    with pytest.raises(InputError, match=r'frames x views x 2 numbers \(2 x 2 x 2\), got shape \(1, 2, 2\)'):
        distortion_sigma({'frames': 2, 'views': ['left', 'right'], 'distortion_sigma_px': [[[1, 2], [3, 4]]]})
    with pytest.raises(InputError, match='frames x views x 2 numbers'):
        distortion_sigma({'frames': 1, 'views': ['left'], 'distortion_sigma_px': [[[1, 2]], [[3]]]})
    got = distortion_sigma({'frames': 1, 'views': ['left'], 'distortion_sigma_px': [[[None, 2.0]]]})
    assert np.isnan(got[0, 0, 0]) and got[0, 0, 1] == 2.0

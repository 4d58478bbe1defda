"""The wave-height ramp: a(t) against its closed form, the ramped surface a(t) x eta, the YAML's validation,
and the bundled growing_sea scene (its ramp, and water over the ports for the whole ramped sequence)."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.errors import InputError
from wavy_triangulation.sim.scenario import load_scenario, scenario_from_spec
from wavy_triangulation.sim.wave_ramp import HeightRamp, RampedSurface, ramp_from_spec
from wavy_triangulation.sim.wave_surface import WaveParameters, WaveSurface

SMALL = dict(domain=1.0, grid=64)
SPEC = {'name': 'ramped', 'frames': 3, 'rig': {'size': [160, 120], 'focal_px': 140.0},
        'waves': {'mode': 'spectral', 'peak_to_peak': 0.01, 'grid': 64, 'domain': 1.0, 'seed': 4},
        'targets': [{'center': [0.0, 0.0, 1.2], 'size': [1.2, 1.0]}]}


def closed_form(t: np.ndarray, start: float, duration: float, factor: float) -> np.ndarray:
    """1 before ``start``, ``1 + (factor - 1)(t - start) / duration`` on the ramp, ``factor`` after."""
    return np.select([t <= start, t >= start + duration], [1.0, factor], 1.0 + (factor - 1.0) * (t - start) / duration)


@pytest.mark.parametrize('start, duration, factor', [(0.0, 20.0, 4.0), (2.5, 1.5, 0.5), (1.0, 3.0, 1.0)])
def test_the_ramp_factor_is_its_closed_form(start: float, duration: float, factor: float) -> None:
    ramp = HeightRamp(start_s=start, duration_s=duration, factor=factor)
    t = np.concatenate([np.linspace(-1.0, start + duration + 2.0, 97), [start, start + duration]])
    np.testing.assert_allclose(ramp(t), closed_form(t, start, duration, factor), rtol=0, atol=1e-12)
    assert ramp(start) == 1.0 and ramp(start + duration) == pytest.approx(factor, abs=1e-12)
    assert ramp(start + 0.5 * duration) == pytest.approx(0.5 * (1.0 + factor), abs=1e-12)
    assert isinstance(ramp(start + 1.0), float)


@pytest.mark.parametrize('base', [WaveSurface.from_parameters(WaveParameters(seed=5, **SMALL)),
                                  WaveSurface.lab([(1.5e-3, 0.09, 0.3, 0.0), (1e-3, 0.05, -1.0, 1.0)])],
                         ids=['spectral', 'lab'])
def test_the_ramped_surface_is_the_factor_times_the_surface(base: WaveSurface) -> None:
    ramp = HeightRamp(start_s=0.2, duration_s=1.0, factor=3.0)
    surf = RampedSurface(base, ramp)
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-2.0, 2.0, (2, 50))
    for t in (0.0, 0.2, 0.45, 0.7, 1.2, 5.0):
        a = ramp(t)
        np.testing.assert_allclose(surf.height(x, y, t), a * base.height(x, y, t), rtol=1e-13, atol=0)
        for got, want in zip(surf.slopes(x, y, t), base.slopes(x, y, t)):
            np.testing.assert_allclose(got, a * want, rtol=1e-13, atol=0)
        for got, want in zip(surf.height_and_slopes(x, y, t), base.height_and_slopes(x, y, t)):
            np.testing.assert_allclose(got, a * want, rtol=1e-13, atol=0)
        np.testing.assert_allclose(surf.height_grid(t), a * base.height_grid(t), rtol=1e-13, atol=0)
        st, st0 = surf.statistics(t), base.statistics(t)
        assert st.peak_to_peak == pytest.approx(a * st0.peak_to_peak) and st.rms_slope_x == pytest.approx(
            a * st0.rms_slope_x)
    assert surf.parameters is base.parameters


def test_a_scenario_without_a_ramp_keeps_its_very_surface_and_one_with_a_ramp_wraps_it() -> None:
    plain = scenario_from_spec(SPEC)
    assert type(plain.surface) is WaveSurface  # the unramped path is untouched: no wrapper, same numbers
    ramped = scenario_from_spec({**SPEC, 'waves': {**SPEC['waves'], 'ramp': {'duration_s': 2.0, 'factor': 4.0}}})
    assert isinstance(ramped.surface, RampedSurface) and ramped.surface.ramp == HeightRamp(0.0, 2.0, 4.0)
    x, y = np.linspace(0.0, 0.3, 7), np.linspace(0.1, 0.2, 7)
    np.testing.assert_array_equal(ramped.surface.height(x, y, 0.0), plain.surface.height(x, y, 0.0))
    np.testing.assert_allclose(ramped.surface.height(x, y, 1.0), 2.5 * plain.surface.height(x, y, 1.0), rtol=1e-13)
    lab = {'mode': 'lab', 'ripples': [[0.001, 0.08, 0.0, 0.0]], 'ramp': {'start_s': 1.0, 'duration_s': 1.0,
                                                                           'factor': 2.0}}
    assert isinstance(scenario_from_spec({**SPEC, 'waves': lab}).surface, RampedSurface)


@pytest.mark.parametrize('ramp, message', [
    ([0.0, 20.0, 4.0], r'waves\.ramp must be a mapping'),
    ({'duration_s': 20.0, 'factor': 4.0, 'speed': 1}, r"waves\.ramp has unknown keys \['speed'\]"),
    ({'factor': 4.0}, r'waves\.ramp lacks duration_s'),
    ({'duration_s': 20.0}, r'waves\.ramp lacks factor'),
    ({'duration_s': 0.0, 'factor': 4.0}, r'waves\.ramp\.duration_s must be a finite number > 0, got 0\.0'),
    ({'duration_s': 20.0, 'factor': -1.0}, r'waves\.ramp\.factor must be a finite number > 0, got -1\.0'),
    ({'duration_s': 20.0, 'factor': float('inf')}, r'waves\.ramp\.factor must be a finite number'),
    ({'duration_s': 20.0, 'factor': True}, r'waves\.ramp\.factor must be a finite number > 0, got True'),
    ({'duration_s': 20.0, 'factor': '4'}, r"waves\.ramp\.factor must be a finite number > 0, got '4'"),
    ({'start_s': -1.0, 'duration_s': 20.0, 'factor': 4.0}, r'waves\.ramp\.start_s must be a finite number >= 0'),
])
def test_bad_ramps_are_refused_with_one_message_naming_the_field(ramp: object, message: str) -> None:
    with pytest.raises(InputError, match=message):
        ramp_from_spec(ramp)
    with pytest.raises(InputError, match=r'^scenario ' + message):
        scenario_from_spec({**SPEC, 'waves': {**SPEC['waves'], 'ramp': ramp}})


def test_a_ramp_on_flat_water_is_refused() -> None:
    with pytest.raises(InputError, match=r'waves\.ramp needs waves to ramp: mode flat'):
        scenario_from_spec({**SPEC, 'waves': {'mode': 'flat', 'ramp': {'duration_s': 1.0, 'factor': 2.0}}})


def test_growing_sea_ramps_the_paper_waves_and_keeps_the_ports_under_water() -> None:
    sc, paper = load_scenario('growing_sea'), load_scenario('paper')
    assert sc.frames == 600 and sc.fps == 30 and isinstance(sc.surface, RampedSurface)
    assert sc.surface.ramp == HeightRamp(start_s=0.0, duration_s=20.0, factor=4.0)
    assert sc.spec['rig'] == paper.spec['rig'] and sc.spec['targets'] == paper.spec['targets']
    port_top = max(sum(c.housing.distances) for c in sc.cameras)  # above the lens centre
    frames = [0, 150, 300, 450, 540, 570, 585, 599]  # the troughs deepen with the ramp: the end matters most
    lowest = min(sc.surface.height_grid(sc.frame_time(f)).min() for f in frames)
    assert sc.mean_level + lowest > port_top + 0.05  # more than 5 cm of water over the ports

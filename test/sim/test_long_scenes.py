"""The long, strong-distortion scenes and what renders them: scaling, worker processes, noise textures.

Each against an independent truth: the pinhole-plus-port projection scales exactly with the
image (so a scaled scene's pixels are the original's times the factor), a bag rendered in two
processes holds the same bytes as one rendered in this one, and the scenes' distortion is
measured from their exact true pixels."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.bag import read_messages
from wavy_triangulation.errors import InputError, ParameterError
from wavy_triangulation.sim.distortion_statistics import measure
from wavy_triangulation.sim.scenario import load_scenario, noise_texture, sample_points, scaled
from wavy_triangulation.sim.simulate import simulate_bag

TINY = Path(__file__).with_name('tiny_scenario.yaml')


@pytest.mark.parametrize('factor', [0.5, 0.25, 2.0])
def test_a_scaled_scene_projects_every_point_to_factor_times_its_pixel(factor: float) -> None:
    sc = load_scenario('paper')
    small = scaled(sc, factor)
    lens = small.cameras[0].lens
    assert (lens.width, lens.height) == (640 * factor, 480 * factor) and lens.K[0, 0] == 500 * factor
    assert small.spec['rig']['size'] == [int(640 * factor), int(480 * factor)] and small.frames == sc.frames
    pts = sample_points(sc, 4)
    for big_cam, small_cam in zip(sc.cameras, small.cameras):
        np.testing.assert_allclose(small_cam.project(pts).pixels, factor * big_cam.project(pts).pixels, atol=1e-6)
    again = scaled(dataclasses.replace(sc, frames=120), factor)
    assert again.frames == 120 and again.spec['frames'] == 120  # what a sidecar records rebuilds the same scene


@pytest.mark.parametrize('factor', [0.0, -0.5, float('nan'), 0.33, 0.02, True])
def test_a_scale_that_is_not_whole_pixels_or_positive_is_refused(factor: float) -> None:
    with pytest.raises(ParameterError, match='scale factor'):
        scaled(load_scenario('pool'), factor)


def _messages(bag: Path) -> list[tuple[str, int, bytes]]:
    out = []
    for i in read_messages(bag):
        data = getattr(i.message, 'data', None)  # the images' bytes; pressure, IMU: their stamps
        out.append((i.topic, i.log_time_ns, b'' if data is None else bytes(np.asarray(data, dtype=np.uint8))))
    return out


def test_frames_rendered_in_two_processes_give_the_same_bag(tmp_path: Path) -> None:
    sc = dataclasses.replace(load_scenario(TINY), frames=5)
    one, _ = simulate_bag(sc, tmp_path / 'one', show_progress=False, seed=3)
    two, _ = simulate_bag(sc, tmp_path / 'two', show_progress=False, seed=3, workers=2)
    assert one.complete and two.complete and one.frames == two.frames == 5
    assert _messages(one.path) == _messages(two.path)
    assert (one.path / 'ground_truth.json').read_text() == (two.path / 'ground_truth.json').read_text()


def test_workers_must_be_a_positive_integer(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match='workers'):
        simulate_bag(load_scenario(TINY), tmp_path / 'x', show_progress=False, workers=0)


def test_noise_textures_are_seeded_band_limited_and_distinct() -> None:
    a, b = noise_texture('noise 1'), noise_texture('noise 2')
    np.testing.assert_array_equal(a, noise_texture('noise 1'))
    assert a.shape == (512, 512) and a.dtype == np.float32 and 0.05 <= a.min() and a.max() <= 0.95
    assert abs(a.mean() - 0.5) < 0.02 and 0.17 < a.std() < 0.21
    assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 0.05  # another seed, another pattern
    power = np.abs(np.fft.fft2(a - a.mean())) ** 2
    f = np.hypot(*np.meshgrid(np.fft.fftfreq(512), np.fft.fftfreq(512), indexing='ij'))
    assert power[f > 0.2].sum() < 0.01 * power.sum()  # nothing finer than ~6 texels but the clipping's


@pytest.mark.parametrize('spec', ['noise', 'noise x', 'noise -1', 'noise 1 2'])
def test_a_bad_noise_texture_is_a_one_line_error(spec: str) -> None:
    with pytest.raises(InputError, match='noise SEED|noise seed'):
        noise_texture(spec, 'targets[0]')


@pytest.mark.parametrize('name, sigma_min, lag1', [('paper', 6.0, (0.45, 0.7)), ('rough', 12.0, (0.45, 0.7))])
def test_the_long_scenes_are_in_their_distortion_regime(name: str, sigma_min: float, lag1: tuple) -> None:
    """sigma per axis and view from the exact true pixels (the headers record 240 frames x 5x5 points;
    a shorter horizon here, so a 5 % margin)."""
    sc = load_scenario(name)
    assert sc.frames == 600
    st = measure(sc, frames=120, points_per_side=2)
    assert st.sigma_px.min() >= 0.95 * sigma_min, st.describe()
    assert lag1[0] <= st.lag1.min() and st.lag1.max() <= lag1[1], st.describe()


@pytest.mark.parametrize('name', ['paper', 'rough'])
def test_the_water_stays_above_the_ports_for_the_whole_sequence(name: str) -> None:
    sc = load_scenario(name)
    port_top = max(sum(c.housing.distances) for c in sc.cameras)  # above the lens centre
    lowest = min(sc.surface.height_grid(sc.frame_time(f)).min() for f in range(0, sc.frames, 15))
    assert sc.mean_level + lowest > port_top + 0.05  # more than 5 cm of water over the ports

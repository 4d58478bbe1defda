"""The parameter files shipped in config/: each loads through the settings, and the lab tank's
describes the lab_tank scenario's rig and replays its bag."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.cli import main
from wavy_triangulation.report.ground_truth import error_table, true_points
from wavy_triangulation.report.output_bag import read_output_bag
from wavy_triangulation.settings.settings import load_settings
from wavy_triangulation.sim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
CONFIGS = sorted((REPO / 'config').glob('*.yaml'))


def test_config_has_the_pool_and_the_lab_tank_files() -> None:
    assert {p.name for p in CONFIGS} >= {'pool_rig.yaml', 'lab_tank.yaml'}


@pytest.mark.parametrize('path', CONFIGS, ids=lambda p: p.name)
def test_every_config_file_loads_through_the_settings(path: Path) -> None:
    settings = load_settings(path)
    assert [c.name for c in settings.rig.cameras] == ['left', 'right']


def test_the_lab_tank_file_is_the_lab_tank_scenarios_rig() -> None:
    rig = load_settings(REPO / 'config' / 'lab_tank.yaml').rig
    sc = load_scenario('lab_tank')
    assert rig.water.surface_height == pytest.approx(sc.mean_level)
    for cam, true in zip(rig.cameras, sc.cameras):
        np.testing.assert_allclose(cam.position, true.t_rig_cam, atol=1e-12)
        assert tuple(cam.housing.distances) == tuple(true.housing.distances)
        assert tuple(cam.housing.indices) == tuple(true.housing.indices)
        sigma = np.sqrt(np.diag(cam.distortion.covariance))
        assert (sigma > 20.0).all() and (sigma < 30.0).all()  # the scene's ~25 px, not the default 3 px


def test_bags_lab_tank_replays_with_its_parameter_file(tmp_path: Path) -> None:
    """At sigma ~25 px LK keeps a track for a few frames only, but the landmarks stay published (stale)
    and are found again: from frame 10 on every frame publishes points (701 estimates, 35 per frame),
    their boxes hold the truth, and the frames that lose most established
    tracks at once say so."""
    out = tmp_path / 'lab_out'
    assert main(['replay', str(REPO / 'bags' / 'lab_tank'), '--params', str(REPO / 'config' / 'lab_tank.yaml'),
                 '--output', str(out), '--quiet']) == 0
    frames = read_output_bag(out)
    assert len(frames.clouds) == 20
    assert (frames.n_points[10:] >= 15).all() and frames.n_points.sum() >= 400, frames.n_points
    truth = true_points(frames, REPO / 'bags' / 'lab_tank' / 'ground_truth.json')
    table = error_table(frames, truth)
    assert table.inside.mean() >= 0.9, table.inside.mean()

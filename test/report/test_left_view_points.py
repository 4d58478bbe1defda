"""``left_view_points``: the scene point a left-view pixel saw, against the simulator's own truth
(the sample points' true distorted pixels recorded in the sidecar)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from wavy_triangulation.report.ground_truth import frame_index, left_view_points
from wavy_triangulation.report.truth_file import load_truth
from wavy_triangulation.sim.scenario import load_scenario
from wavy_triangulation.sim.simulate import simulate_bag

TINY = Path(__file__).resolve().parents[1] / 'sim' / 'tiny_scenario.yaml'


def test_the_true_distorted_pixels_see_their_sample_points(tmp_path: Path) -> None:
    bag, _ = simulate_bag(load_scenario(TINY), tmp_path / 'tiny', show_progress=False)
    truth = load_truth(bag.path / 'ground_truth.json')
    raw = json.loads((bag.path / 'ground_truth.json').read_text())
    points = np.array(raw['points'])                            # (F, P, 3)
    distorted = np.array(raw['distorted_pixels'], dtype=float)  # (F, V, P, 2)
    for f in range(truth.frames):
        stamp = int(truth.frame_stamp_ns(f))
        assert frame_index(truth, stamp) == f
        seen = left_view_points(truth, stamp, distorted[f, 0])
        ok = np.isfinite(distorted[f, 0]).all(axis=1)
        assert ok.mean() > 0.9
        np.testing.assert_allclose(seen[ok], points[f][ok], atol=1e-6)
    # the waves move the pixels: the flat pixel of a point sees another point at most instants
    flat = np.array(raw['flat_pixels'])[1, 0]
    moved = np.linalg.norm(left_view_points(truth, int(truth.frame_stamp_ns(1)), flat) - points[1], axis=1)
    assert np.nanmedian(moved) > 1e-3
    assert np.isnan(left_view_points(truth, stamp, np.array([[np.nan, 5.0]]))).all()

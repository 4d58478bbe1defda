"""VoxelGrid geometry and the estimate drawn from a cost volume (shared by Algorithms 1 and 2)."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation.distortion_model import uncertainty_threshold
from wavy_triangulation.estimation.track_estimate import EstimateStatus
from wavy_triangulation.estimation.voxel_grid import CostVolume, VoxelGrid, estimate_from_cost


def test_shape_centres_and_index_round_trip() -> None:
    grid = VoxelGrid(np.array([0.0, -0.1, 1.0]), np.array([0.1, 0.1, 1.25]), 0.05)
    assert grid.shape == (2, 4, 5) and grid.size == 40
    centres = grid.centers()
    assert centres.shape == (40, 3)
    np.testing.assert_allclose(centres[0], [0.025, -0.075, 1.025])
    np.testing.assert_allclose(centres[1], [0.025, -0.075, 1.075])  # C order: z fastest
    np.testing.assert_array_equal(grid.index_of(centres), np.arange(40))
    np.testing.assert_array_equal(grid.index_of(np.array([[0.2, 0.0, 1.1], [np.nan, 0.0, 1.1]])), [-1, -1])
    xs, ys, zs = grid.axes()
    assert len(xs) == 2 and len(ys) == 4 and len(zs) == 5


def test_uneven_extent_rounds_up_and_around_centres_the_box() -> None:
    grid = VoxelGrid(np.zeros(3), np.array([0.11, 0.1, 0.1]), 0.05)
    assert grid.shape == (3, 2, 2)
    assert np.all(grid.extent_upper >= grid.upper)
    box = VoxelGrid.around(np.array([0.0, 0.0, 1.5]), np.array([0.2, 0.2, 0.4]), 0.02)
    assert box.shape == (20, 20, 40)
    np.testing.assert_allclose(box.lower, [-0.2, -0.2, 1.1])


@pytest.mark.parametrize('kwargs, name', [
    ({'lower': [0.0, np.nan, 0.0], 'upper': [1.0, 1.0, 1.0], 'voxel': 0.1}, 'lower'),
    ({'lower': [0.0, 0.0], 'upper': [1.0, 1.0, 1.0], 'voxel': 0.1}, 'lower'),
    ({'lower': [0.0, 0.0, 0.0], 'upper': [1.0, np.inf, 1.0], 'voxel': 0.1}, 'upper'),
    ({'lower': [0.0, 0.0, 0.0], 'upper': [1.0, 0.0, 1.0], 'voxel': 0.1}, 'upper'),
    ({'lower': [0.0, 0.0, 0.0], 'upper': [1.0, 1.0, 1.0], 'voxel': 0.0}, 'voxel'),
    ({'lower': [0.0, 0.0, 0.0], 'upper': [1.0, 1.0, 1.0], 'voxel': float('nan')}, 'voxel'),
])
def test_invalid_grid_names_the_field(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=f'VoxelGrid.{name}'):
        VoxelGrid(np.asarray(kwargs['lower']), np.asarray(kwargs['upper']), kwargs['voxel'])


def test_around_rejects_bad_half_size() -> None:
    with pytest.raises(ValueError, match='half_size'):
        VoxelGrid.around(np.zeros(3), -0.1, 0.02)


def _quadratic_volume(grid: VoxelGrid, centre: np.ndarray, info: np.ndarray) -> CostVolume:
    d = grid.centers() - centre
    vol = CostVolume.empty(grid.size, 2)
    vol.values[:] = np.einsum('ni,ij,nj->n', d, info, d) + 3.0
    vol.view_frames[:] = 4
    vol.n_frames = 4
    return vol


def test_quadratic_volume_gives_its_minimum_covariance_and_box() -> None:
    grid = VoxelGrid(np.array([-0.2, -0.2, 0.8]), np.array([0.2, 0.2, 1.6]), 0.02)
    centre = np.array([0.0137, -0.0211, 1.2049])
    cov = np.array([[1e-4, 0.0, 2e-5], [0.0, 1.5e-4, 0.0], [2e-5, 0.0, 9e-4]])  # m^2
    est = estimate_from_cost(grid, _quadratic_volume(grid, centre, np.linalg.inv(cov)), tau=0.01)
    assert est.status == EstimateStatus.OK and est.n_frames == 4
    np.testing.assert_allclose(est.point, centre, atol=1e-6)
    np.testing.assert_allclose(est.covariance, cov, rtol=1e-4, atol=1e-9)
    half = np.sqrt(uncertainty_threshold(0.01) * np.diag(cov))
    assert np.all(est.box_min <= centre - half + 1e-9) and np.all(est.box_max >= centre + half - 1e-9)
    assert np.all(est.box_min >= centre - half - grid.voxel) and np.all(est.box_max <= centre + half + grid.voxel)
    assert est.cost == pytest.approx(3.0, abs=0.2)


def test_flags_no_frames_too_few_views_not_visible_and_outside_grid() -> None:
    grid = VoxelGrid(np.zeros(3), np.full(3, 0.2), 0.02)
    empty = CostVolume.empty(grid.size, 2)
    assert estimate_from_cost(grid, empty).status == EstimateStatus.NO_FRAMES
    one = CostVolume.empty(grid.size, 2)
    one.view_frames[0] = 3
    one.nan_input = True
    est = estimate_from_cost(grid, one)
    assert est.status == EstimateStatus.TOO_FEW_VIEWS | EstimateStatus.NAN_INPUT
    assert np.all(np.isnan(est.point)) and not est.usable
    blind = _quadratic_volume(grid, np.full(3, 0.1), np.eye(3) * 1e4)
    blind.values[:] = np.inf
    assert estimate_from_cost(grid, blind).status == EstimateStatus.NOT_VISIBLE
    edge = estimate_from_cost(grid, _quadratic_volume(grid, np.array([0.1, 0.1, 0.25]), np.eye(3) * 1e4))
    assert edge.status & EstimateStatus.OUTSIDE_GRID and not edge.usable
    assert np.all(np.isfinite(edge.point))  # kept for re-gridding, but flagged


def test_estimate_from_cost_validates_tau_and_volume() -> None:
    grid = VoxelGrid(np.zeros(3), np.full(3, 0.2), 0.02)
    vol = _quadratic_volume(grid, np.full(3, 0.1), np.eye(3) * 1e4)
    with pytest.raises(ValueError, match='tau'):
        estimate_from_cost(grid, vol, tau=1.5)
    vol.values = vol.values[:-1]
    with pytest.raises(ValueError, match='volume.values'):
        estimate_from_cost(grid, vol)

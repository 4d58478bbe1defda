"""The continuous estimator and Algorithm 2 on the same data: same point, same box within one voxel."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation import ContinuousConfig, DistortionModel, estimate_tracks
from wavy_triangulation.estimation.image_plane_lut import ImagePlaneLUT
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points
from wavy_triangulation.estimation.voxel_grid import VoxelGrid
from wavy_triangulation.estimation.voxel_likelihood import VoxelLikelihood

CAMS = pool_rig()
GAUSS = [DistortionModel.isotropic(4.0)] * 2


@pytest.mark.parametrize('n_frames', [4, 16])
def test_continuous_box_matches_algorithm2_within_one_voxel(n_frames: int) -> None:
    rng = np.random.default_rng(10 + n_frames)
    pts = random_points(rng, CAMS, 4, heights=(1.0, 1.6))
    tracks = make_tracks(rng, CAMS, pts, n_frames, GAUSS)
    cont = estimate_tracks(CAMS, GAUSS, tracks.pixels, ContinuousConfig(correct_correlation=False, box='profile'))
    voxel = 0.0015  # small voxels: the grid's own resolution must not dominate
    for k, est in enumerate(cont):
        half = 0.6 * (est.box_max - est.box_min) + 2 * voxel
        grid = VoxelGrid.around(est.point, half, voxel)
        alg2 = ImagePlaneLUT(CAMS, grid).estimate(tracks.pixels[k], GAUSS, tau=0.01)
        assert alg2.usable, alg2.status
        assert np.abs(alg2.point - est.point).max() < voxel
        assert np.abs(alg2.box_min - est.box_min).max() <= voxel
        assert np.abs(alg2.box_max - est.box_max).max() <= voxel


def test_all_three_estimators_agree() -> None:
    rng = np.random.default_rng(3)
    pts = random_points(rng, CAMS, 2, heights=(1.0, 1.4))
    tracks = make_tracks(rng, CAMS, pts, 4, GAUSS)
    cont = estimate_tracks(CAMS, GAUSS, tracks.pixels, ContinuousConfig(correct_correlation=False, box='profile'))
    voxel = 0.005
    for k, est in enumerate(cont):
        grid = VoxelGrid.around(est.point, 0.6 * (est.box_max - est.box_min) + 2 * voxel, voxel)
        a2 = ImagePlaneLUT(CAMS, grid).estimate(tracks.pixels[k], GAUSS)
        a1 = VoxelLikelihood(CAMS, grid, extent_sigmas=8.0, sample_step_px=1.0).estimate(tracks.pixels[k], GAUSS)
        for other in (a1, a2):
            assert other.usable
            assert np.abs(other.point - est.point).max() < voxel
            assert np.abs(other.box_min - est.box_min).max() <= 1.5 * voxel
            assert np.abs(other.box_max - est.box_max).max() <= 1.5 * voxel

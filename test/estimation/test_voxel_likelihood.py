"""Algorithm 1 (3D likelihood from back-projected image PDFs, Alterman eq. 15-24) against truth and Algorithm 2."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation.distortion_model import DistortionModel, uncertainty_threshold
from wavy_triangulation.estimation.image_plane_lut import ImagePlaneLUT
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points
from wavy_triangulation.estimation.track_estimate import EstimateStatus
from wavy_triangulation.estimation.voxel_grid import VoxelGrid
from wavy_triangulation.estimation.voxel_likelihood import VoxelLikelihood

CAMS = pool_rig()
HALF = np.array([0.2, 0.2, 0.4])
GAUSS4 = [DistortionModel.isotropic(4.0)] * 2


def _grid(rng: np.random.Generator, point: np.ndarray, voxel: float = 0.02, half: np.ndarray = HALF) -> VoxelGrid:
    return VoxelGrid.around(point + rng.uniform(-voxel, voxel, 3), half, voxel)


def test_sampled_view_likelihood_is_the_image_pdf_at_the_voxel_centres() -> None:
    rng = np.random.default_rng(20)
    point = random_points(rng, CAMS, 1, heights=(1.2, 1.6))[0]
    grid = _grid(rng, point)
    alg1 = VoxelLikelihood(CAMS, grid)
    pixel = CAMS[0].project(point).pixels + np.array([3.0, -2.0])
    logl, clipped = alg1._view_log_likelihood(0, pixel, GAUSS4[0])
    exact = -0.5 * GAUSS4[0].cost(CAMS[0].project(grid.centers()).pixels - pixel)
    inside = ~clipped
    assert inside.sum() > 100 and np.all(exact[clipped] < -0.5 * 3.0 ** 2)  # clipped: beyond ~3-4 sigma
    np.testing.assert_allclose(logl[inside], exact[inside], atol=0.03)  # linear interpolation between LOSs
    _, logp = alg1.samples(GAUSS4[0])
    assert np.all(logl >= logp.min() - 1.0)  # unreached: the outermost ring (just beyond it: extrapolated)
    assert np.mean(logl == logp.min()) > 0.5


def test_zero_distortion_returns_the_truth_voxel_and_sub_voxel_point() -> None:
    rng = np.random.default_rng(21)
    models = [DistortionModel.isotropic(5.0)] * 2
    for point in random_points(rng, CAMS, 3, heights=(1.0, 1.6)):
        grid = _grid(rng, point, voxel=0.01, half=np.array([0.1, 0.1, 0.25]))
        flat = np.stack([cam.project(point).pixels for cam in CAMS])[None]
        est = VoxelLikelihood(CAMS, grid).estimate(np.repeat(flat, 4, axis=0), models)
        assert est.status == EstimateStatus.OK
        assert grid.index_of(est.point) == grid.index_of(point)
        assert np.linalg.norm(est.point - point) < 0.25 * grid.voxel
        assert est.box_contains(point)


def test_agrees_with_algorithm_2_on_gaussian_tracks() -> None:
    rng = np.random.default_rng(22)
    thr = uncertainty_threshold(0.01)
    for point in random_points(rng, CAMS, 3, heights=(0.9, 1.8)):
        grid = _grid(rng, point)
        lut = ImagePlaneLUT(CAMS, grid)
        px = make_tracks(rng, CAMS, point[None], 5, GAUSS4).pixels[0]
        s2 = lut.accumulate_frames(None, px, GAUSS4)
        # default sampling (4 sigma, 0.5 px): the same likelihood where it was sampled, the same ML voxel
        s1 = VoxelLikelihood(CAMS, grid).accumulate_frames(None, px, GAUSS4)
        ml1, ml2 = (np.array(np.unravel_index(np.argmin(s.values), grid.shape)) for s in (s1, s2))
        assert np.max(np.abs(ml1 - ml2)) <= 1
        near = (s2.values - s2.values.min() < thr) & ~s1.clipped
        assert near.any()
        np.testing.assert_allclose(s1.values[near], s2.values[near], atol=0.02 * 2 * 2 * len(px))
        # sampled wide enough for the sub-voxel fit: the same point and box, to within a voxel
        e1 = VoxelLikelihood(CAMS, grid, extent_sigmas=8.0, sample_step_px=1.0).estimate(px, GAUSS4)
        e2 = lut.estimate_from(s2)
        assert e1.usable and e2.usable
        assert np.max(np.abs(e1.point - e2.point)) < grid.voxel
        assert np.max(np.abs(e1.box_min - e2.box_min)) < grid.voxel
        assert np.max(np.abs(e1.box_max - e2.box_max)) < grid.voxel


def test_mixture_and_other_splats_find_the_same_ml_voxel() -> None:
    rng = np.random.default_rng(23)
    point = random_points(rng, CAMS, 1, heights=(1.3, 1.7))[0]
    grid = _grid(rng, point)
    mixture = [DistortionModel.isotropic(4.0, kind='mixture')] * 2
    px = make_tracks(rng, CAMS, point[None], 3, GAUSS4).pixels[0]
    px[1, 0] += np.array([60.0, -40.0])  # one gross outlier
    ref = ImagePlaneLUT(CAMS, grid).estimate(px, mixture)
    for splat in ('linear', 'nearest'):
        est = VoxelLikelihood(CAMS, grid, splat=splat).estimate(px, mixture)
        assert est.usable, splat
        assert np.max(np.abs(est.point - ref.point)) < 2.0 * grid.voxel, splat
    # 'max' dilates each view's PDF by the voxel footprint: a plateau along the depth
    dilated = VoxelLikelihood(CAMS, grid, splat='max').estimate(px, mixture)
    assert dilated.usable and np.max(np.abs(dilated.point - ref.point)[:2]) < 2.0 * grid.voxel
    assert dilated.box_contains(ref.point)


def test_degenerate_inputs_are_flagged_not_crashes() -> None:
    rng = np.random.default_rng(24)
    point = random_points(rng, CAMS, 1)[0]
    grid = _grid(rng, point)
    alg1 = VoxelLikelihood(CAMS, grid, sample_step_px=1.0)
    px = make_tracks(rng, CAMS, point[None], 3, GAUSS4).pixels[0]
    mono = VoxelLikelihood(CAMS[:1], grid).estimate(px[:, :1], GAUSS4[:1])
    assert mono.status == EstimateStatus.TOO_FEW_VIEWS and np.all(np.isnan(mono.point))
    holes = px.copy()
    holes[1, 1] = np.nan
    est = alg1.estimate(holes, GAUSS4)
    assert est.status == EstimateStatus.NAN_INPUT and est.usable and est.n_frames == 2
    assert alg1.estimate(np.zeros((0, 2, 2)), GAUSS4).status == EstimateStatus.NO_FRAMES
    away = VoxelLikelihood(CAMS, VoxelGrid.around(point + np.array([0.0, 0.0, 0.6]), HALF, 0.02),
                           sample_step_px=1.0)
    far = away.estimate(px, GAUSS4)
    assert far.status & EstimateStatus.OUTSIDE_GRID and not far.usable


@pytest.mark.parametrize('kwargs, name', [
    ({'sample_step_px': 0.0}, 'sample_step_px'),
    ({'sample_step_px': 1e-3}, 'sample_step_px'),  # too many samples
    ({'extent_sigmas': float('nan')}, 'extent_sigmas'),
    ({'tail_step_px': -1.0}, 'tail_step_px'),
    ({'tail_extent_sigmas': 0.0}, 'tail_extent_sigmas'),
    ({'march_step': 0.03}, 'march_step'),
    ({'splat': 'mean'}, 'splat'),
    ({'chunk_points': 10}, 'chunk_points'),
])
def test_invalid_parameters_name_themselves(kwargs: dict, name: str) -> None:
    grid = VoxelGrid.around(np.array([0.0, 0.0, 1.5]), HALF, 0.04)
    with pytest.raises(ValueError, match=name):
        alg1 = VoxelLikelihood(CAMS, grid, **kwargs)
        alg1.estimate(np.full((1, 2, 2), 300.0), GAUSS4)


def test_invalid_inputs_name_themselves() -> None:
    grid = VoxelGrid.around(np.array([0.0, 0.0, 1.5]), HALF, 0.04)
    with pytest.raises(ValueError, match='cameras'):
        VoxelLikelihood([], grid)
    alg1 = VoxelLikelihood(CAMS, grid)
    with pytest.raises(ValueError, match='pixels'):
        alg1.estimate(np.zeros((2, 2)), GAUSS4)
    with pytest.raises(ValueError, match='models'):
        alg1.estimate(np.zeros((1, 2, 2)), GAUSS4 * 2)
    with pytest.raises(ValueError, match='tau'):
        alg1.estimate(np.full((1, 2, 2), 300.0), GAUSS4, tau=1.0)

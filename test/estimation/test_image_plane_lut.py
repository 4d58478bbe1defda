"""Algorithm 2 (image-plane LUT, Alterman eq. 25-33) against known truth."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation.distortion_model import DistortionModel
from wavy_triangulation.estimation.image_plane_lut import ImagePlaneLUT
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points
from wavy_triangulation.estimation.track_estimate import EstimateStatus
from wavy_triangulation.estimation.voxel_grid import VoxelGrid

CAMS = pool_rig()
HALF = np.array([0.2, 0.2, 0.4])  # a 0.4 x 0.4 x 0.8 m box around the truth
GAUSS4 = [DistortionModel.isotropic(4.0)] * 2


def _lut_around(rng: np.random.Generator, point: np.ndarray, voxel: float = 0.02,
                jitter: float = 0.03) -> ImagePlaneLUT:
    return ImagePlaneLUT(CAMS, VoxelGrid.around(point + rng.uniform(-jitter, jitter, 3), HALF, voxel))


def test_zero_distortion_returns_the_truth_voxel_and_sub_voxel_point() -> None:
    rng = np.random.default_rng(10)
    for point in random_points(rng, CAMS, 5, heights=(0.9, 1.9)):
        lut = _lut_around(rng, point)
        flat = np.stack([cam.project(point).pixels for cam in CAMS])[None]  # (1, V, 2)
        est = lut.estimate(np.repeat(flat, 3, axis=0), GAUSS4)
        assert est.status == EstimateStatus.OK and est.n_frames == 3
        assert lut.grid.index_of(est.point) == lut.grid.index_of(point)
        assert np.linalg.norm(est.point - point) < 0.25 * lut.grid.voxel
        assert est.box_contains(point)


def test_cost_volume_is_eq_32_and_incremental_equals_batch() -> None:
    rng = np.random.default_rng(11)
    point = random_points(rng, CAMS, 1)[0]
    lut = _lut_around(rng, point)
    px = make_tracks(rng, CAMS, point[None], 5, GAUSS4).pixels[0]
    batch = lut.cost_volume(px, GAUSS4)
    vol = None
    for frame in px:  # one pass over the LUT per new stereo frame
        vol = lut.accumulate(vol, frame, GAUSS4)
    np.testing.assert_allclose(vol.values, batch)
    assert vol.n_frames == 5 and list(vol.view_frames) == [5, 5]
    probe = rng.choice(lut.grid.size, 50, replace=False)
    centres = lut.grid.centers()[probe]
    direct = sum(GAUSS4[v].cost(CAMS[v].project(centres).pixels[None] - px[:, v, None]).sum(axis=0)
                 for v in range(2))
    np.testing.assert_allclose(batch[probe], direct, rtol=1e-9)
    est = lut.estimate_from(vol)
    assert est.usable and est.cost <= batch.min() + 1e-9


def test_error_falls_like_inverse_sqrt_frames_and_box_covers_truth() -> None:
    rng = np.random.default_rng(12)
    errors = {2: [], 16: []}
    covered = []
    for point in random_points(rng, CAMS, 40, heights=(0.9, 1.8)):
        lut = _lut_around(rng, point, jitter=0.05)
        px = make_tracks(rng, CAMS, point[None], 16, GAUSS4).pixels[0]
        for n, err in errors.items():  # depth error grows like z^2 (eq. 37): normalise it out of the average
            err.append(np.linalg.norm(lut.estimate(px[:n], GAUSS4).point - point) / point[2] ** 2)
        est = lut.estimate(px[:8], GAUSS4)
        assert est.usable
        covered.append(est.box_contains(point))
    ratio = np.mean(errors[2]) / np.mean(errors[16])
    assert 2.0 < ratio < 4.0, ratio  # sqrt(16 / 2) = 2.83
    assert np.mean(covered) >= 0.85


def test_mixture_survives_gross_outliers_where_the_gaussian_breaks() -> None:
    rng = np.random.default_rng(13)
    gauss = [DistortionModel.isotropic(5.0)] * 2
    mixture = [DistortionModel.isotropic(5.0, kind='mixture')] * 2
    err_g, err_m = [], []
    for point in random_points(rng, CAMS, 30, heights=(1.4, 2.0)):
        lut = _lut_around(rng, point)
        px = make_tracks(rng, CAMS, point[None], 16, gauss, outlier_fraction=0.05).pixels[0]
        err_g.append(np.linalg.norm(lut.estimate(px, gauss).point - point))
        err_m.append(np.linalg.norm(lut.estimate(px, mixture).point - point))
    assert np.mean(err_m) < 0.7 * np.mean(err_g), (np.mean(err_m), np.mean(err_g))


def test_degenerate_inputs_are_flagged_not_crashes() -> None:
    rng = np.random.default_rng(14)
    point = random_points(rng, CAMS, 1)[0]
    lut = _lut_around(rng, point)
    px = make_tracks(rng, CAMS, point[None], 6, GAUSS4).pixels[0]
    # one view only: a single-camera LUT, and a stereo LUT whose second view never saw the point
    mono = ImagePlaneLUT(CAMS[:1], lut.grid).estimate(px[:, :1], GAUSS4[:1])
    assert mono.status == EstimateStatus.TOO_FEW_VIEWS and np.all(np.isnan(mono.point))
    blind = px.copy()
    blind[:, 1] = np.nan
    assert lut.estimate(blind, GAUSS4).status == EstimateStatus.TOO_FEW_VIEWS | EstimateStatus.NAN_INPUT
    # NaN pixels are skipped and flagged; the rest still gives the same answer as without them
    holes = px.copy()
    holes[2, 0] = np.nan
    holes[4, 1, 0] = np.inf
    est = lut.estimate(holes, GAUSS4)
    assert est.status == EstimateStatus.NAN_INPUT and est.usable and est.n_frames == 4
    keep = np.ones(6, bool)
    keep[[2, 4]] = False
    ref = lut.cost_volume(px[keep], GAUSS4) + GAUSS4[1].cost(lut.flat[1] - px[2, 1]) \
        + GAUSS4[0].cost(lut.flat[0] - px[4, 0])
    np.testing.assert_allclose(lut.cost_volume(holes, GAUSS4), ref)
    # no frames
    none = lut.estimate(np.zeros((0, 2, 2)), GAUSS4)
    assert none.status == EstimateStatus.NO_FRAMES and none.n_frames == 0
    # truth outside the grid
    away = ImagePlaneLUT(CAMS, VoxelGrid.around(point + np.array([0.0, 0.0, 0.6]), HALF, 0.02))
    far = away.estimate(px, GAUSS4)
    assert far.status & EstimateStatus.OUTSIDE_GRID and not far.usable


def test_invalid_parameters_name_themselves() -> None:
    grid = VoxelGrid.around(np.array([0.0, 0.0, 1.5]), HALF, 0.04)
    with pytest.raises(ValueError, match='cameras'):
        ImagePlaneLUT([], grid)
    with pytest.raises(ValueError, match='grid'):
        ImagePlaneLUT(CAMS, (0.0, 1.0, 0.1))  # type: ignore[arg-type]
    lut = ImagePlaneLUT(CAMS, grid)
    with pytest.raises(ValueError, match='pixels'):
        lut.estimate(np.zeros((3, 3, 2)), GAUSS4)
    with pytest.raises(ValueError, match='models'):
        lut.estimate(np.zeros((3, 2, 2)), GAUSS4[:1])
    with pytest.raises(ValueError, match='models'):
        lut.accumulate(None, np.zeros((2, 2)), ['gaussian', 'gaussian'])  # type: ignore[list-item]
    with pytest.raises(ValueError, match='tau'):
        lut.estimate(np.full((1, 2, 2), 300.0), GAUSS4, tau=0.0)
    with pytest.raises(ValueError, match='volume'):
        lut.accumulate(ImagePlaneLUT(CAMS[:1], grid).new_volume(), np.zeros((2, 2)), GAUSS4)

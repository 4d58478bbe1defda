"""``add_shifts`` / ``set_shift_reference``: an accumulator keeps the likelihood of the measured pixels and
publishes the estimates of the pixels without the shifts; checked against one given those pixels."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation import DistortionModel
from wavy_triangulation.estimation.distortion_shape import DistortionShape
from wavy_triangulation.estimation.synthetic_tracks import pool_rig, random_points
from wavy_triangulation.estimation.track_accumulator import AccumulatorConfig, TrackAccumulator
from wavy_triangulation.estimation.world_accumulator import WorldTrackAccumulator

CAMS = pool_rig()
KINDS = {'static': TrackAccumulator, 'world': WorldTrackAccumulator}
CONFIG = AccumulatorConfig(correct_correlation=False)


def _feed(acc: TrackAccumulator, frames: np.ndarray, pts: np.ndarray, shifts: np.ndarray | None = None):
    ids = np.arange(frames.shape[1])
    batch = None
    for f, px in enumerate(frames):
        if isinstance(acc, WorldTrackAccumulator):
            acc.set_cameras(CAMS)
        if shifts is not None:
            acc.add_shifts(ids, shifts[f], np.isfinite(px).all(axis=-1))
        batch = acc.update(ids, px, starts=pts if f == 0 else None)
    return batch


def _scene(seed: int, n: int = 40, frames: int = 50) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points, their pixels (frames, n, 2, 2) at 3 px, and a 6 px shift per frame and view shared by all."""
    rng = np.random.default_rng(seed)
    pts = random_points(np.random.default_rng(seed), CAMS, n, heights=(1.0, 2.0))
    flat = np.stack([c.project(pts).pixels for c in CAMS], axis=1)
    px = flat[None] + rng.normal(0.0, 3.0, (frames, n, 2, 2))
    shifts = np.broadcast_to(rng.normal(0.0, 6.0, (frames, 1, 2, 2)), px.shape).copy()
    return pts, px, shifts


def _accumulators(kind: str, with_shape: bool) -> tuple[TrackAccumulator, TrackAccumulator]:
    models = [DistortionModel.isotropic(3.0, kind='gaussian')] * 2
    pair = KINDS[kind](CAMS, models, CONFIG), KINDS[kind](CAMS, models, CONFIG)
    if with_shape:  # a different weight for each view: the views' shifts are absorbed with them
        shape = DistortionShape(np.stack([np.full((3, 4), 0.5), np.full((3, 4), 2.0)]),
                                np.array([[c.lens.width, c.lens.height] for c in CAMS], float))
        for acc in pair:
            acc.set_models(models, shape)
    return pair


@pytest.mark.parametrize('acc_kind', sorted(KINDS))
@pytest.mark.parametrize('with_shape', [False, True])
def test_the_published_points_are_those_of_the_pixels_without_the_shifts(acc_kind: str, with_shape: bool) -> None:
    pts, px, shifts = _scene(3)
    shifted, plain = _accumulators(acc_kind, with_shape)
    got = _feed(shifted, px, pts, shifts)
    want = _feed(plain, px - shifts, pts)
    measured = _feed(_accumulators(acc_kind, with_shape)[0], px, pts)
    moved = np.abs(measured.points - want.points).max()
    # the step is linear, with the Jacobian of the last relinearisation (up to relinearize_distance_m
    # away: 4 % here); the moving rig's solve is itself not exact least squares (its per-frame
    # linearisations, 0.2 mm off the static one's on the shifted pixels)
    assert moved > 2e-3  # metres: the 6 px shifts matter
    assert np.abs(got.points - want.points).max() < (0.08 if acc_kind == 'static' else 0.2) * moved
    # the boxes are those of the measured pixels, about the moved point
    np.testing.assert_allclose(got.box_max - got.box_min, measured.box_max - measured.box_min, rtol=1e-12)
    np.testing.assert_allclose(0.5 * (got.box_max + got.box_min), got.points, atol=1e-12)


def test_the_reference_is_added_to_every_frame_of_a_landmark() -> None:
    """Frames recorded as ``shift - D_t`` with ``D_now`` set: as if each frame's shift had been
    ``shift + D_now - D_t`` (a constant reference field: the same at any pixel)."""
    pts, px, shifts = _scene(4)
    drift = np.cumsum(np.random.default_rng(4).normal(0.0, 0.5, (len(px), 2, 2)), axis=0)  # D_t per view
    shifted, plain = _accumulators('static', False)
    got = None
    ids = np.arange(px.shape[1])
    for f in range(len(px)):
        shifted.add_shifts(ids, shifts[f] - drift[f][None], np.ones((len(ids), 2), bool))
        shifted.set_shift_reference(np.concatenate([drift[f][:, None], np.zeros((2, 2, 2))], axis=1))
        got = shifted.update(ids, px[f], starts=pts if f == 0 else None)
    want = _feed(plain, px - (shifts + drift[-1][None, None] - drift[:, None]), pts)
    moved = np.abs(_feed(_accumulators('static', False)[0], px, pts).points - want.points).max()
    assert moved > 2e-3
    assert np.abs(got.points - want.points).max() < 0.08 * moved


def test_a_frame_with_nothing_known_counts_as_no_shift() -> None:
    """Every third frame has no shift (NaN, the view measured): the estimate is as if those frames had
    been given as measured and the others without their shifts."""
    pts, px, shifts = _scene(6)
    unknown = np.zeros(len(px), bool)
    unknown[::3] = True
    given = np.where(unknown[:, None, None, None], np.nan, shifts)
    shifted, plain = _accumulators('static', False)
    got = _feed(shifted, px, pts, given)
    want = _feed(plain, px - np.nan_to_num(given), pts)
    moved = np.abs(_feed(_accumulators('static', False)[0], px, pts).points - want.points).max()
    assert moved > 2e-3
    assert np.abs(got.points - want.points).max() < 0.08 * moved


def test_without_shifts_nothing_moves_and_a_bad_reference_is_refused() -> None:
    pts, px, _ = _scene(5, n=10, frames=5)
    a, b = _accumulators('static', False)
    b.set_shift_reference(np.ones((2, 3, 2)))  # no shifts recorded: no view to add it in
    np.testing.assert_array_equal(_feed(a, px, pts).points, _feed(b, px, pts).points)
    with pytest.raises(ValueError, match='set_shift_reference'):
        a.set_shift_reference(np.full((2, 3, 2), np.nan))


@pytest.mark.parametrize('acc_kind', sorted(KINDS))
@pytest.mark.parametrize('with_shape', [False, True])
def test_pixel_steps_move_an_estimate_as_re_estimating_moved_pixels_does(acc_kind: str, with_shape: bool) -> None:
    """Every frame's pixels of each track moved by a constant ``d_v`` per view (0.5 px, another for each track
    and view): the estimate of the moved pixels, made afresh, is the estimate of the measured ones plus
    ``sum_v K_v d_v`` with ``K = pixel_steps`` of the measured ones (linear in the pixels up to the curvature of
    x_flat over the step: within 3 % of the step, and the moving rig's solve, not exact least squares, within
    0.05 mm more); a track without an estimate, or unknown, gives NaN."""
    pts, px, _ = _scene(8)
    rng = np.random.default_rng(8)
    d = 0.5 * rng.normal(size=(px.shape[1], 2, 2))
    measured, moved = _accumulators(acc_kind, with_shape)
    base = _feed(measured, px, pts)
    want = _feed(moved, px + d[None], pts).points - base.points
    steps = measured.pixel_steps(np.arange(px.shape[1]))
    assert steps.shape == (px.shape[1], 2, 3, 2) and np.isfinite(steps).all()
    got = np.einsum('nvia,nva->ni', steps, d)
    assert np.median(np.linalg.norm(want, axis=1)) > 1e-4  # metres: half a pixel matters
    slack = 5e-5 if acc_kind == 'world' else 1e-7
    assert (np.linalg.norm(got - want, axis=1) <= 0.03 * np.linalg.norm(want, axis=1) + slack).all()
    assert np.isnan(measured.pixel_steps([999, 0])[0]).all() and np.isfinite(measured.pixel_steps([999, 0])[1]).all()

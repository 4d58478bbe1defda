"""New distortion statistics given to the accumulators mid-way (``set_models``): the window's frames take them,
the folded frames keep the weights of their own time (closed forms on a rig that does not move)."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation import DistortionModel
from wavy_triangulation.estimation.synthetic_tracks import pool_rig, random_points
from wavy_triangulation.estimation.track_accumulator import AccumulatorConfig, TrackAccumulator
from wavy_triangulation.estimation.world_accumulator import WorldTrackAccumulator

CAMS = pool_rig()
CONFIG = AccumulatorConfig(correct_correlation=False)  # no variance inflation: the information alone
KINDS = {'static': TrackAccumulator, 'world': WorldTrackAccumulator}


def _models(sigma: float, kind: str) -> list[DistortionModel]:
    return [DistortionModel.isotropic(sigma, kind=kind)] * 2


def _pixels(frames: int, n: int = 30, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pts = random_points(np.random.default_rng(seed), CAMS, n, heights=(1.0, 2.0))
    flat = np.stack([c.project(pts).pixels for c in CAMS], axis=1)
    return pts, flat[None] + rng.normal(0.0, 4.0, (frames, n, 2, 2))


def _feed(acc: TrackAccumulator, pixels: np.ndarray, pts: np.ndarray, *, switch_at: int | None = None,
          to: list[DistortionModel] | None = None):
    ids = np.arange(pixels.shape[1])
    batch = None
    for f, px in enumerate(pixels):
        if f == switch_at:
            acc.set_models(to)
        if isinstance(acc, WorldTrackAccumulator):
            acc.set_cameras(CAMS)
        batch = acc.update(ids, px, starts=pts if f == 0 else None)
    return batch


@pytest.mark.parametrize('kind', ['gaussian', 'mixture'])
@pytest.mark.parametrize('acc_kind', sorted(KINDS))
def test_a_change_within_the_window_is_as_if_the_new_statistics_had_held_throughout(acc_kind: str, kind: str) -> None:
    pts, px = _pixels(20)  # all 20 frames inside the 32-frame window
    cls = KINDS[acc_kind]
    # the Gaussian's solve is exact at once; the mixture's IRLS takes one step a frame from where it was
    switch = 19 if kind == 'gaussian' else 12
    switched = _feed(cls(CAMS, _models(2.0, kind), CONFIG), px, pts, switch_at=switch, to=_models(4.0, kind))
    always = _feed(cls(CAMS, _models(4.0, kind), CONFIG), px, pts)
    half = 0.5 * (always.box_max - always.box_min)
    tol = 1e-3 if kind == 'gaussian' else 0.08
    assert np.all(np.abs(switched.points - always.points) <= tol * half)
    np.testing.assert_allclose(switched.box_max - switched.box_min, always.box_max - always.box_min, rtol=tol)


@pytest.mark.parametrize('acc_kind', sorted(KINDS))
def test_folded_frames_keep_the_weight_of_their_time(acc_kind: str) -> None:
    """60 frames at sigma 2 px, then 4 px given before the 61st: the 28 frames folded before the change
    carry 1 / 2^2 each, the one leaving the window then and the 32 in it 1 / 4^2, so the information is
    (28 / 4 + 33 / 16) / (61 / 16) times that of the same frames all weighed at 4 px (isotropic models:
    the same J^T J for every frame)."""
    pts, px = _pixels(61)
    cls = KINDS[acc_kind]
    switched = _feed(cls(CAMS, _models(2.0, 'gaussian'), CONFIG), px, pts, switch_at=60,
                     to=_models(4.0, 'gaussian'))
    always = _feed(cls(CAMS, _models(4.0, 'gaussian'), CONFIG), px, pts)
    ratio = (28 / 4 + 33 / 16) / (61 / 16)
    diag = (lambda c: np.einsum('mii->mi', c))
    np.testing.assert_allclose(diag(always.covariance) / diag(switched.covariance), ratio, rtol=0.02)


def test_models_of_another_kind_are_refused() -> None:
    acc = TrackAccumulator(CAMS, _models(2.0, 'mixture'), CONFIG)
    with pytest.raises(ValueError, match='same kind'):
        acc.set_models(_models(2.0, 'gaussian'))
    with pytest.raises(ValueError, match='one model per view'):
        acc.set_models(_models(2.0, 'mixture')[:1])


def test_the_box_scale_widens_live_boxes_and_a_lost_landmark_keeps_its_own() -> None:
    pts, px = _pixels(12)
    acc = TrackAccumulator(CAMS, _models(2.0, 'gaussian'), CONFIG)
    before = _feed(acc, px, pts)
    acc.mark_lost([0])
    acc.set_box_scale(4.0)  # variance: boxes twice as wide
    after = acc.estimates(np.arange(px.shape[1]))
    width = (lambda b: b.box_max - b.box_min)
    np.testing.assert_allclose(width(after)[1:], 2.0 * width(before)[1:], rtol=1e-9)
    np.testing.assert_allclose(width(after)[0], width(before)[0], rtol=1e-9)  # lost before the change
    np.testing.assert_array_equal(after.points, before.points)
    with pytest.raises(ValueError, match='>= 1'):
        acc.set_box_scale(0.5)


@pytest.mark.parametrize('kind', ['gaussian', 'mixture'])
@pytest.mark.parametrize('acc_kind', sorted(KINDS))
def test_a_shape_weighs_as_sigma_times_its_ratio(acc_kind: str, kind: str) -> None:
    """A shape of ratio 4 over the left image and 0.5 over the right one (every cell) gives the estimates and
    boxes of the models 4 Sigma and 0.5 Sigma: ``Sigma_v s_v(x_flat)`` (the mixture's responsibilities too);
    50 frames, so the window has folded 18 of them."""
    from wavy_triangulation.estimation.distortion_shape import DistortionShape

    pts, px = _pixels(50)
    cls = KINDS[acc_kind]
    sizes = np.array([[c.lens.width, c.lens.height] for c in CAMS], dtype=float)
    shape = DistortionShape(np.stack([np.full((3, 4), 4.0), np.full((3, 4), 0.5)]), sizes)
    shaped = cls(CAMS, _models(3.0, kind), CONFIG)
    shaped.set_models(_models(3.0, kind), shape)
    scaled = [DistortionModel.isotropic(6.0, kind=kind), DistortionModel.isotropic(3.0 * np.sqrt(0.5), kind=kind)]
    a, b = _feed(shaped, px, pts), _feed(cls(CAMS, scaled, CONFIG), px, pts)
    half = 0.5 * (b.box_max - b.box_min)
    assert np.all(np.abs(a.points - b.points) <= 1e-6 * half)
    np.testing.assert_allclose(a.box_max - a.box_min, b.box_max - b.box_min, rtol=1e-6)
    # ... and unlike the shape's absence
    plain = _feed(cls(CAMS, _models(3.0, kind), CONFIG), px, pts)
    assert not np.allclose(plain.box_max - plain.box_min, b.box_max - b.box_min, rtol=0.05)

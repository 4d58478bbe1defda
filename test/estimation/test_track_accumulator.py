"""The online track accumulator: same answers as the batch estimator, constant memory, lost tracks."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation import DistortionModel, EstimateStatus
from wavy_triangulation.estimation.autocorrelation import variance_inflation
from wavy_triangulation.estimation.continuous_ml import ContinuousConfig, estimate_tracks
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points
from wavy_triangulation.estimation.track_accumulator import AccumulatorConfig, TrackAccumulator

CAMS = pool_rig()
GAUSS = [DistortionModel.isotropic(5.0)] * 2
MIXTURE = [DistortionModel.isotropic(5.0, kind='mixture')] * 2


def _feed(acc: TrackAccumulator, pixels: np.ndarray, ids: np.ndarray | None = None):
    ids = np.arange(len(pixels)) if ids is None else ids
    batch = None
    for f in range(pixels.shape[1]):
        batch = acc.update(ids, pixels[:, f])
    return batch


@pytest.mark.parametrize('models', [GAUSS, MIXTURE], ids=['gaussian', 'mixture'])
def test_online_matches_batch(models: list) -> None:
    pts = random_points(np.random.default_rng(0), CAMS, 60)
    tracks = make_tracks(np.random.default_rng(0), CAMS, pts, 40, GAUSS, outlier_fraction=0.03)
    batch = estimate_tracks(CAMS, models, tracks.pixels, ContinuousConfig(correct_correlation=False))
    online = _feed(TrackAccumulator(CAMS, models, AccumulatorConfig(correct_correlation=False)), tracks.pixels)
    ref = np.array([e.point for e in batch])
    spread = np.array([e.box_max - e.box_min for e in batch])
    # The online answer differs only by linearisation lag / frozen IRLS weights: the box spans about
    # 6 standard deviations, so 4% of it is 0.25 sigma, statistically negligible (+3% RMSE).
    assert np.all(np.abs(online.points - ref) < 0.04 * spread)
    assert np.median(np.abs(online.points - ref) / spread) < 0.01
    np.testing.assert_allclose(online.box_max - online.box_min, spread, rtol=0.05)
    assert online.usable.all() and (online.n_frames == 40).all()


def test_memory_is_constant_for_long_tracks() -> None:
    pts = random_points(np.random.default_rng(1), CAMS, 5)
    acc = TrackAccumulator(CAMS, GAUSS, AccumulatorConfig(window=16, capacity=8))
    tracks = make_tracks(np.random.default_rng(1), CAMS, pts, 600, GAUSS)
    sizes = None
    errors = []
    for f in range(600):
        b = acc.update(np.arange(5), tracks.pixels[:, f])
        if f in (50, 599):
            errors.append(np.linalg.norm(b.points - pts, axis=1).mean())
            now = {k: v.nbytes for k, v in vars(acc).items() if isinstance(v, np.ndarray)}
            assert sizes is None or now == sizes
            sizes = now
    assert errors[1] < 0.5 * errors[0]  # it keeps learning from all 600 frames


def test_a_lost_track_stops_updating() -> None:
    pts = random_points(np.random.default_rng(2), CAMS, 3)
    tracks = make_tracks(np.random.default_rng(2), CAMS, pts, 20, GAUSS)
    acc = TrackAccumulator(CAMS, GAUSS)
    before = _feed(acc, tracks.pixels[:, :10])
    acc.mark_lost([1])
    after = _feed(acc, tracks.pixels[:, 10:] + 50.0)  # whatever comes later must not move track 1
    final = acc.estimates([0, 1, 2])
    np.testing.assert_array_equal(final.points[1], before.points[1])
    assert final.status[1] & EstimateStatus.LOST and final.n_frames[1] == 10 and final.usable[1]
    assert len(after) == 2 and (final.n_frames[[0, 2]] == 20).all()


def test_a_lost_tracks_box_keeps_the_correlation_correction_it_had() -> None:
    # the live tracks' pooled autocorrelation is refreshed as they go on (here every 2 updates, from
    # white distortion to AR(1) rho = 0.9, from a prior of white distortion); a lost track's box is what it
    # was when it was lost
    pts = random_points(np.random.default_rng(4), CAMS, 8)
    white = make_tracks(np.random.default_rng(4), CAMS, pts, 10, GAUSS)
    correlated = make_tracks(np.random.default_rng(5), CAMS, pts, 40, GAUSS, rho=0.9)
    acc = TrackAccumulator(CAMS, GAUSS, AccumulatorConfig(correlation_interval=2, lag1=0.0))
    before = _feed(acc, white.pixels)
    rho_then = acc.autocorrelation
    acc.mark_lost([3])
    lost = acc.estimates([3])
    for a, b in ((lost.box_min, before.box_min[3:4]), (lost.covariance, before.covariance[3:4])):
        np.testing.assert_array_equal(a, b)  # the same as published just before the loss
    live = np.array([0, 1, 2, 4, 5, 6, 7])
    _feed(acc, correlated.pixels[live], live)
    assert acc.autocorrelation[1] > rho_then[1] + 0.3  # the correction of the live tracks did change
    later = acc.estimates([3])
    for name in ('points', 'box_min', 'box_max', 'covariance', 'n_frames', 'status'):
        np.testing.assert_array_equal(getattr(later, name), getattr(lost, name), err_msg=name)
    acc.revive([3])  # continued again: the current correction applies
    assert (acc.estimates([3]).box_max - acc.estimates([3]).box_min > lost.box_max - lost.box_min).all()


def test_nan_pixels_are_skipped_and_flagged() -> None:
    pts = random_points(np.random.default_rng(3), CAMS, 2)
    pixels = make_tracks(np.random.default_rng(3), CAMS, pts, 12, GAUSS).pixels.copy()
    pixels[0, 5, 1] = np.nan
    pixels[1, :, 1] = np.nan  # never seen by the right camera
    b = _feed(TrackAccumulator(CAMS, GAUSS), pixels)
    assert b.status[0] == EstimateStatus.NAN_INPUT and b.usable[0]
    assert b.status[1] & EstimateStatus.TOO_FEW_VIEWS and not b.usable[1]


def test_rows_are_reused_and_capacity_grows() -> None:
    pts = random_points(np.random.default_rng(4), CAMS, 40)
    pixels = make_tracks(np.random.default_rng(4), CAMS, pts, 3, GAUSS).pixels
    acc = TrackAccumulator(CAMS, GAUSS, AccumulatorConfig(capacity=4))
    _feed(acc, pixels, ids=np.arange(100, 140))
    assert len(acc) == 40
    acc.drop(range(100, 120))
    assert len(acc) == 20
    b = _feed(acc, pixels[:20], ids=np.arange(500, 520))
    assert len(acc) == 40 and (b.n_frames == 3).all()
    with pytest.raises(KeyError):
        acc.estimates([100])


def test_input_and_config_are_validated() -> None:
    acc = TrackAccumulator(CAMS, GAUSS)
    with pytest.raises(ValueError, match='shape'):
        acc.update([1, 2], np.zeros((2, 3, 2)))
    with pytest.raises(ValueError, match='window'):
        AccumulatorConfig(window=2)
    with pytest.raises(ValueError, match='cameras'):
        TrackAccumulator(CAMS[:1], GAUSS[:1])


def test_a_start_near_the_optimum_gives_the_same_estimates() -> None:
    pts = random_points(np.random.default_rng(4), CAMS, 30)
    tracks = make_tracks(np.random.default_rng(4), CAMS, pts, 12, GAUSS)
    plain = _feed(TrackAccumulator(CAMS, MIXTURE), tracks.pixels)
    seeded = TrackAccumulator(CAMS, MIXTURE)
    ids = np.arange(len(pts))
    batch = seeded.update(ids, tracks.pixels[:, 0], starts=pts + 0.01)  # a start 1.7 cm off the truth
    for f in range(1, tracks.pixels.shape[1]):
        batch = seeded.update(ids, tracks.pixels[:, f], starts=np.full((len(pts), 3), np.nan))  # ignored: known
    spread = plain.box_max - plain.box_min
    assert np.all(np.abs(batch.points - plain.points) < 0.01 * spread)


def test_predicted_pixels_are_the_flat_projections_of_the_estimates() -> None:
    pts = random_points(np.random.default_rng(9), CAMS, 40)
    tracks = make_tracks(np.random.default_rng(9), CAMS, pts, 10, GAUSS)
    acc = TrackAccumulator(CAMS, MIXTURE)
    batch = _feed(acc, tracks.pixels)
    got = acc.predicted_pixels(batch.ids)
    want = np.stack([cam.project(batch.points).pixels for cam in CAMS], axis=1)
    # from each track's linearisation, refreshed within relinearize_distance_m of the point: a
    # tenth of a pixel at worst, against several pixels of distortion per frame
    err = np.abs(got - want)
    assert np.median(err) < 0.02 and err.max() < 0.5, (np.median(err), err.max())
    with pytest.raises(KeyError):
        acc.predicted_pixels([10**6])


def _cross_correlated_pixels(rng: np.random.Generator, pts: np.ndarray, frames: int, rho: float,
                             cross: tuple[float, float]) -> np.ndarray:
    """Exact flat pixels of ``pts`` in both views plus AR(1) distortion (lag-1 ``rho``, sigma 5 px) whose
    x and y are correlated between the two views by ``cross`` (either sign), (P, F, 2, 2)."""
    c = np.asarray(cross)
    w0 = rng.standard_normal((len(pts), frames, 2))
    white = np.stack([w0, c * w0 + np.sqrt(1.0 - c * c) * rng.standard_normal(w0.shape)], axis=2)
    unit = np.empty_like(white)
    unit[:, 0] = white[:, 0]
    for f in range(1, frames):
        unit[:, f] = rho * unit[:, f - 1] + np.sqrt(1.0 - rho * rho) * white[:, f]
    flat = np.stack([cam.project(pts).pixels for cam in CAMS], axis=1)
    return flat[:, None] + 5.0 * unit


def _staggered_coverage(acc: TrackAccumulator, rho: float, *, seed: int = 0, rounds: int = 6, per_round: int = 60,
                        every: int = 10, frames: int = 60, cross: tuple[float, float] | None = None,
                        ) -> dict[str, tuple[float, np.ndarray]]:
    """Births of ``per_round`` tracks every ``every`` frames, AR(1) distortion ``rho`` of the models' Sigma_x
    (correlated between the views by ``cross`` if given): per n_frames bucket, the share of boxes holding the
    true point and the mean squared error over the reported variance per axis (1 for an honest covariance)."""
    rng = np.random.default_rng(seed)
    pts = random_points(rng, CAMS, rounds * per_round)
    pixels = make_tracks(rng, CAMS, pts, frames, GAUSS, rho=rho).pixels if cross is None else \
        _cross_correlated_pixels(rng, pts, frames, rho, cross)
    born = np.repeat(np.arange(rounds) * every, per_round)
    n_all, inside_all, z2_all = [], [], []
    for f in range(frames):
        alive = np.flatnonzero(born <= f)
        b = acc.update(alive, pixels[alive, f - born[alive]])
        n_all.append(b.n_frames)
        inside_all.append(((b.box_min <= pts[alive]) & (pts[alive] <= b.box_max)).all(axis=1))
        z2_all.append((b.points - pts[alive]) ** 2 / np.einsum('mii->mi', b.covariance))
    n, inside, z2 = np.concatenate(n_all), np.concatenate(inside_all), np.concatenate(z2_all)
    out = {}
    for name, lo, hi in (('3', 3, 3), ('4', 4, 4), ('5', 5, 5), ('6-10', 6, 10), ('11-20', 11, 20), ('>20', 21, 10**9)):
        m = (n >= lo) & (n <= hi)
        out[name] = (float(inside[m].mean()), z2[m].mean(axis=0))
    return out


@pytest.mark.parametrize('rho', [0.3, 0.9])
def test_boxes_are_honest_from_the_first_publication(rho: float) -> None:
    """Exact flat projections plus AR(1) distortion of the models' Sigma_x (a closed-form truth): at every
    n_frames, from 3 on, the covariance matches the scatter of the estimates about the truth and the boxes
    hold it -- for a process far less and far more correlated than the default prior (0.7)."""
    for bucket, (coverage, z2) in _staggered_coverage(TrackAccumulator(CAMS, GAUSS), rho).items():
        assert coverage >= 0.97 and 0.7 < z2.mean() < 1.35, (bucket, coverage, z2)


@pytest.mark.parametrize('cross', [(0.7, 0.7), (-0.6, 0.0)], ids=['short baseline', 'anti-correlated x'])
def test_the_covariance_accounts_for_views_correlated_with_each_other(cross: tuple[float, float]) -> None:
    """Views whose distortions are correlated (a short baseline: they move together, the depth is better
    known; anti-correlated x: the disparity moves, the depth is worse): the sandwich covariance matches the
    scatter on every axis; the independent-views one is off in depth by a factor 2-4 (3 / 2)."""
    acc = TrackAccumulator(CAMS, GAUSS, AccumulatorConfig(cross_view=cross))
    honest = _staggered_coverage(acc, 0.6, cross=cross)
    # the fitted points remove more of the means of views moving together: the lag-1 still comes out
    assert acc.autocorrelation[1] == pytest.approx(0.6, abs=0.025)
    naive = _staggered_coverage(TrackAccumulator(CAMS, GAUSS), 0.6, cross=cross)
    for bucket, (coverage, z2) in honest.items():
        assert coverage >= 0.97 and (0.7 < z2).all() and (z2 < 1.3).all(), (bucket, coverage, z2)
        depth = naive[bucket][1][2]
        assert depth < 0.5 if cross[0] > 0 else depth > 1.4, (bucket, naive[bucket])


def test_the_prior_sets_the_first_boxes() -> None:
    """Before the tracks' windows say much, the boxes are widened by the VIF of the prior lag1^k."""
    pts = random_points(np.random.default_rng(7), CAMS, 4)
    pixels = make_tracks(np.random.default_rng(7), CAMS, pts, 3, GAUSS).pixels
    plain = _feed(TrackAccumulator(CAMS, GAUSS, AccumulatorConfig(correct_correlation=False)), pixels)
    for lag1 in (0.3, 0.9):
        acc = TrackAccumulator(CAMS, GAUSS, AccumulatorConfig(lag1=lag1))
        got = _feed(acc, pixels)
        ratio = np.einsum('mii->mi', got.covariance) / np.einsum('mii->mi', plain.covariance)
        want = variance_inflation(lag1 ** np.arange(32), 3)
        np.testing.assert_allclose(ratio, variance_inflation(acc.autocorrelation, 3), rtol=1e-9)
        np.testing.assert_allclose(ratio, want, rtol=0.05)
        assert acc.correlation is not None and acc.correlation.data_weight[1] < 0.2

"""The AR(1) lag-1 that learn-distortion writes (distortion.lag1), against tracks of known correlation."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation import DistortionModel
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points
from wavy_triangulation.vision.distortion_learning import describe, learn_distortion, learn_online

CAMS = pool_rig()
MODELS = [DistortionModel(covariance=np.array([[9.0, 1.0], [1.0, 4.0]])), DistortionModel.isotropic(2.5)]


@pytest.mark.parametrize('rho', [0.3, 0.6, 0.85])
def test_the_pooled_lag1_is_the_ar1_of_the_tracks_even_when_they_are_short(rho: float) -> None:
    """Exact flat projections plus AR(1) distortion of lag-1 ``rho``, tracks of 10 frames: each track's own
    mean removed lowers the plain lag-1 by O(1/F) (about -0.2 at F = 10); the learned one is de-biased."""
    rng = np.random.default_rng(11)
    pts = random_points(rng, CAMS, 300)
    tracks = make_tracks(rng, CAMS, pts, 10, MODELS, rho=rho).pixels  # (P, F, V, 2)
    learned = learn_distortion(tracks, min_frames=8)
    assert learned.lag1 == pytest.approx(rho, abs=0.04)
    plain = learn_distortion(tracks, min_frames=8, temporal='independent')
    assert plain.lag1 < rho - 0.1
    assert f'AR(1) lag-1 {learned.lag1:.3f}' in describe(learned, ['left', 'right'])


def test_missing_frames_are_skipped() -> None:
    rng = np.random.default_rng(12)
    pts = random_points(rng, CAMS, 200)
    tracks = make_tracks(rng, CAMS, pts, 30, MODELS, rho=0.6).pixels.copy()
    tracks[:, ::4] = np.nan  # every fourth frame lost
    assert learn_distortion(tracks, min_frames=8).lag1 == pytest.approx(0.6, abs=0.05)


@pytest.mark.parametrize('rho', [0.3, 0.6])
def test_the_online_estimator_over_static_tracks_finds_their_sigma_and_lag1(rho: float) -> None:
    """``learn_online`` (what learn-distortion writes): the pipeline's online estimator over 30-frame static
    tracks, each track's mean as its flat pixel, from a prior 4x too large: Sigma_x of both views and the
    lag-1 of the AR(1) they were drawn with, the mean's absorbed part added back."""
    rng = np.random.default_rng(13)
    pts = random_points(rng, CAMS, 300)
    tracks = make_tracks(rng, CAMS, pts, 30, MODELS, rho=rho).pixels
    prior = np.stack([4.0 * m.covariance for m in MODELS])
    learned = learn_online(tracks, prior, 0.7, min_frames=8)
    for v, m in enumerate(MODELS):
        np.testing.assert_allclose(learned.sigma[v], m.sigma, rtol=0.05)
    assert learned.xy_correlation[0] == pytest.approx(1.0 / 6.0, abs=0.05)
    assert float(np.mean(learned.lag1)) == pytest.approx(rho, abs=0.06)

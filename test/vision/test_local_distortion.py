"""The frame's local distortion from the tracks around a pixel, against brute force and a known field."""
from __future__ import annotations

import numpy as np

from wavy_triangulation.vision.local_distortion import MIN_NEIGHBOURS, NEAREST, LocalDistortion


def _brute_median(query: np.ndarray, anchors: np.ndarray, values: np.ndarray, radius: float) -> np.ndarray:
    out = np.full((len(query), 2), np.nan)
    for k, q in enumerate(query):
        dist = np.linalg.norm(anchors - q, axis=1)
        nearest = np.argsort(dist)[:NEAREST]
        near = nearest[dist[nearest] <= radius]
        if len(near) >= MIN_NEIGHBOURS:
            out[k] = np.median(values[near], axis=0)
    return out


def test_the_prediction_is_the_median_of_the_nearest_tracks_within_the_radius() -> None:
    rng = np.random.default_rng(3)
    pixels = rng.uniform(0, 640, (300, 2))
    flat = pixels - rng.normal(0, 5, (300, 2))
    field = LocalDistortion.measure(pixels, flat, radius=60.0)
    query = rng.uniform(-50, 690, (200, 2))
    pred, n = field.predict(query)
    np.testing.assert_allclose(pred, _brute_median(query, pixels, pixels - flat, 60.0), equal_nan=True)
    assert np.isnan(pred[n < MIN_NEIGHBOURS]).all() and np.isfinite(pred[n >= MIN_NEIGHBOURS]).all()


def test_tracks_without_an_estimate_are_left_out() -> None:
    pixels = np.array([[10.0, 10.0], [12.0, 10.0], [14.0, 10.0], [16.0, 10.0]])
    flat = pixels - np.array([1.0, 2.0])
    flat[3] = np.nan
    field = LocalDistortion.measure(pixels, flat, radius=20.0)
    assert len(field.anchors) == 3
    pred, n = field.predict(np.array([[13.0, 10.0]]))
    np.testing.assert_allclose(pred, [[1.0, 2.0]])
    assert n[0] == 3


def test_the_leave_one_out_scale_measures_the_departure_from_a_smooth_field() -> None:
    # a smooth distortion (a slow wave across the image) plus independent jitter of sigma 1.5 px per axis:
    # the median of neighbours recovers the smooth part, so the scale is the jitter's, not the field's 20 px
    rng = np.random.default_rng(8)
    pixels = rng.uniform(0, 640, (2000, 2))
    smooth = 20.0 * np.stack([np.sin(pixels[:, 0] / 200.0), np.cos(pixels[:, 1] / 250.0)], axis=1)
    flat = pixels - smooth - rng.normal(0, 1.5, pixels.shape)
    sigma = LocalDistortion.measure(pixels, flat, radius=25.0).sigma
    # the neighbours' median has an error of its own (~10 neighbours: ~8 % more), and the scale is the median
    # over 128 tracks (~10 % noise): within [0.8, 1.4] x 1.5 px, far from the field's 20 px
    assert 1.5 * 0.8 <= sigma <= 1.5 * 1.4, sigma
    assert np.isnan(LocalDistortion.measure(pixels[:5], flat[:5], radius=25.0).sigma)  # too few to say

"""Feature detection and descriptor matching: ratio test, mutual check, parameter validation."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from wavy_triangulation.vision.feature_matching import (FeatureParams, Matches, detect, match_descriptors,
                                                         sift_ratio_matches)


def _texture(seed: int = 0, shape: tuple[int, int] = (240, 320)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.random(shape).astype(np.float32), (0, 0), 2.0)
    noise = (noise - noise.min()) / (noise.max() - noise.min())
    return np.clip(noise * 255, 0, 255).astype(np.uint8)


@pytest.mark.parametrize('detector', ['sift', 'orb', pytest.param('akaze', marks=pytest.mark.skipif(
    not hasattr(cv2, 'AKAZE_create'), reason='AKAZE is not in this OpenCV build'))])
def test_a_shifted_image_matches_by_the_shift(detector: str) -> None:
    img = _texture()
    shift = np.roll(img, (3, -7), axis=(0, 1))
    params = FeatureParams(detector=detector)
    m = match_descriptors(*detect(img, params), *detect(shift, params), params)
    assert len(m) > 30
    d = m.right - m.left
    inside = (m.left[:, 0] > 10) & (m.left[:, 0] < 300) & (m.left[:, 1] > 10) & (m.left[:, 1] < 230)
    assert np.mean(np.all(np.abs(d[inside] - [-7, 3]) < 1.0, axis=1)) > 0.95


def test_ratio_and_mutual_on_handmade_descriptors() -> None:
    pts = np.arange(8.0).reshape(4, 2)
    left = np.array([[0, 0], [10, 0], [5, 5], [0, 10]], dtype=np.float32)
    # right 0 is a clear match for left 0; right 1/2 are an ambiguous pair for left 1;
    # right 3 is closest to both left 2 and left 3 (only one may keep it under the mutual check)
    right = np.array([[0, 0.1], [10, 1], [10, -1.05], [2, 8]], dtype=np.float32)
    m = match_descriptors(pts, left, pts, right, FeatureParams(ratio=0.8, mutual=False))
    assert 1 not in m.left_index.tolist() and 0 in m.left_index.tolist()
    mm = match_descriptors(pts, left, pts, right, FeatureParams(ratio=0.8, mutual=True))
    assert set(mm.left_index.tolist()) <= set(m.left_index.tolist())
    assert mm.right_index.tolist().count(3) <= 1
    assert isinstance(mm, Matches) and mm.left.shape == (len(mm), 2) and mm.distance.shape == (len(mm),)


def test_binary_matches_equal_brute_force_hamming() -> None:
    # OpenCV's nearest neighbours against the ratio and mutual tests on the full distance matrix
    img, other = _texture(1), np.roll(_texture(1), (2, 5), axis=(0, 1))
    params = FeatureParams(detector='orb')
    (pl, dl), (pr, dr) = detect(img, params), detect(other, params)
    bits = lambda d: np.unpackbits(d, axis=1).astype(int)  # noqa: E731
    dist = (bits(dl)[:, None, :] != bits(dr)[None, :, :]).sum(axis=2)
    order = np.argsort(dist, axis=1, kind='stable')
    rows = np.arange(len(dl))
    d1, d2 = dist[rows, order[:, 0]], dist[rows, order[:, 1]]
    keep = (d1 < params.ratio * d2) & (np.argmin(dist, axis=0)[order[:, 0]] == rows)
    m = match_descriptors(pl, dl, pr, dr, params)
    assert len(m) > 30
    want = {(int(i), int(order[i, 0])) for i in rows[keep]}
    assert set(zip(m.left_index.tolist(), m.right_index.tolist())) == want
    np.testing.assert_array_equal(m.distance, d1[m.left_index])


def test_empty_and_black_images_give_no_matches() -> None:
    black = np.zeros((120, 160), np.uint8)
    pts, desc = detect(black)
    assert pts.shape == (0, 2) and len(desc) == 0
    assert len(match_descriptors(pts, desc, pts, desc)) == 0
    assert len(sift_ratio_matches(black, black)) == 0
    assert len(sift_ratio_matches(np.zeros((0, 0), np.uint8), black)) == 0
    assert len(sift_ratio_matches(black.astype(np.float32), black)) == 0


def test_mask_restricts_detection() -> None:
    img = _texture(1)
    mask = np.zeros_like(img)
    mask[:, :160] = 1
    pts, _ = detect(img, FeatureParams(), mask)
    assert len(pts) > 0 and pts[:, 0].max() < 161
    with pytest.raises(ValueError, match='mask'):
        detect(img, FeatureParams(), mask[:10])
    with pytest.raises(ValueError, match='uint8'):
        detect(img.astype(np.float64))


@pytest.mark.parametrize('kwargs, field', [
    ({'detector': 'surf'}, 'detector'), ({'max_features': 0}, 'max_features'), ({'ratio': 1.5}, 'ratio'),
    ({'mutual': 'yes'}, 'mutual'), ({'min_contrast': -1.0}, 'min_contrast'), ({'max_size_px': 0.0}, 'max_size_px'),
])
def test_bad_params_name_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        FeatureParams(**kwargs)

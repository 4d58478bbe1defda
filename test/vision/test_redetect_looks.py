"""vision.redetect.search with several templates per point: the best of their NCC maps decides."""
import numpy as np

from wavy_triangulation.vision.redetect import search

RNG = np.random.default_rng(5)


def test_a_second_look_finds_what_the_first_misses():
    img = RNG.uniform(0, 255, (120, 160)).astype(np.float32)
    img = (img + np.roll(img, 1, 0) + np.roll(img, 1, 1)) / 3  # some texture scale
    truth = np.array([90.0, 60.0])
    seen = img[55:66, 85:96].copy()                      # the point as it looks now
    other = RNG.uniform(0, 255, (11, 11)).astype(np.float32)  # its birth look, refracted beyond recognition
    centre, radius = np.array([[84.0, 57.0]]), np.array([15.0])
    got, score, _ = search(img.astype(np.uint8), centre, other[None], radius)
    assert np.linalg.norm(got[0] - truth) > 2 or score[0] < 0.5
    bank = np.stack([other, seen])[None]  # (1, 2, 11, 11)
    got, score, _ = search(img.astype(np.uint8), centre, bank, radius)
    np.testing.assert_allclose(got[0], truth, atol=0.6)
    assert score[0] > 0.95
    # looks not taken yet (flat) are skipped, not matched
    bank = np.stack([seen, np.zeros((11, 11), np.float32)])[None]
    got2, score2, _ = search(img.astype(np.uint8), centre, bank, radius)
    np.testing.assert_allclose(got2, got)

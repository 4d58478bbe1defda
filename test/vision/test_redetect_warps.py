"""The deformation-tolerant parts of the NCC search (vision.redetect): the affine warps of a template
against the closed form of a warped linear ramp and against a texture actually stretched; the Gaussian
prior on where the point is; ``interior`` refusing a best match that lies outside the window."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from wavy_triangulation.vision.lk_tracker import extract_templates
from wavy_triangulation.vision.redetect import search, warped

W, H = 320, 240
UNIT = [(i, k, g) for i, k in ((0, 0), (1, 1), (0, 1), (1, 0)) for g in (1.0, -1.0)]


def _texture(seed: int = 0, blur: float = 1.5) -> np.ndarray:
    img = cv2.GaussianBlur(np.random.default_rng(seed).uniform(0, 1, (H, W)).astype(np.float32), (0, 0), blur)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


@pytest.mark.parametrize('amount', [0.1, 0.3])
def test_each_warp_of_a_linear_ramp_is_the_ramp_at_the_warped_coordinates(amount: float) -> None:
    # bilinear interpolation of a linear function is exact: out(x) = T(c + W (x - c)) wherever that is inside
    ys, xs = np.mgrid[0:11, 0:11].astype(float)
    ramp = 2.0 * xs - 0.7 * ys + 5.0
    out = warped(ramp[None].astype(np.float32), amount)
    assert out.shape == (1, 8, 11, 11) and out.dtype == np.float32
    for j, (i, k, g) in enumerate(UNIT):
        w = np.eye(2)
        w[i, k] += g * amount
        src = (np.stack([xs, ys], axis=-1) - 5.0) @ w.T + 5.0
        inside = ((src >= 0) & (src <= 10)).all(axis=-1)
        expected = 2.0 * src[..., 0] - 0.7 * src[..., 1] + 5.0
        assert inside.mean() > 0.6
        np.testing.assert_allclose(out[0, j][inside], expected[inside], atol=1e-4)
        # outside, the border is replicated: the value of the clamped coordinate
        clamped = np.clip(src, 0, 10)
        np.testing.assert_allclose(out[0, j][~inside], (2.0 * clamped[..., 0] - 0.7 * clamped[..., 1] + 5.0)[~inside],
                                   atol=1e-4)


def test_warps_of_nothing_and_bad_input() -> None:
    assert warped(np.zeros((0, 11, 11), np.float32), 0.2).shape == (0, 8, 11, 11)
    np.testing.assert_allclose(warped(np.full((2, 7, 7), 3.0, np.float32), 0.2), 3.0, atol=1e-5)
    with pytest.raises(ValueError, match='shape'):
        warped(np.zeros((11, 11), np.float32), 0.2)
    with pytest.raises(ValueError, match='amount'):
        warped(np.zeros((1, 11, 11), np.float32), 1.5)


def test_a_stretched_patch_is_matched_better_by_the_warped_templates() -> None:
    # the image stretched by 30 % along x about each point (what refraction does to a patch): the best of
    # the birth template and its warps matches it far better than the birth template alone
    img = _texture(1, blur=0.8)
    rng = np.random.default_rng(2)
    pts = np.stack([rng.uniform(60, W - 60, 30), rng.uniform(60, H - 60, 30)], axis=1).round()
    tpl = extract_templates(img, pts)
    plain, warps = [], []
    for p, t in zip(pts, tpl):
        m = np.float32([[1.3, 0, p[0] - 1.3 * p[0]], [0, 1, 0]])  # x' = p + 1.3 (x - p)
        stretched = cv2.warpAffine(img, m, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        _, s_plain, _ = search(stretched, p[None], t[None], np.array([3.0]))
        bank = np.concatenate([t[None, None], warped(t[None], 0.3)], axis=1)
        px, s_warp, _ = search(stretched, p[None], bank, np.array([3.0]))
        plain.append(s_plain[0])
        warps.append(s_warp[0])
        assert np.linalg.norm(px[0] - p) < 1.0
    # (1 - NCC: how unlike) at least three times smaller with the warps
    assert np.median(warps) > 0.9 and np.median(1 - np.array(plain)) > 3 * np.median(1 - np.array(warps)), \
        (np.median(plain), np.median(warps))


def test_the_prior_picks_the_copy_nearer_the_centre() -> None:
    # the same patch twice, 12 px either side of the centre but 4 and 8 px from it: equal NCC, so only the
    # prior can choose; with it the nearer copy wins and the other is the runner-up below it
    img = np.full((H, W), 128, np.uint8)
    patch = (_texture(3)[50:61, 50:61]).copy()
    img[95:106, 151:162] = patch   # centre (156, 100)
    img[95:106, 163:174] = patch   # centre (168, 100)
    tpl = patch.astype(np.float32)[None]
    centre = np.array([[160.0, 100.0]])
    px, score, runner = search(img, centre, tpl, np.array([12.0]), prior_sigma=np.array([4.0]), prior_weight=0.1)
    assert np.linalg.norm(px[0] - (156.0, 100.0)) < 0.5
    assert score[0] > runner[0] and score[0] == pytest.approx(1.0 - 0.05 * 1.0, abs=0.02)
    px, _, _ = search(img, np.array([[164.0, 100.0]]), tpl, np.array([12.0]), prior_sigma=np.array([4.0]),
                      prior_weight=0.1)
    assert np.linalg.norm(px[0] - (168.0, 100.0)) < 0.5


def test_interior_refuses_a_best_match_outside_the_window() -> None:
    img = _texture(4)
    rng = np.random.default_rng(5)
    pts = np.stack([rng.uniform(60, W - 60, 30), rng.uniform(60, H - 60, 30)], axis=1).round()
    tpl = extract_templates(img, pts)
    inside = pts + (2.0, -1.0)   # the point 2.2 px from the centre: found either way
    outside = pts + (9.0, 0.0)   # 9 px from the centre, the window +-6 px: the best lies outside
    px, score, _ = search(img, inside, tpl, np.full(30, 6.0), interior=True)
    assert (np.linalg.norm(px - pts, axis=1) < 0.3).all() and (score > 0.99).all()
    edge, _, _ = search(img, outside, tpl, np.full(30, 6.0))
    assert np.isfinite(edge).all()  # without interior: a match on the window's edge, 3 px off the point
    px, score, _ = search(img, outside, tpl, np.full(30, 6.0), interior=True)
    far = np.isfinite(px).all(axis=1)
    # what is still found is a local maximum of the texture's own NCC inside the window: never the edge
    assert far.mean() < 0.3 and (np.abs(px[far, 0] - outside[far, 0]) < 6.0).all()
    assert (score[~far] == -1.0).all()


def test_only_textured_templates_count_as_taken() -> None:
    from wavy_triangulation.vision.redetect import taken
    bank = np.zeros((2, 3, 11, 11), np.float32)  # two points, three looks each, none taken
    bank[0, 1] = _texture(6)[:11, :11]
    bank[1, 2] = 7.0  # flat: no NCC possible
    assert taken(bank).tolist() == [[False, True, False], [False, False, False]]
    assert taken(np.zeros((0, 2, 3, 11, 11), np.float32)).shape == (0, 2, 3)

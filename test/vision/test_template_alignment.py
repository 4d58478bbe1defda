"""Alignment to a template (inverse-compositional LK) and across views (LK from one image into another),
against known sub-pixel shifts of a smooth random texture."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from wavy_triangulation.vision.lk_tracker import AlignmentOperator, align, refine_to_templates, sample_patches


def _texture(seed: int = 0, shape: tuple[int, int] = (240, 320)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur((rng.random(shape) * 255).astype(np.uint8), (0, 0), 1.5).astype(np.float32)


def _shifted(img: np.ndarray, shift: tuple[float, float]) -> np.ndarray:
    """``img`` moved by ``shift`` (x, y) px: a feature at p is at p + shift (bicubic resampling)."""
    m = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
    return cv2.warpAffine(img, m, img.shape[::-1], flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


@pytest.fixture(scope='module')
def scene() -> dict:
    base = _texture()
    rng = np.random.default_rng(1)
    pts = rng.uniform(30, [290, 210], (200, 2))
    shift = (0.37, -0.61)
    moved = np.clip(_shifted(base, shift), 0, 255).astype(np.uint8)
    return {'templates': sample_patches(base, pts, 11), 'points': pts, 'image': moved, 'shift': np.array(shift),
            'rng': rng}


def test_templates_are_found_at_their_shift(scene: dict) -> None:
    start = scene['points'] + scene['shift'] + scene['rng'].uniform(-1.5, 1.5, scene['points'].shape)
    out, ok, sim = refine_to_templates(scene['image'], start, scene['templates'])
    assert ok.mean() > 0.95
    err = np.linalg.norm(out[ok] - (scene['points'][ok] + scene['shift']), axis=1)
    assert np.median(err) < 0.06 and np.percentile(err, 95) < 0.15  # (stops at steps < 0.05 px; 8-bit image)
    assert np.median(sim[ok]) > 0.98 and (sim[~ok] == -1).all()
    # more than the allowed shift away: not moved, not ok
    far, ok_far, _ = refine_to_templates(scene['image'], start, scene['templates'], max_shift_px=0.01)
    assert not ok_far[np.linalg.norm(out - start, axis=1) > 0.05].any()
    np.testing.assert_array_equal(far[~ok_far], start[~ok_far])


def test_gain_and_offset_do_not_move_the_result(scene: dict) -> None:
    start = scene['points'] + scene['shift'] + 0.8
    brighter = np.clip(0.6 * scene['image'].astype(np.float32) + 40, 0, 255).astype(np.uint8)
    a, ok_a, _ = refine_to_templates(scene['image'], start, scene['templates'])
    b, ok_b, _ = refine_to_templates(brighter, start, scene['templates'])
    both = ok_a & ok_b
    assert both.mean() > 0.9
    assert np.median(np.linalg.norm(a[both] - b[both], axis=1)) < 0.02  # (only 8-bit rounding differs)


def test_the_precomputed_operator_gives_the_same_result(scene: dict) -> None:
    start = scene['points'] + scene['shift'] - 0.7
    op = AlignmentOperator.of(scene['templates'])
    a = refine_to_templates(scene['image'], start, scene['templates'])
    b = refine_to_templates(scene['image'], start, op)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    rows = np.arange(0, len(start), 3)
    c = refine_to_templates(scene['image'], start[rows], op.take(rows))
    np.testing.assert_array_equal(c[0], a[0][rows])


def test_bad_rows_are_not_ok_and_bad_shapes_raise(scene: dict) -> None:
    tpl = scene['templates'][:4].copy()
    tpl[1] = 7.0  # flat: no gradient to align
    pts = scene['points'][:4].copy()
    pts[2] = np.nan
    out, ok, sim = refine_to_templates(scene['image'], pts, tpl)
    assert not ok[1] and not ok[2] and (sim[[1, 2]] == -1).all() and np.isnan(out[2]).all()
    _, ok_black, _ = refine_to_templates(np.zeros((4, 4), np.uint8), pts, tpl)  # not a usable image
    assert not ok_black.any()
    with pytest.raises(ValueError, match='templates'):
        refine_to_templates(scene['image'], pts, tpl[:3])
    with pytest.raises(ValueError, match='shape'):
        AlignmentOperator.of(tpl[:, :5])


def test_align_finds_a_patch_in_the_other_image() -> None:
    left = _texture(3)
    shift = (-12.4, 0.3)  # a disparity, and a little vertical offset
    right = np.clip(_shifted(left, shift), 0, 255).astype(np.uint8)
    left8 = np.clip(left, 0, 255).astype(np.uint8)
    rng = np.random.default_rng(4)
    pts = rng.uniform(40, [280, 200], (150, 2))
    guess = pts + shift + rng.uniform(-2, 2, pts.shape)
    out, ok = align(left8, right, pts, guess, max_shift_px=3.0, win_size=11)
    assert ok.mean() > 0.95
    err = np.linalg.norm(out[ok] - (pts[ok] + shift), axis=1)
    assert np.median(err) < 0.05
    # a guess too far for the allowed move is kept as it is
    out2, ok2 = align(left8, right, pts, guess + 6.0, max_shift_px=3.0, win_size=11)
    np.testing.assert_array_equal(out2[~ok2], (guess + 6.0)[~ok2])
    assert ok2.mean() < 0.5
    with pytest.raises(ValueError, match='same shape'):
        align(left8, right, pts, guess[:3])


def test_over_a_long_warped_sequence_alignment_does_not_drift() -> None:
    # 80 frames of one texture under a random affine jitter (a stand-in for refraction: the pixels move
    # 3 px and the patches shear ~1 %) and sensor noise: the truth of every point is the affine map of its first pixel
    base = _texture(5)
    rng = np.random.default_rng(6)
    pts0 = rng.uniform(50, [270, 190], (120, 2))
    templates = sample_patches(base, pts0, 11)
    from wavy_triangulation.vision.lk_tracker import TrackerParams, track
    params = TrackerParams(win_size=11, max_level=3)
    prev = np.clip(base, 0, 255).astype(np.uint8)
    chained, anchored = pts0.copy(), pts0.copy()
    alive = np.ones(len(pts0), bool)
    for _ in range(80):
        a = np.eye(2) + rng.normal(0, 0.01, (2, 2))
        t = rng.normal(0, 3.0, 2)
        m = np.hstack([a, t[:, None]]).astype(np.float32)
        img = np.clip(cv2.warpAffine(base, m, base.shape[::-1], flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
                      + rng.normal(0, 4.0, base.shape), 0, 255).astype(np.uint8)  # and sensor noise
        truth = pts0 @ a.T + t
        c = track(prev, img, chained, params)
        d = track(prev, img, anchored, params)
        anchored, ok, _ = refine_to_templates(img, d.points, templates)
        alive &= c.ok & d.ok & ok
        chained, prev = c.points, img
    e_chain = np.linalg.norm(chained - truth, axis=1)[alive]
    e_anchor = np.linalg.norm(anchored - truth, axis=1)[alive]
    assert alive.mean() > 0.7, alive.mean()
    assert np.median(e_anchor) < 0.12, np.median(e_anchor)
    # (80 frames: 0.18 px chained, a random walk of the per-frame errors, against 0.08 aligned)
    assert np.median(e_chain) > 1.8 * np.median(e_anchor), (np.median(e_chain), np.median(e_anchor))

"""The NCC search around a prediction (vision.redetect.search) against known shifts: a textured image
moved by a known sub-pixel offset (cv2.warpAffine) is found where it went; windows that leave the
image, non-finite centres and flat templates give NaN; a periodic texture shows in the runner-up."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from wavy_triangulation.vision.lk_tracker import extract_templates
from wavy_triangulation.vision.redetect import search

W, H = 320, 240


def _texture(seed: int = 0, blur: float = 1.0) -> np.ndarray:
    """Blurred uniform noise (H, W) uint8: texture everywhere, no repeated pattern."""
    img = cv2.GaussianBlur(np.random.default_rng(seed).uniform(0, 1, (H, W)).astype(np.float32), (0, 0), blur)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _shift(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """The image content moved by (dx, dy) px: what was at p is at p + (dx, dy)."""
    return cv2.warpAffine(img, np.float32([[1, 0, dx], [0, 1, dy]]), (img.shape[1], img.shape[0]),
                          flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _points(rng: np.random.Generator, n: int, margin: float = 30.0) -> np.ndarray:
    return np.stack([rng.uniform(margin, W - margin, n), rng.uniform(margin, H - margin, n)], axis=1)


@pytest.mark.parametrize('offset', [(3.3, -2.7), (-5.75, 4.2), (0.5, 0.5), (0.25, -0.4), (0.0, 0.0)])
def test_a_sub_pixel_shift_is_found(offset: tuple[float, float]) -> None:
    rng = np.random.default_rng(1)
    img = _texture()
    pts = _points(rng, 200)  # sub-pixel centres: the template's centre convention is tested too
    tpl = extract_templates(img, pts)
    # searched around the old pixels (the "prediction"), the shift inside the window
    px, score, runner = search(_shift(img, *offset), pts, tpl, np.full(len(pts), 8.0))
    err = np.linalg.norm(px - (pts + offset), axis=1)
    assert np.isfinite(px).all()
    assert np.median(err) < 0.1 and np.percentile(err, 90) < 0.2 and err.max() < 0.5, np.percentile(err, [50, 90, 100])
    # the score is the NCC at the integer peak: up to half a pixel off on a fine texture
    assert np.median(score) > 0.95 and (score > 0.8).all() and (score <= 1.0 + 1e-6).all()
    assert np.median(score - runner) > 0.3  # nothing else in the window looks alike


def test_the_search_is_confined_to_the_window() -> None:
    rng = np.random.default_rng(2)
    img = _texture(1)
    pts = _points(rng, 50, margin=40.0)
    tpl = extract_templates(img, pts)
    moved = _shift(img, 12.0, 0.0)
    # a window of half-size 4 around the old pixel cannot reach the point 12 px away: whatever it
    # returns is inside the window and a poor match
    px, score, _ = search(moved, pts, tpl, np.full(len(pts), 4.0))
    assert (np.abs(px - pts) <= 4.5 + 1e-9).all() and np.median(score) < 0.7
    # centred on the right place it is found
    px, score, _ = search(moved, pts + [11.0, 1.0], tpl, np.full(len(pts), 4.0))
    assert np.median(np.linalg.norm(px - (pts + [12.0, 0.0]), axis=1)) < 0.1 and (score > 0.8).all()


def test_no_search_possible_gives_nan() -> None:
    img = _texture(2)
    good = np.array([[160.3, 120.7]])
    tpl = extract_templates(img, good)
    centres = np.array([
        [-40.0, 120.0],            # window entirely left of the image
        [160.0, H + 30.0],         # entirely below it
        [1.0, 120.0],              # so near the border that no template position with neighbours fits
        [np.nan, 120.0],           # no prediction
        [160.0, 120.0],            # a flat template (below)
        [160.0, 120.0],            # no radius
    ])
    tpls = np.repeat(tpl, len(centres), axis=0)
    tpls[4] = 77.0
    radius = np.array([5.0, 5.0, 1.0, 5.0, 5.0, np.nan])
    px, score, runner = search(img, centres, tpls, radius)
    assert np.isnan(px).all() and (score == -1).all() and (runner == -1).all()
    # a window that only partly leaves the image searches the part inside it
    near = np.array([[8.2, 120.4]])
    px, score, _ = search(_shift(img, 0.0, 0.0), near + [-6.0, 0.0], extract_templates(img, near), np.array([8.0]))
    assert np.linalg.norm(px - near) < 0.2 and score[0] > 0.9
    # nothing asked, nothing returned
    px, score, runner = search(img, np.zeros((0, 2)), np.zeros((0, 11, 11), np.float32), np.zeros(0))
    assert px.shape == (0, 2) and score.shape == runner.shape == (0,)


def test_a_periodic_texture_gives_a_runner_up_close_to_the_best() -> None:
    period = 7.0
    x = np.arange(W)[None, :].repeat(H, axis=0)
    y = np.arange(H)[:, None].repeat(W, axis=1)
    stripes = (127 + 100 * np.sin(2 * np.pi * x / period) + 20 * np.sin(2 * np.pi * y / 53.0)).astype(np.uint8)
    rng = np.random.default_rng(3)
    pts = _points(rng, 40, margin=40.0)
    tpl = extract_templates(stripes, pts)
    _, score, runner = search(_shift(stripes, 1.3, 0.0), pts, tpl, np.full(len(pts), 10.0))
    assert (score > 0.8).all()
    assert (score - runner < 0.05).all(), np.max(score - runner)  # another period along x looks the same
    # the same search on a non-repeating texture: the runner-up is far below
    img = _texture(3)
    tpl = extract_templates(img, pts)
    _, score, runner = search(_shift(img, 1.3, 0.0), pts, tpl, np.full(len(pts), 10.0))
    assert (score - runner > 0.1).all(), np.min(score - runner)

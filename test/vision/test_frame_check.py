"""Frame sanity checks: every bad-frame kind is named, good frames pass."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.vision.frame_check import FrameChecker, FrameCheckParams


@pytest.fixture
def good() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.integers(30, 220, (48, 64), dtype=np.uint8)


def test_good_frames_pass_and_each_problem_is_named(good: np.ndarray) -> None:
    fc = FrameChecker(2)
    assert fc.check(0, good, (64, 48)) is None
    assert 'blank' in fc.check(0, np.full_like(good, 128), (64, 48))
    assert 'black' in fc.check(0, np.where(np.arange(good.size).reshape(good.shape) % 500 == 0, 200, 0)
                                .astype(np.uint8), (64, 48))
    sat = good.copy()
    sat[:, :40] = 255
    assert 'saturated' in fc.check(0, sat, (64, 48))
    assert 'CameraInfo says 80x60' in fc.check(0, good, (80, 60))
    assert '8-bit grey' in fc.check(0, good.astype(np.float32), None)
    assert '8-bit grey' in fc.check(0, np.dstack([good] * 3), None)
    assert '8-bit grey' in fc.check(0, None, None)


def test_frozen_camera_is_per_view(good: np.ndarray) -> None:
    fc = FrameChecker(2)
    assert fc.check(0, good, None) is None
    assert fc.check(1, good.copy(), None) is None  # the other view may show the same picture
    assert 'frozen' in fc.check(0, good.copy(), None)
    assert fc.check(0, np.roll(good, 1, axis=1), None) is None
    fc.reset()
    assert fc.check(0, np.roll(good, 1, axis=1), None) is None


def test_parameters_are_validated() -> None:
    with pytest.raises(ValueError, match='max_dark_fraction'):
        FrameCheckParams(max_dark_fraction=0.0)
    with pytest.raises(ValueError, match='dark_level'):
        FrameCheckParams(dark_level=255, bright_level=250)

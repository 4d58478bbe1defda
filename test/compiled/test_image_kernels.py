"""compiled.image_kernels.grey_statistics against its reference vision.frame_check.grey_statistics_numpy (the
fractions exactly, the std to rounding), directly and through the ``frame_check.grey_statistics`` dispatcher; and
against images whose statistics are known."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from wavy_triangulation import compiled
from wavy_triangulation.compiled import image_kernels
from wavy_triangulation.vision import frame_check
from wavy_triangulation.vision.frame_check import SUBSAMPLE, FrameCheckParams, grey_statistics, grey_statistics_numpy

kernels = pytest.mark.skipif(not compiled.enabled(),
                             reason='compiled kernels off (extension not built or WAVY_TRIANGULATION_KERNELS=numpy)')


def _images() -> list[np.ndarray]:
    """A smoothed random 640 x 480 frame with saturated, black and at-threshold bands; sizes that are not
    multiples of the subsample step; 1 x 1; flat black and white; a non-contiguous view."""
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, (480, 640), dtype=np.uint8), (0, 0), 1.5)
    img[:100] = 255
    img[100:120] = 250
    img[120:140] = 8
    img[-50:] = 0
    return [img, rng.integers(0, 256, (481, 643), dtype=np.uint8), rng.integers(0, 256, (3, 5), dtype=np.uint8),
            np.full((1, 1), 9, np.uint8), np.zeros((8, 8), np.uint8), np.full((40, 30), 255, np.uint8),
            rng.integers(0, 256, (300, 200), dtype=np.uint8)[::3, 1::2]]


PARAMS = (FrameCheckParams(), FrameCheckParams(dark_level=0, bright_level=255), FrameCheckParams(dark_level=100,
                                                                                                 bright_level=101))


@kernels
def test_the_kernel_equals_the_reference() -> None:
    """``image_kernels.grey_statistics`` and the dispatcher against ``grey_statistics_numpy`` for each image and
    integer thresholds: the dark and bright fractions exactly, the std to 1e-12 relative."""
    for img in _images():
        for p in PARAMS:
            ref = grey_statistics_numpy(img, p)
            direct = image_kernels.grey_statistics(img, SUBSAMPLE, int(p.dark_level), int(p.bright_level))
            for got in (direct, grey_statistics(img, p)):
                assert got[:2] == ref[:2], (img.shape, p)
                np.testing.assert_allclose(got[2], ref[2], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('levels', [{'bright_level': 250.5}, {'dark_level': 8.0}, {'dark_level': True}])
def test_grey_levels_must_be_integers(levels: dict) -> None:
    """``FrameCheckParams``' grey levels are 8-bit integers: a fractional one (which the kernel would truncate and
    the reference compare as is) is refused with a message naming it."""
    with pytest.raises(ValueError, match=next(iter(levels))):
        FrameCheckParams(**levels)


def _statistics() -> list:
    """The dispatcher, and the kernel where it runs, as ``f(image, params)``."""
    calls = [grey_statistics]
    if compiled.enabled():
        calls.append(lambda img, p: image_kernels.grey_statistics(img, SUBSAMPLE, int(p.dark_level),
                                                                  int(p.bright_level)))
    return calls


def test_known_images_give_their_statistics() -> None:
    """On the subsample (every 4th row and column from the first): a left half black and right half white
    (by subsampled columns) gives 1/2, 1/2 and std 127.5; levels 0..15 repeated give the fractions of
    levels <= 8 and >= 250 and the std of 0..15; a flat image std 0; the full-resolution pixels between
    the subsampled ones do not count."""
    half = np.zeros((40, 64), np.uint8)
    half[:, 32:] = 255
    ramp = np.tile(np.arange(64, dtype=np.uint8) // 4, (12, 1))  # subsampled columns: levels 0..15
    hidden = np.full((16, 16), 128, np.uint8)
    hidden[1::4] = 0
    hidden[:, 2::4] = 255                                          # never on the subsample grid
    p = FrameCheckParams()
    for call in _statistics():
        assert call(half, p) == (0.5, 0.5, 127.5)
        dark, bright, std = call(ramp, p)
        assert (dark, bright) == (9 / 16, 0.0)
        np.testing.assert_allclose(std, np.std(np.arange(16.0)), rtol=1e-12)
        assert call(np.full((20, 20), 77, np.uint8), p) == (0.0, 0.0, 0.0)
        assert call(hidden, p) == (0.0, 0.0, 0.0)


def test_the_frame_checker_decides_as_with_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """``FrameChecker.check`` gives the same verdict with the kernel as with the reference (``compiled.enabled``
    patched to False) on black, saturated, blank and good frames."""
    img = _images()[0]
    frames = [np.zeros((480, 640), np.uint8), np.full((480, 640), 255, np.uint8), np.full((480, 640), 120, np.uint8),
              img, cv2.GaussianBlur(np.random.default_rng(5).integers(0, 256, (480, 640), dtype=np.uint8), (0, 0), 3)]
    verdicts = [frame_check.FrameChecker(1).check(0, f, (640, 480)) for f in frames]
    monkeypatch.setattr(compiled, 'enabled', lambda: False)
    assert [frame_check.FrameChecker(1).check(0, f, (640, 480)) for f in frames] == verdicts
    assert verdicts[-1] is None and all(v for v in verdicts[:3])

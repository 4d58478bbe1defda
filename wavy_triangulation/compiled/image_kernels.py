"""Grey-level statistics of a subsampled image in one compiled pass (``vision.frame_check``).

:func:`grey_statistics` is the kernel of ``FrameChecker``'s numpy statistics (its reference): the
fractions are the same counts; the standard deviation is the same two-pass float64 sum in another
order, equal to rounding.
"""
from __future__ import annotations

import math

import numpy as np

from . import kernel, warms


@kernel
def grey_statistics(image: np.ndarray, step: int, dark_level: int, bright_level: int
                    ) -> tuple[float, float, float]:
    """Over every ``step``-th row and column of ``image`` (H, W) uint8: the fraction of pixels at or below
    ``dark_level``, at or above ``bright_level``, and the grey levels' standard deviation."""
    h, w = image.shape
    rows, cols = (h + step - 1) // step, (w + step - 1) // step
    n = rows * cols
    dark, bright, total = 0, 0, 0.0
    for i in range(0, h, step):
        for j in range(0, w, step):
            g = image[i, j]
            dark += g <= dark_level
            bright += g >= bright_level
            total += g
    mean = total / n
    var = 0.0
    for i in range(0, h, step):
        for j in range(0, w, step):
            d = image[i, j] - mean
            var += d * d
    return dark / n, bright / n, math.sqrt(var / n)


@warms
def _warm() -> None:
    grey_statistics(np.zeros((4, 4), np.uint8), 2, 8, 250)

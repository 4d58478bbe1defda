"""Grey-level statistics of a subsampled image in one C pass (``vision.frame_check``).

:func:`grey_statistics` is the kernel of ``frame_check.grey_statistics_numpy`` (its reference): the
fractions are the same counts; the standard deviation is the same two-pass float64 sum in another
order, equal to rounding.
"""
from __future__ import annotations

import numpy as np

from . import extension


def grey_statistics(image: np.ndarray, step: int, dark_level: int, bright_level: int) -> tuple[float, float, float]:
    """Over every ``step``-th row and column of ``image`` (H, W) uint8: the fraction of pixels at or below
    ``dark_level``, at or above ``bright_level``, and the grey levels' standard deviation."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    return extension().grey_statistics(img, img.shape[0], img.shape[1], int(step), int(dark_level), int(bright_level))

"""Image sanity checks before a frame reaches the front end.

A frame that is blank, saturated, all black, of another size than its camera's
CameraInfo, undecodable, or identical to that camera's previous frame (a frozen
driver) must not create or move tracks. ``FrameChecker.check`` names the first
problem found in one short sentence; the caller reports it and skips the frame
for that view, keeping every track and estimate already made.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .. import compiled
from ..compiled import image_kernels


@dataclass(frozen=True)
class FrameCheckParams:
    """Thresholds on 8-bit grey levels (validated on construction)."""

    min_contrast: float = 2.0        # std of the grey levels below this = blank
    dark_level: int = 8              # a pixel at or below this is black
    bright_level: int = 250          # a pixel at or above this is saturated
    max_dark_fraction: float = 0.98
    max_saturated_fraction: float = 0.5
    frozen_tolerance: float = 0.0    # mean |difference| to the previous frame at or below this = frozen

    def __post_init__(self) -> None:
        for name in ('min_contrast', 'frozen_tolerance'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f'{name} must be a non-negative number, got {v!r}')
        for name in ('max_dark_fraction', 'max_saturated_fraction'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v <= 1):
                raise ValueError(f'{name} must be in (0, 1], got {v!r}')
        for name in ('dark_level', 'bright_level'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ValueError(f'{name} must be an integer grey level, got {v!r}')
        if not (0 <= self.dark_level < self.bright_level <= 255):
            raise ValueError(f'need 0 <= dark_level < bright_level <= 255, got {self.dark_level}, {self.bright_level}')


SUBSAMPLE = 4  # statistics on a 1/16 subsample: the decision does not need every pixel


def grey_statistics(image: np.ndarray, params: FrameCheckParams) -> tuple[float, float, float]:
    """The fractions of black and of saturated pixels and the grey-level std of ``image`` (H, W) uint8, on
    every ``SUBSAMPLE``-th row and column: by the compiled kernel where that runs, else
    :func:`grey_statistics_numpy`."""
    if compiled.enabled():
        return image_kernels.grey_statistics(image, SUBSAMPLE, int(params.dark_level), int(params.bright_level))
    return grey_statistics_numpy(image, params)


def grey_statistics_numpy(image: np.ndarray, params: FrameCheckParams) -> tuple[float, float, float]:
    """:func:`grey_statistics` in numpy (the reference of its kernel)."""
    small = image[::SUBSAMPLE, ::SUBSAMPLE]
    return (float(np.mean(small <= params.dark_level)), float(np.mean(small >= params.bright_level)),
            float(small.std()))


class FrameChecker:
    """Per-view checks; remembers each view's previous good frame to detect a frozen camera."""

    def __init__(self, n_views: int, params: FrameCheckParams = FrameCheckParams()) -> None:
        self.params = params
        self._previous: list[np.ndarray | None] = [None] * n_views

    def reset(self) -> None:
        self._previous = [None] * len(self._previous)

    def check(self, view: int, image: object, expected_size: tuple[int, int] | None) -> str | None:
        """None if ``image`` (H, W) uint8 is usable, else why not. ``expected_size`` is (width, height)."""
        p = self.params
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 2 or not image.size:
            got = f'{image.dtype} {image.shape}' if isinstance(image, np.ndarray) else type(image).__name__
            return f'not a non-empty 8-bit grey image (got {got})'
        h, w = image.shape
        if expected_size is not None and (w, h) != tuple(expected_size):
            return f'image is {w}x{h} but its CameraInfo says {expected_size[0]}x{expected_size[1]}'
        dark, bright, std = grey_statistics(image, p)
        if dark > p.max_dark_fraction:
            return f'black frame ({100 * dark:.0f}% of pixels at or below {p.dark_level})'
        if bright > p.max_saturated_fraction:
            return f'saturated frame ({100 * bright:.0f}% of pixels at or above {p.bright_level})'
        if std < p.min_contrast:
            return f'blank frame (grey-level std {std:.2f} < {p.min_contrast})'
        prev = self._previous[view]
        if prev is not None and prev.shape == image.shape:
            diff = cv2.norm(image, prev, cv2.NORM_L1) / image.size  # mean |difference|, in C
            if diff <= p.frozen_tolerance:
                return 'frozen camera (identical to its previous frame)'
        self._previous[view] = image
        return None

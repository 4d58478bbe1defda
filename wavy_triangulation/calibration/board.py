"""Checkerboard geometry and corner detection for calibration.

A board is given as ``COLSxROWS`` *squares* (what one counts on the printed board, and what
the simulator's ``checkerboard 10x8`` texture means) and the square side in metres. Its
inner corners, ``(COLS-1) x (ROWS-1)`` of them, are the calibration points: in the board
frame they lie on ``z = 0`` at ``(i s, j s)``, row-major from the first corner OpenCV
reports. OpenCV's classic detector is tried first, then the sector-based one
(``findChessboardCornersSB``, robust to blur and uneven light); either way the corners are
refined to the saddle point with ``cornerSubPix``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import ParameterError


class BoardError(ParameterError):
    """A malformed board description."""


@dataclass(frozen=True)
class Board:
    """A checkerboard of ``cols`` x ``rows`` squares of side ``square_m``."""

    cols: int
    rows: int
    square_m: float

    def __post_init__(self) -> None:
        if not (isinstance(self.cols, int) and isinstance(self.rows, int) and self.cols >= 3 and self.rows >= 3):
            raise BoardError(f'a board needs at least 3x3 squares, got {self.cols}x{self.rows}')
        if not (np.isfinite(self.square_m) and self.square_m > 0):
            raise BoardError(f'the square side must be a positive number of metres, got {self.square_m!r}')

    @classmethod
    def parse(cls, text: str, square_m: float) -> 'Board':
        """From ``'COLSxROWS'`` (squares), e.g. ``'10x8'``."""
        m = re.fullmatch(r'\s*(\d+)\s*[xX]\s*(\d+)\s*', str(text))
        if not m:
            raise BoardError(f"--board must look like COLSxROWS (squares, e.g. 10x8), got {text!r}")
        return cls(int(m.group(1)), int(m.group(2)), float(square_m))

    @property
    def pattern(self) -> tuple[int, int]:
        """Inner corners per row and per column, OpenCV's ``patternSize``."""
        return self.cols - 1, self.rows - 1

    @property
    def points(self) -> np.ndarray:
        """Inner corners (N, 3) in the board frame (m), z = 0, in OpenCV's corner order."""
        nx, ny = self.pattern
        j, i = np.mgrid[0:ny, 0:nx]
        return np.column_stack([i.ravel() * self.square_m, j.ravel() * self.square_m, np.zeros(nx * ny)])


def detect_corners(image: np.ndarray, board: Board) -> np.ndarray | None:
    """Sub-pixel inner corners (N, 2) of ``board`` in a grey uint8 ``image``, or None if not all found.

    The order matches :attr:`Board.points` from one end of the board; OpenCV may start from
    either end (a 180-degree turn of the labels): :func:`align_orders` makes cameras agree."""
    if not (isinstance(image, np.ndarray) and image.dtype == np.uint8 and image.ndim == 2 and image.size):
        return None
    pattern = board.pattern
    found, corners = cv2.findChessboardCorners(image, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                               | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:  # the sector detector finds boards the classic one misses (blur, uneven light)
        found, corners = cv2.findChessboardCornersSB(image, pattern, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            return None
    # saddle-point refinement: ~0.05 px on the simulator's boards, against ~0.25 px for the
    # sector detector's own estimate (test_board_and_intrinsics)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    corners = cv2.cornerSubPix(image, np.ascontiguousarray(corners, dtype=np.float32), (5, 5), (-1, -1), criteria)
    return np.asarray(corners, dtype=np.float64).reshape(-1, 2)


def align_orders(corners: list[np.ndarray | None]) -> list[np.ndarray | None]:
    """One view's corners per camera (N, 2) with every camera's labels turned to agree with the
    first camera that found the board: reversed where its first-to-last corner vector points
    against that camera's (cameras of a rig look the same way; a 180-degree turn of the labels
    flips the vector). Correspondences and composed board poses depend on it."""
    ref = next((c for c in corners if c is not None), None)
    if ref is None:
        return list(corners)
    span = ref[-1] - ref[0]
    return [None if c is None else (c[::-1].copy() if (c[-1] - c[0]) @ span < 0.0 else c) for c in corners]

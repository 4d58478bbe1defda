"""The one exception of the calibration package."""
from __future__ import annotations

from ..errors import InputError


class CalibrationError(InputError):
    """Calibration input or configuration that cannot give an answer.

    The message is one line naming the cause: too few correspondences, NaN or
    badly shaped input, rays that are not unit vectors, a degenerate
    configuration (coplanar or collinear points, rays along the axis), or a
    RANSAC run without consensus.
    """

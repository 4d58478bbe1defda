"""The package's errors: one root, a few kinds.

Every error the package raises on purpose -- bad settings, unusable input, a geometry that
cannot be built, an output that cannot be written -- is a :class:`WavyError`, with a message
of one line naming what is wrong. The entry points (``cli``, the node's ``main``) catch
``WavyError`` -- and ``cli`` a library's ``OSError`` (a file rosbags or OpenCV could not open)
-- and nothing broader: anything else is a bug and gives a traceback.

Subpackages raise these kinds (or a subclass of one, defined next to the code that raises
it: ``bag.errors.BagTruncatedError``, ``calibration.errors.CalibrationError``, ...).
"""
from __future__ import annotations


class WavyError(Exception):
    """Root of every error the package raises on purpose; the message is one line."""


class ParameterError(WavyError):
    """A setting with a wrong type, value or name (a parameter file, a ROS parameter, an option);
    the message names the parameter."""


class InputError(WavyError):
    """Input data that cannot be used: a file, a bag, a message (the message says which and why)."""


class BagReadError(InputError):
    """A bag (or a part of it) that cannot be read."""


class ImageDecodeError(InputError):
    """An image message that cannot be turned into pixels."""


class GeometryError(WavyError):
    """A camera, housing or rig geometry that cannot be built or solved from the given values."""


class OutputError(WavyError):
    """An output that cannot be written where it was asked for (refused, or the file system failed)."""

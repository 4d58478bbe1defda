"""The bag layer's errors (``BagReadError`` from the package root, and its truncated case), and the helper that keeps its messages to one line."""
from __future__ import annotations

from ..errors import BagReadError

__all__ = ['BagReadError', 'BagTruncatedError', 'one_line']

_MAX_REASON = 240


class BagTruncatedError(BagReadError):
    """A storage file that breaks off: every message before the cut has been read."""


def one_line(exc: BaseException | str) -> str:
    """``exc`` as a single short line: its first non-empty line, prefixed by its type if it has no text."""
    text = exc if isinstance(exc, str) else str(exc)
    first = next((line.strip() for line in text.splitlines() if line.strip()), '')
    if not first and not isinstance(exc, str):
        first = type(exc).__name__
    elif not isinstance(exc, str) and not isinstance(exc, (ValueError, OSError)):
        first = f'{type(exc).__name__}: {first}'
    return first if len(first) <= _MAX_REASON else first[:_MAX_REASON - 3] + '...'

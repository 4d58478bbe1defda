"""Errors of ``replay-batch``: one line each, naming what is wrong."""
from __future__ import annotations

from ..errors import InputError


class BatchError(InputError):
    """A batch that cannot start: no bag found, a bad chunking, Ray missing or unreachable."""

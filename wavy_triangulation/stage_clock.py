"""Wall time per stage of one frame, in the thread that runs it (for ``timings_ms`` and ``replay --profile``).

A stage is timed with ``with clock('name'):``; a name met twice in a frame adds up. No ROS, no I/O: the
pipeline keeps one clock per frame and hands its ``ms`` on with the frame's estimates.
"""
from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager


class StageClock:
    """Milliseconds per stage name (``ms``), summed over the stages timed with :meth:`__call__`."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.ms[name] = self.ms.get(name, 0.0) + 1e3 * (time.perf_counter() - t0)

    def total(self, *names: str) -> float:
        """The sum of the stages ``names`` (0 for a stage not timed)."""
        return sum(self.ms.get(n, 0.0) for n in names)

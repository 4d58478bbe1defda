"""A dependency-free text progress bar on stderr, for long runs (simulate, statistics, replay)."""
from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """``with ProgressBar(total, 'label') as bar: ... bar.update()``; silent when ``enabled`` is False.

    Redraws at most 10 times a second and prints the rate and the remaining time."""

    def __init__(self, total: int, label: str, *, enabled: bool = True, stream: TextIO | None = None,
                 width: int = 30) -> None:
        self.total, self.label, self.enabled, self.width = max(int(total), 1), label, enabled, width
        self.stream = stream if stream is not None else sys.stderr
        self.done = 0
        self._start = self._last = time.perf_counter()

    def __enter__(self) -> 'ProgressBar':
        return self

    def __exit__(self, *exc: object) -> None:
        if self.enabled and self.done:
            self._draw()
            self.stream.write('\n')
            self.stream.flush()

    def update(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total)
        now = time.perf_counter()
        if self.enabled and (now - self._last > 0.1 or self.done == self.total):
            self._last = now
            self._draw()

    def _draw(self) -> None:
        elapsed = time.perf_counter() - self._start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        filled = int(self.width * self.done / self.total)
        self.stream.write(f'\r{self.label} [{"#" * filled}{"." * (self.width - filled)}] '
                          f'{self.done}/{self.total} {rate:.1f}/s, {eta:.0f} s left ')
        self.stream.flush()

"""A dependency-free text progress bar on stderr, for long runs (simulate, statistics, replay)."""
from __future__ import annotations

import sys
import time
from typing import TextIO

LINE_EVERY_FRACTION = 0.1  # not a terminal: one line per 10 % ...
LINE_EVERY_S = 10.0        # ... or every 10 s, whichever comes first


def _is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class ProgressBar:
    """``with ProgressBar(total, 'label') as bar: ... bar.update()``; silent when ``enabled`` is False.

    On a terminal it redraws one line in place at most 10 times a second, with the rate and the
    remaining time. Into a file or a pipe (a log) it writes a plain line every 10 % of the work or
    every 10 s instead, and a last one at the end: no carriage returns."""

    def __init__(self, total: int, label: str, *, enabled: bool = True, stream: TextIO | None = None,
                 width: int = 30) -> None:
        self.total, self.label, self.enabled, self.width = max(int(total), 1), label, enabled, width
        self.stream = stream if stream is not None else sys.stderr
        self.terminal = _is_terminal(self.stream)
        self.done = 0
        self._start = self._last = time.perf_counter()
        self._logged = 0  # work done at the last plain line

    def __enter__(self) -> 'ProgressBar':
        return self

    def __exit__(self, *exc: object) -> None:
        if not (self.enabled and self.done):
            return
        if self.terminal:
            self._draw()
            self.stream.write('\n')
        elif self._logged < self.done:
            self._line()
        self.stream.flush()

    def update(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total)
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.terminal:
            if now - self._last > 0.1 or self.done == self.total:
                self._last = now
                self._draw()
        elif (self.done - self._logged >= LINE_EVERY_FRACTION * self.total or now - self._last >= LINE_EVERY_S
              or self.done == self.total) and self.done > self._logged:
            self._last = now
            self._line()

    def _rate_eta(self) -> tuple[float, float]:
        elapsed = time.perf_counter() - self._start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        return rate, (self.total - self.done) / rate if rate > 0 else 0.0

    def _draw(self) -> None:
        rate, eta = self._rate_eta()
        filled = int(self.width * self.done / self.total)
        self.stream.write(f'\r{self.label} [{"#" * filled}{"." * (self.width - filled)}] '
                          f'{self.done}/{self.total} {rate:.1f}/s, {eta:.0f} s left ')
        self.stream.flush()

    def _line(self) -> None:
        rate, eta = self._rate_eta()
        self._logged = self.done
        self.stream.write(f'{self.label}: {self.done}/{self.total} ({100 * self.done / self.total:.0f} %), '
                          f'{rate:.1f}/s, {eta:.0f} s left\n')
        self.stream.flush()

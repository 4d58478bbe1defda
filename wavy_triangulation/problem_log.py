"""Per-frame problem lines on stderr, rate-limited per kind of problem.

A long run with a recurring problem (every frame black, one camera's images all corrupt) must
not bury the log: the first few lines of each kind are printed as they come, then one
``(+N similar)`` line for every ``every`` more of that kind, and :meth:`ProblemLog.finish`
prints one summary line per kind whose lines were held back. Lines of one kind differ only in
their numbers (stamps, sizes, counts).
"""
from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from typing import TextIO

_NUMBER = re.compile(r'\d+(?:\.\d+)?')


def problem_kind(line: str) -> str:
    """What a problem line says, without its numbers."""
    return _NUMBER.sub('#', line)


@dataclass
class _Kind:
    first: str
    first_at: str
    count: int = 0
    held: int = 0  # not printed since the last line of this kind


class ProblemLog:
    """``log.report(when, line)`` per problem, ``log.finish()`` at the end (module docstring)."""

    def __init__(self, prefix: str, *, stream: TextIO | None = None, first: int = 3, every: int = 100) -> None:
        if first < 1 or every < 1:
            raise ValueError(f'first and every must be >= 1, got {first} and {every}')
        self.prefix, self.first, self.every = prefix, first, every
        self.stream = stream if stream is not None else sys.stderr
        self.kinds: dict[str, _Kind] = {}

    @property
    def total(self) -> int:
        return sum(k.count for k in self.kinds.values())

    def report(self, when: str, line: str) -> None:
        kind = self.kinds.setdefault(problem_kind(line), _Kind(line, when))
        kind.count += 1
        if kind.count <= self.first:
            self._print(f'{when}: {line}')
            return
        kind.held += 1
        if kind.held >= self.every:
            self._print(f'{when}: {line} (+{kind.held - 1} similar since the last such line)')
            kind.held = 0

    def finish(self) -> None:
        """One line per kind that had lines held back: how many in all, and the first one."""
        for kind in self.kinds.values():
            if kind.count > self.first:
                self._print(f'{kind.count} frames in all with: {kind.first} (first at {kind.first_at})')

    def _print(self, text: str) -> None:
        print(f'{self.prefix}: {text}', file=self.stream, flush=True)

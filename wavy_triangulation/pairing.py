"""Approximate-time pairing of N camera streams (no ROS; the node and the replay share it).

Semantics follow message_filters' ApproximateTimeSynchronizer as far as a
per-stream time-ordered input allows: each stream has a bounded queue; a set is
emitted when the heads of all queues lie within ``slop`` of each other; otherwise
the oldest head can never be matched any more (every other stream has already
moved past it by more than the slop) and is dropped (counted). A stamp going
backwards on a stream (a looped bag, a restarted driver) clears every queue, is
counted, and pairing restarts from that message.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any


@dataclass
class PairingStats:
    emitted: int = 0
    dropped: int = 0
    overflowed: int = 0
    time_jumps: int = 0
    problems: list[str] = field(default_factory=list)  # one line each, for the caller to report and clear

    @property
    def last_problem(self) -> str | None:
        """The latest of ``problems`` (None when there is none)."""
        return self.problems[-1] if self.problems else None


@dataclass
class ApproximateTimePairer:
    """``add(view, stamp_ns, item)`` -> list of completed sets ``(stamps, items)`` (one entry per view)."""

    n_views: int
    slop_ns: int = 10_000_000
    queue_size: int = 10
    stats: PairingStats = field(default_factory=PairingStats)

    def __post_init__(self) -> None:
        if self.n_views < 1:
            raise ValueError(f'n_views must be >= 1, got {self.n_views}')
        if self.slop_ns < 0:
            raise ValueError(f'slop must be >= 0, got {self.slop_ns} ns')
        if self.queue_size < 1:
            raise ValueError(f'queue_size must be >= 1, got {self.queue_size}')
        self._queues: list[deque[tuple[int, Any]]] = [deque() for _ in range(self.n_views)]
        self._last: list[int | None] = [None] * self.n_views

    def reset(self) -> None:
        for q in self._queues:
            q.clear()
        self._last = [None] * self.n_views

    def add(self, view: int, stamp_ns: int, item: Any) -> list[tuple[list[int], list[Any]]]:
        if not 0 <= view < self.n_views:
            raise ValueError(f'view {view} out of range 0..{self.n_views - 1}')
        last = self._last[view]
        if last is not None and stamp_ns < last:
            self.stats.time_jumps += 1
            self.stats.problems.append(f'stamp went backwards on view {view} ({(last - stamp_ns) / 1e6:.1f} ms): '
                                       'pairing restarted')
            self.reset()
        self._last[view] = stamp_ns
        q = self._queues[view]
        q.append((stamp_ns, item))
        if len(q) > self.queue_size:
            q.popleft()
            self.stats.overflowed += 1
        out = []
        while all(self._queues):
            heads = [qq[0][0] for qq in self._queues]
            if max(heads) - min(heads) <= self.slop_ns:
                sets = [qq.popleft() for qq in self._queues]
                out.append(([s for s, _ in sets], [it for _, it in sets]))
                self.stats.emitted += 1
            else:
                oldest = heads.index(min(heads))
                self._queues[oldest].popleft()
                self.stats.dropped += 1
                self.stats.problems.append(f'view {oldest} frame at {min(heads) / 1e9:.3f} s has no partner within '
                                           f'{self.slop_ns / 1e6:g} ms: dropped')
        return out

"""Approximate-time pairing of N camera streams (no ROS; the frame assembler's).

Semantics follow message_filters' ApproximateTimeSynchronizer: each stream has a bounded
queue; a set is emitted when the heads of all queues lie within ``slop`` of each other;
otherwise the oldest head is dropped (counted) once it can no longer be matched: every
other stream has moved past it by more than ``slop`` plus the reordering allowance
(``slop`` again), so a partner that arrives a little out of order still finds it.

What real inputs do to the stamps, and what happens:

- a *duplicate* (the same stamp again on a stream: a bag written twice, a re-sent
  message) is dropped and counted;
- a message *out of order* within ``jump`` of the stream (two publishers on one topic, a
  transport that reorders) is put in its place in the queue, or, if its stream has already
  been paired past it, dropped as *late* and counted;
- a stamp more than ``jump`` away from the others (``jump_ns``, default 0.5 s) is held: a
  *stray* (an image stamped 0, or an hour ahead, among good ones) is dropped as soon as a
  message on the old timeline arrives; only when every stream has moved to the new time
  line (``CONFIRM`` messages each) is it a genuine jump: back (a looped bag, a restarted
  driver) clears the queues and counts a ``time_jump`` (the pipeline then restarts its
  tracks), ahead (a gap in the recording) just continues from the held messages.

Every drop is counted in :class:`PairingStats` and described in one line in
``stats.problems`` (numbers vary, the wording per kind does not), which the caller reports
and clears (:meth:`ApproximateTimePairer.take_problems`).
"""
from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from ..errors import ParameterError
from ..settings.table import default

MAX_PROBLEMS = 1000
DEFAULT_SLOP_NS = int(round(default('slop') * 1e9))
# beyond this a stamp is on another time line (a loop, a stray, a gap)
DEFAULT_JUMP_NS = int(round(default('time_jump') * 1e9))
CONFIRM = 2  # messages per stream on a new time line before a jump is believed


@dataclass
class PairingStats:
    """Counters since the pairer was made (they survive :meth:`ApproximateTimePairer.reset`)."""

    emitted: int = 0
    dropped: int = 0      # no partner within the slop
    overflowed: int = 0   # queue full
    time_jumps: int = 0   # genuine jumps back: pairing (and the tracks) restarted
    gaps: int = 0         # genuine jumps ahead
    duplicates: int = 0
    late: int = 0         # out of order beyond what could still be paired
    strays: int = 0       # single stamps far from the others
    problems: list[str] = field(default_factory=list)  # one line each, for the caller to report and clear

    @property
    def lost(self) -> int:
        """Images that went into no set, for whatever reason."""
        return self.dropped + self.overflowed + self.duplicates + self.late + self.strays


@dataclass
class ApproximateTimePairer:
    """``add(view, stamp_ns, item)`` -> list of completed sets ``(stamps, items)`` (one entry per view)."""

    n_views: int
    slop_ns: int = DEFAULT_SLOP_NS
    queue_size: int = default('queue_size')
    jump_ns: int = DEFAULT_JUMP_NS
    stats: PairingStats = field(default_factory=PairingStats)

    def __post_init__(self) -> None:
        if self.n_views < 1:
            raise ValueError(f'n_views must be >= 1, got {self.n_views}')
        if self.slop_ns < 0:
            raise ParameterError(f'slop must be >= 0, got {self.slop_ns} ns')
        if self.queue_size < 1:
            raise ParameterError(f'queue_size must be >= 1, got {self.queue_size}')
        if self.jump_ns <= self.slop_ns:
            raise ParameterError(f'jump ({self.jump_ns} ns) must be larger than the slop ({self.slop_ns} ns)')
        self._queues: list[deque[tuple[int, Any]]] = [deque() for _ in range(self.n_views)]
        self._last: list[int | None] = [None] * self.n_views      # newest stamp seen per stream
        self._paired: list[int | None] = [None] * self.n_views    # stream consumed up to here
        self._held: list[tuple[int, int, Any]] = []               # (view, stamp, item) on another time line

    def reset(self) -> None:
        """Forget every queued and held message (the counters stay)."""
        for q in self._queues:
            q.clear()
        self._last = [None] * self.n_views
        self._paired = [None] * self.n_views
        self._held = []

    def _say(self, line: str) -> None:
        problems = self.stats.problems
        problems.append(line)
        if len(problems) > MAX_PROBLEMS:  # a caller that never drains them must not grow without bound
            del problems[:len(problems) - MAX_PROBLEMS]

    def take_problems(self) -> list[str]:
        """The problem lines since the last call (and clear them)."""
        out, self.stats.problems = self.stats.problems, []
        return out

    # ------------------------------------------------------------ input
    def add(self, view: int, stamp_ns: int, item: Any) -> list[tuple[list[int], list[Any]]]:
        if not 0 <= view < self.n_views:
            raise ValueError(f'view {view} out of range 0..{self.n_views - 1}')
        stamp_ns = int(stamp_ns)
        known = [s for s in self._last if s is not None]
        reference = max(known) if known else None
        if reference is not None and abs(stamp_ns - reference) > self.jump_ns:
            return self._hold(view, stamp_ns, item, reference)
        if self._held:
            self._drop_held('a stray stamp')
        return self._accept(view, stamp_ns, item)

    def _accept(self, view: int, stamp_ns: int, item: Any) -> list[tuple[list[int], list[Any]]]:
        q, st = self._queues[view], self.stats
        if stamp_ns == self._last[view] or any(s == stamp_ns for s, _ in q):
            st.duplicates += 1
            self._say(f'view {view}: duplicate stamp {stamp_ns / 1e9:.3f} s: dropped')
            return []
        paired = self._paired[view]
        if paired is not None and stamp_ns <= paired:
            st.late += 1
            self._say(f'view {view}: frame at {stamp_ns / 1e9:.3f} s arrived after its time had been '
                               f'paired ({(paired - stamp_ns) / 1e6:.1f} ms late): dropped')
            return []
        last = self._last[view]
        if last is None or stamp_ns > last:
            q.append((stamp_ns, item))
            self._last[view] = stamp_ns
        else:  # out of order but still pairable: into its place
            pos = bisect.bisect([s for s, _ in q], stamp_ns)
            q.insert(pos, (stamp_ns, item))
        if len(q) > self.queue_size:
            s, _ = q.popleft()
            self._paired[view] = s
            st.overflowed += 1
            self._say(f'view {view}: pairing queue full (queue_size {self.queue_size}): '
                               f'frame at {s / 1e9:.3f} s dropped')
        return self._emit()

    def _emit(self) -> list[tuple[list[int], list[Any]]]:
        out = []
        while all(self._queues):
            heads = [q[0][0] for q in self._queues]
            if max(heads) - min(heads) <= self.slop_ns:
                sets = [q.popleft() for q in self._queues]
                self._paired = [s for s, _ in sets]
                out.append(([s for s, _ in sets], [it for _, it in sets]))
                self.stats.emitted += 1
                continue
            oldest = heads.index(min(heads))
            h = heads[oldest]
            # a partner can still come out of order until every other stream is past h + 2 slop
            if not all(self._last[v] > h + 2 * self.slop_ns for v in range(self.n_views) if v != oldest):
                break
            self._queues[oldest].popleft()
            self._paired[oldest] = h
            self.stats.dropped += 1
            self._say(f'view {oldest} frame at {h / 1e9:.3f} s has no partner within '
                                       f'{self.slop_ns / 1e6:g} ms: dropped')
        return out

    # ------------------------------------------------------------ other time lines
    def _hold(self, view: int, stamp_ns: int, item: Any, reference: int) -> list[tuple[list[int], list[Any]]]:
        if self._held and abs(stamp_ns - self._held[-1][1]) > self.jump_ns:
            self._drop_held('a stray stamp')  # not even the held ones agree
        self._held.append((view, stamp_ns, item))
        counts = [sum(1 for v, _, _ in self._held if v == w) for w in range(self.n_views)]
        if min(counts) < CONFIRM:
            return []
        held, self._held = self._held, []
        ahead = held[0][1] > reference
        shift = (held[0][1] - reference) / 1e9
        if ahead:
            self.stats.gaps += 1
            self._say(f'stamps jumped ahead by {shift:.3f} s on every camera: continuing there')
        else:
            self.stats.time_jumps += 1
            self._say(f'stamps went back by {-shift:.3f} s on every camera (a looped bag or a '
                                       'restarted driver): pairing restarted')
        dropped = sum(len(q) for q in self._queues)
        self.reset()
        if dropped:
            self.stats.dropped += dropped
        out = []
        for v, s, it in held:
            out += self._accept(v, s, it)
        return out

    def _drop_held(self, why: str) -> None:
        for v, s, _ in self._held:
            self.stats.strays += 1
            self._say(f'view {v}: frame stamped {s / 1e9:.3f} s, more than '
                                       f'{self.jump_ns / 1e9:g} s from the other frames, dropped ({why})')
        self._held = []

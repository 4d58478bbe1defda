"""Where a replay's time goes: the pipeline's stages per pair and each thread's CPU (``replay --profile``).

The stages are the ``timings_ms`` of each frame's estimates (``pipeline``, ``vision.front_end``: wall time
in the thread that runs the frame) plus the replay loop's own (waiting for the next frame, writing the
outputs). The CPU per thread is read from ``/proc/self/task`` (Linux; elsewhere only the process total,
``os.times``), so the threads that overlap the frame loop (bag reading and png decoding, the views'
tracking, the births) are seen too. Printed as one table, per pair.
"""
from __future__ import annotations

import os
import threading
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

_TICK = os.sysconf('SC_CLK_TCK') if hasattr(os, 'sysconf') else 100
# the stages in the order of a frame, each under the stage that contains it (depth); sums of others are left out
LAYOUT = (('input_wait', 0), ('pipeline', 0), ('follow', 1), ('check', 2), ('tracking', 2), ('stereo', 2),
          ('landmarks', 1), ('redetection', 1), ('births', 1), ('matching', 2), ('adopt_births', 1),
          ('shared_distortion', 1), ('accumulator', 1), ('feedback', 1), ('online_distortion', 1), ('write', 0))
SUMS = ('front_end', 'estimation')


def thread_cpu_s() -> dict[str, float]:
    """CPU seconds (user + system) so far of each live thread of this process, by thread name (threads of
    one name summed); {} where ``/proc`` has no per-thread statistics."""
    names = {t.native_id: t.name for t in threading.enumerate() if t.native_id is not None}
    out: dict[str, float] = defaultdict(float)
    try:
        tasks = list(Path('/proc/self/task').iterdir())
    except OSError:
        return {}
    for task in tasks:
        try:
            stat = (task / 'stat').read_text()
        except OSError:  # the thread ended meanwhile
            continue
        fields = stat[stat.rindex(')') + 2:].split()
        name = names.get(int(task.name), 'other')
        name = name.split('_')[0] if name.startswith(('lk_', 'births_')) else name  # a pool's threads as one
        out[name] += (int(fields[11]) + int(fields[12])) / _TICK
    return dict(out)


def process_cpu_s() -> float:
    """CPU seconds (user + system) of this process so far, every thread, ended ones too."""
    t = os.times()
    return t.user + t.system


@dataclass
class RunProfile:
    """Stage times summed over a run's pairs (``add``), and the CPU between ``start`` and ``stop``."""

    pairs: int = 0
    stage_ms: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    _cpu0: tuple[float, dict[str, float]] | None = None
    cpu_s: float = 0.0
    thread_s: dict[str, float] = field(default_factory=dict)

    def start(self) -> None:
        self._cpu0 = (process_cpu_s(), thread_cpu_s())

    def add(self, timings_ms: dict[str, float]) -> None:
        """One pair's stages (ms)."""
        self.pairs += 1
        for k, v in timings_ms.items():
            self.stage_ms[k] += v

    def stop(self) -> None:
        if self._cpu0 is None:
            raise RuntimeError('RunProfile.stop() before start()')
        cpu0, threads0 = self._cpu0
        self.cpu_s = process_cpu_s() - cpu0
        self.thread_s = {k: v - threads0.get(k, 0.0) for k, v in thread_cpu_s().items()}

    @property
    def stopped(self) -> bool:
        return self._cpu0 is not None and self.cpu_s > 0.0

    def table(self, elapsed_s: float) -> str:
        """The profile as text: wall ms per pair of each stage, then CPU ms per pair of each thread."""
        n = max(self.pairs, 1)
        lines = [f'profile over {self.pairs} pairs, {1e3 * elapsed_s / n:.1f} ms wall and '
                 f'{1e3 * self.cpu_s / n:.1f} ms CPU per pair ({self.cpu_s / max(elapsed_s, 1e-9):.2f} cores busy)',
                 'stage (wall, frame thread)        ms/pair']
        known = {k for k, _ in LAYOUT}
        rows = [(k, d) for k, d in LAYOUT if k in self.stage_ms] + \
            [(k, 1) for k in sorted(self.stage_ms) if k not in known and k not in SUMS]
        for k, d in rows:
            lines.append(f'  {"  " * d}{k:<{32 - 2 * d}s}{self.stage_ms[k] / n:8.2f}')
        lines.append('thread (CPU)                      ms/pair')
        for k, v in sorted(self.thread_s.items(), key=lambda kv: -kv[1]):
            lines.append(f'  {k:<32s}{1e3 * v / n:8.2f}')
        ended = self.cpu_s - sum(self.thread_s.values())
        if self.thread_s and ended > 0.0:  # e.g. the bag reading's, done before the last frame
            lines.append(f'  {"threads ended before the end":<32s}{1e3 * ended / n:8.2f}')
        return '\n'.join(lines)

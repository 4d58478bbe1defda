"""Shared output format of the benchmarks: the LAST stdout line is one JSON object."""
from __future__ import annotations

import json
import math
import time
from collections.abc import Callable


def best_time(fn: Callable[[], object], *, repeats: int = 5) -> float:
    """Best wall time of ``repeats`` calls (the least disturbed by a shared machine)."""
    best = float('inf')
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def emit(name: str, metrics: dict[str, float], targets: dict[str, tuple[float, str, float]]) -> None:
    """Print the benchmark's JSON line; ``targets`` maps name -> (value, op, goal)."""
    def num(v: float) -> float | None:  # JSON has no NaN: an undefined number is null
        v = float(v)
        return v if math.isfinite(v) else None

    payload = {
        'bench': name,
        'metrics': {k: num(v) for k, v in metrics.items()},
        'targets': {k: {'value': num(v), 'op': op, 'goal': float(g)} for k, (v, op, g) in targets.items()},
    }
    print(json.dumps(payload, allow_nan=False))

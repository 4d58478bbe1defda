"""Compiled hot paths: numba kernels (``nogil``, cached on disk) beside the numpy reference they replace.

The frame loop spends most of its CPU in numpy calls on a few hundred rows each, where the call
overhead, not the arithmetic, is the cost, and every one of them holds the GIL: the view threads'
patch work and the frame thread's estimation take turns instead of running side by side
(issue 18's profile). A kernel here does one such step in a single compiled loop without the GIL.

Each kernel has a numpy reference in the module that uses it (the function it replaces, kept and
tested against it: ``test/compiled/``). ``enabled()`` says which one runs: the kernels when numba
imports, unless ``WAVY_TRIANGULATION_KERNELS=numpy`` asks for the reference (a user checking a result,
a platform without numba wheels). The kernels compile on first use and are cached next to their
source (``__pycache__``; numba falls back to a user cache where that is not writable), so a process
after the first loads them in milliseconds.
"""
from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar('F', bound=Callable[..., Any])
ENV = 'WAVY_TRIANGULATION_KERNELS'

try:
    import numba as _numba
except ImportError:  # the reference runs: slower, same results to rounding
    _numba = None


_ENABLED = _numba is not None and os.environ.get(ENV, '').strip().lower() != 'numpy'


def enabled() -> bool:
    """Whether the compiled kernels run (numba imports and ``WAVY_TRIANGULATION_KERNELS`` is not ``numpy``)."""
    return _ENABLED


def kernel(fn: F) -> F:
    """``fn`` compiled in nopython mode, releasing the GIL, cached on disk; ``fn`` itself without numba
    (the kernel is then only called by the tests, which skip)."""
    if _numba is None:
        return fn
    return _numba.njit(nogil=True, cache=True, error_model='numpy')(fn)


_warm: list[Callable[[], object]] = []
_warming: list[object] = []


def warms(fn: Callable[[], object]) -> Callable[[], object]:
    """Register ``fn`` (calls a module's kernels on tiny inputs) for :func:`warm_up`."""
    _warm.append(fn)
    return fn


def warm_up() -> None:
    """Load (or compile) every kernel now, in a background thread: numba's first call in a process sets
    up its typing context (~0.4 s, once), which then overlaps the caller's first frame (its OpenCV work
    releases the GIL) instead of stalling it. Idempotent; nothing without numba."""
    if not _ENABLED or _warming:
        return
    import threading

    from . import (affine_kernels, image_kernels, information_kernels,  # noqa: F401  (their warm-ups)
                   patch_kernels, quadratic_kernels, shape_kernels)

    def run() -> None:
        for fn in _warm:
            fn()

    thread = threading.Thread(target=run, name='kernels', daemon=True)
    _warming.append(thread)
    thread.start()

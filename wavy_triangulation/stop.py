"""SIGINT and SIGTERM as a request to stop cleanly, for the long offline commands.

``cli.main`` turns SIGTERM into :class:`Terminated` (a ``KeyboardInterrupt``) so that every
``with`` block closes what it opened and the process exits 143 without a traceback, as it
exits 130 on Ctrl-C. Inside :class:`GracefulStop` (``replay``, ``simulate``) the first signal
only sets a flag: the loop finishes its current frame, closes its bag and exits 130 / 143;
a second signal stops at once (``KeyboardInterrupt`` / :class:`Terminated`).
"""
from __future__ import annotations

import importlib
import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType, TracebackType
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_code(signum: int) -> int:
    """The shell's exit status of a process stopped by ``signum`` (128 + signum)."""
    return 128 + int(signum)


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f'signal {signum}'


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM (see :func:`raise_on_sigterm`)."""

    signum = signal.SIGTERM


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated()


def raise_on_sigterm() -> None:
    """SIGTERM raises :class:`Terminated` from now on (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise_terminated)


class GracefulStop:
    """``with GracefulStop() as stop: for ...: ...; if stop.requested: break``."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    @property
    def exit_code(self) -> int:
        assert self.signum is not None
        return exit_code(self.signum)

    @property
    def name(self) -> str:
        return signal_name(self.signum) if self.signum is not None else ''

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is None:
            self.signum = signum
            return
        raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()

    def __enter__(self) -> 'GracefulStop':
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


def caused_by_interrupt(exc: BaseException) -> bool:
    """Was ``exc`` raised because of a KeyboardInterrupt (its cause or context, transitively)? A Ctrl-C
    inside a C extension's initialisation (rclpy's pybind11 module) surfaces as an ImportError so caused."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


def import_or_stop(prefix: str, modules: Sequence[str]) -> int | None:
    """Import ``modules`` with Ctrl-C and SIGTERM held until they are in; the exit code if one came then
    (said as ``<prefix>: stopped by <signal>`` on stderr), else None.

    rclpy's C extensions: a Ctrl-C inside an extension's initialisation can leave the interpreter set to kill
    itself with SIGINT at exit, whatever the command returns (a process killed by a signal, not exit 130)."""
    with GracefulStop() as early:
        for name in modules:
            importlib.import_module(name)
    if not early.requested:
        return None
    try:
        print(f'{prefix}: stopped by {early.name}', file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass  # stderr itself is gone: nothing to tell
    return early.exit_code

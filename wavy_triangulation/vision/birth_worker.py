"""Birth matching in a separate, low-priority process (the live node's asynchronous births).

In a background *thread* the matcher's numpy work (the refractive gate, the bounded-distortion
filter) competes for the GIL with the tracking of every frame it overlaps: on the 2-core
target those frames took 2-3x their normal time (bench/live_latency.py). In a process there
is no GIL to share, and at a lower scheduling priority (``nice``) it runs on what the frame
loop leaves idle. One worker serves every front end of the interpreter (a front end rebuilt
after a camera change does not start another); it is started on first use and stopped at exit.

The worker is ``python -m wavy_triangulation.vision.birth_worker`` talking pickles over its
stdin/stdout (length-prefixed), in a process group of its own and ignoring SIGINT (Ctrl-C is
for the caller, which stops it by closing its stdin), not ``multiprocessing``: that would re-import the caller's
``__main__`` in the child, which a user's unguarded script does not survive. Each job
carries its matcher (cameras and parameters, a few kB), so the worker keeps no state.
"""
from __future__ import annotations

import atexit
import itertools
import os
import pickle
import queue
import signal
import struct
import subprocess
import sys
import threading
from concurrent.futures import Future
from typing import TYPE_CHECKING, Any, BinaryIO

if TYPE_CHECKING:  # the worker imports only the standard library before it ignores SIGINT
    import numpy as np

    from .stereo_matcher import StereoMatcher

NICE = 10  # the worker's niceness increment: the frame loop always runs first
_HEADER = struct.Struct('<Q')


def _send(stream: BinaryIO, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def _receive(stream: BinaryIO) -> Any:
    head = stream.read(_HEADER.size)
    if len(head) < _HEADER.size:
        raise EOFError
    size = _HEADER.unpack(head)[0]
    data = stream.read(size)
    if len(data) < size:
        raise EOFError
    return pickle.loads(data)  # noqa: S301 - our own child process


class _Worker:
    def __init__(self) -> None:
        # a process group of its own: Ctrl-C in a terminal (SIGINT to the foreground group) is for
        # the caller, which stops the worker by closing its stdin
        self._proc = subprocess.Popen([sys.executable, '-m', __name__, str(NICE)], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, process_group=0)
        self._ids = itertools.count()
        self._pending: dict[int, Future] = {}
        self._lock = threading.Lock()
        self._outbox: queue.SimpleQueue = queue.SimpleQueue()  # writes never block the frame loop
        self._reader = threading.Thread(target=self._read, name='birth-worker-in', daemon=True)
        self._writer = threading.Thread(target=self._write, name='birth-worker-out', daemon=True)
        self._reader.start()
        self._writer.start()

    def submit(self, matcher: StereoMatcher, images: tuple[np.ndarray, ...], masks: tuple[Any, ...]) -> Future:
        future: Future = Future()
        with self._lock:
            job = next(self._ids)
            self._pending[job] = future
        self._outbox.put((job, matcher, images, masks))
        return future

    def _write(self) -> None:
        while True:
            item = self._outbox.get()
            if item is None:
                break
            try:
                _send(self._proc.stdin, item)  # type: ignore[arg-type]
            except (OSError, ValueError) as exc:
                with self._lock:
                    future = self._pending.pop(item[0], None)
                if future is not None:
                    future.set_exception(RuntimeError(f'the birth worker process is gone: {exc}'))
        try:
            self._proc.stdin.close()  # type: ignore[union-attr]  # the worker's loop ends at EOF
        except OSError:
            pass

    def _read(self) -> None:
        try:
            while True:
                job, ok, value = _receive(self._proc.stdout)  # type: ignore[arg-type]
                with self._lock:
                    future = self._pending.pop(job, None)
                if future is not None:
                    (future.set_result if ok else future.set_exception)(value)
        except (EOFError, OSError, pickle.UnpicklingError):
            pass
        with self._lock:
            left, self._pending = list(self._pending.values()), {}
        for future in left:
            future.set_exception(RuntimeError(f'the birth worker process exited (code {self._proc.poll()})'))

    def close(self) -> None:
        self._outbox.put(None)
        self._writer.join(timeout=5)
        try:
            self._proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._proc.kill()
        self._reader.join(timeout=5)


_lock = threading.Lock()
_worker: _Worker | None = None


def _get() -> _Worker:
    global _worker
    with _lock:
        if _worker is None or _worker._proc.poll() is not None:
            _worker = _Worker()
            atexit.register(shutdown)
        return _worker


def warm_up() -> Future:
    """Start the worker now (its imports take ~1 s): the first births then need not wait for them.

    The future resolves (to True) once the worker answers."""
    return _get().submit(None, (), ())  # type: ignore[arg-type]  # a ping


def submit(matcher: StereoMatcher, left: np.ndarray, right: np.ndarray, left_mask: np.ndarray | None = None,
           right_mask: np.ndarray | None = None) -> Future:
    """``matcher.match(left, right, ...)`` in the worker; a :class:`Future` of its StereoMatches."""
    return _get().submit(matcher, (left, right), (left_mask, right_mask))


def shutdown() -> None:
    """Stop the worker (at exit; a later :func:`submit` starts a new one)."""
    global _worker
    with _lock:
        worker, _worker = _worker, None
    if worker is not None:
        worker.close()


def _serve(nice: int) -> None:
    """The worker's loop: match every job read from stdin, answer on stdout, until EOF."""
    import cv2

    # what unpickling the first matcher would import (scipy, the geometry): ~1 s, spent before the ping's
    # answer, not on the first births
    from . import stereo_matcher  # noqa: F401

    out = sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing but answers on the pipe
    cv2.setNumThreads(1)  # one core's worth: the frame loop owns the others
    try:
        os.nice(nice)
    except OSError:
        pass
    while True:
        try:
            job, matcher, images, masks = _receive(sys.stdin.buffer)
        except EOFError:
            return
        (left, right), (lm, rm) = (images, masks) if matcher is not None else ((None, None), (None, None))
        try:
            result = (job, True, True if matcher is None else matcher.match(left, right, left_mask=lm, right_mask=rm))
        except Exception as exc:  # noqa: BLE001 - delivered to the caller's future
            result = (job, False, exc)
        _send(out, result)


def _main() -> None:
    """The worker process: SIGINT ignored (the caller decides, by closing stdin), a quiet exit."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        _serve(int(sys.argv[1]) if len(sys.argv) > 1 else NICE)
    except BrokenPipeError:  # the caller is gone
        os._exit(0)


if __name__ == '__main__':
    _main()

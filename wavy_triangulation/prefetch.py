"""Run an iterator in a background thread, a few items ahead (bag reading and image decoding
overlap the pipeline: OpenCV's png decoder releases the GIL)."""
from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar('T')
_END = object()


def prefetch(items: Iterable[T], depth: int = 4) -> Iterator[T]:
    """The items of ``items`` in order, produced up to ``depth`` ahead in a daemon thread.

    An exception raised by the source is re-raised here after the items before it, so a bag
    that breaks off still delivers everything up to the break. Closing the returned generator
    early (or leaving it by an exception) stops the thread at its next item and waits for it:
    no thread is left inside OpenCV when the interpreter exits (that aborts the process)."""
    if depth < 1:
        raise ValueError(f'depth must be >= 1, got {depth}')
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in items:
                while not stop.is_set():
                    try:
                        q.put((True, item), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put((True, _END))
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer, raised there
            q.put((False, exc))

    worker = threading.Thread(target=produce, name='prefetch', daemon=True)
    worker.start()
    try:
        while True:
            ok, item = q.get()
            if not ok:
                raise item
            if item is _END:
                return
            yield item
    finally:
        stop.set()
        while worker.is_alive():  # the producer may be blocked putting into the full queue
            try:
                q.get_nowait()
            except queue.Empty:
                pass
            worker.join(timeout=0.05)

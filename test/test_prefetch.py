"""prefetch keeps order, hands on the source's exception after the items before it, and stops early."""
from __future__ import annotations

import threading
import time

import pytest

from wavy_triangulation.prefetch import prefetch


def test_order_and_exceptions_after_the_good_items() -> None:
    assert list(prefetch(range(50), depth=3)) == list(range(50))

    def broken():
        yield from range(5)
        raise ValueError('bag breaks off here')

    got = []
    with pytest.raises(ValueError, match='breaks off'):
        for x in prefetch(broken()):
            got.append(x)
    assert got == list(range(5))
    with pytest.raises(ValueError, match='depth'):
        next(prefetch(range(3), depth=0))


def test_closing_early_stops_the_producer() -> None:
    produced = []

    def slow():
        for i in range(1000):
            produced.append(i)
            yield i

    gen = prefetch(slow(), depth=2)
    assert next(gen) == 0
    gen.close()
    time.sleep(0.3)
    n = len(produced)
    time.sleep(0.3)
    assert len(produced) == n < 10  # it stopped, a few items ahead at most
    assert not [t for t in threading.enumerate() if t.name == 'prefetch' and t.is_alive()]

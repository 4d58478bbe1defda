"""``stop.import_or_stop``: a Ctrl-C or SIGTERM during a command's imports is held until they are done, then
the command stops with one line and its exit code; without one, nothing is said."""
from __future__ import annotations

import os
import signal

import pytest

from wavy_triangulation import stop


@pytest.mark.parametrize('signum, code', [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_imports_is_held_then_stops(monkeypatch, capsys, signum: int, code: int) -> None:
    imported = []

    def slow(name: str) -> None:  # the signal comes in the middle of the imports; the rest still happen
        if not imported:
            os.kill(os.getpid(), signum)
        imported.append(name)

    monkeypatch.setattr(stop.importlib, 'import_module', slow)
    assert stop.import_or_stop('wavy-triangulation run', ['a', 'b']) == code
    assert imported == ['a', 'b']
    assert capsys.readouterr().err.strip().splitlines() == [f'wavy-triangulation run: stopped by {signal.Signals(signum).name}']


def test_without_a_signal_nothing_is_said(capsys) -> None:
    assert stop.import_or_stop('x', ['json']) is None and capsys.readouterr().err == ''

"""The progress bar: in place on a terminal, sparse plain lines into a log (issue 13 point 19)."""
from __future__ import annotations

import io

from wavy_triangulation.progress import ProgressBar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_a_line_every_tenth_and_no_carriage_returns() -> None:
    log = io.StringIO()
    with ProgressBar(1000, 'replay', stream=log) as bar:
        for _ in range(1000):
            bar.update()
    text = log.getvalue()
    assert '\r' not in text
    lines = text.splitlines()
    assert len(lines) == 10, lines  # 10 %, 20 %, ... 100 %, and no repeat at the end
    assert lines[0].startswith('replay: 100/1000 (10 %)') and lines[-1].startswith('replay: 1000/1000 (100 %)')


def test_a_log_of_a_stopped_run_ends_with_where_it_stopped() -> None:
    log = io.StringIO()
    with ProgressBar(1000, 'replay', stream=log) as bar:
        for _ in range(150):
            bar.update()
    assert log.getvalue().splitlines()[-1].startswith('replay: 150/1000 (15 %)')


def test_a_terminal_gets_the_bar_redrawn_in_place() -> None:
    term = _Terminal()
    with ProgressBar(5, 'sim', stream=term) as bar:
        for _ in range(5):
            bar.update()
    text = term.getvalue()
    assert text.startswith('\rsim [') and text.endswith('\n') and text.count('\n') == 1
    assert '5/5' in text


def test_disabled_writes_nothing() -> None:
    log = io.StringIO()
    with ProgressBar(10, 'x', stream=log, enabled=False) as bar:
        for _ in range(10):
            bar.update()
    assert log.getvalue() == ''

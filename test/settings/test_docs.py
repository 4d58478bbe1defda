"""docs/architecture.md's settings table is the one the settings table gives now."""
from __future__ import annotations

import pytest

from wavy_triangulation.settings.docs import BEGIN, DOC, END, settings_table_markdown, with_current_table
from wavy_triangulation.settings.table import PARAMETERS, Group


def test_the_doc_table_is_current() -> None:
    doc = DOC.read_text()
    assert doc == with_current_table(doc), (
        f'the settings table in {DOC} is not the current one: regenerate it with '
        '`python -m wavy_triangulation.settings.docs`')


def test_the_table_lists_every_parameter_once_with_its_range() -> None:
    rows = settings_table_markdown().splitlines()[2:]
    assert len(rows) == len(PARAMETERS)
    for row, p in zip(rows, PARAMETERS):
        cells = [c.strip() for c in row.strip('|').split(' | ')]
        assert cells[0] == (f'`<camera>.{p.name}`' if p.group is Group.CAMERA else f'`{p.name}`')
        assert cells[1] == p.kind.value and cells[4] == p.unit
        if p.low is not None:
            assert cells[3] == p.range_text()
    assert '| `max_tracks` | integer | `300` | [1, 5000] |' in settings_table_markdown()


def test_a_doc_without_the_markers_is_refused() -> None:
    with pytest.raises(ValueError, match='markers'):
        with_current_table('# no table here\n')
    assert BEGIN in with_current_table(f'a\n{BEGIN}\nold\n{END}\nb\n')

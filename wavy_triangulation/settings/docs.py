"""The settings table of ``docs/architecture.md``, generated from :mod:`.table` so it cannot drift.

``python -m wavy_triangulation.settings.docs`` rewrites the table in the doc (between the
``settings-table`` markers); a test fails when the doc's table is not the current one.
"""
from __future__ import annotations

import sys
from pathlib import Path

from .table import PARAMETERS, Change, Group, Parameter

BEGIN, END = '<!-- settings-table:begin -->', '<!-- settings-table:end -->'
DOC = Path(__file__).resolve().parents[2] / 'docs' / 'architecture.md'


def _default(p: Parameter) -> str:
    if p.default is None:
        return p.default_text or 'required'
    if isinstance(p.default, bool):
        return str(p.default).lower()
    if isinstance(p.default, str):
        return f"`'{p.default}'`" if p.default == '' else f'`{p.default}`'
    if isinstance(p.default, list):
        return '`[' + ', '.join(str(v) for v in p.default) + ']`'
    return f'`{p.default!r}`'


def _range(p: Parameter) -> str:
    if p.low is not None:
        return p.range_text()
    if p.choices:
        return ', '.join(p.choices)
    if p.length is not None:
        return f'{p.length} numbers'
    return 'a topic name' if p.topic else ''


_CHANGE = {Change.LIVE: 'applied at once', Change.REBUILD: 'tracks restart', Change.RESTART: 'at the next start'}


def settings_table_markdown() -> str:
    """Every parameter of the table as a Markdown table: name, type, default, range, unit, description."""
    lines = ['| parameter | type | default | range | unit | changed on a running node | description |',
             '|---|---|---|---|---|---|---|']
    for p in PARAMETERS:
        name = f'`<camera>.{p.name}`' if p.group is Group.CAMERA else f'`{p.name}`'
        text = p.description.replace('|', '\\|')
        change = 'read-only' if p.read_only else _CHANGE[p.on_change]
        lines.append(f'| {name} | {p.kind.value} | {_default(p)} | {_range(p)} | {p.unit} | {change} | {text} |')
    return '\n'.join(lines) + '\n'


def with_current_table(doc: str) -> str:
    """``doc`` with the text between the markers replaced by :func:`settings_table_markdown`."""
    head, sep, rest = doc.partition(BEGIN)
    _, sep2, tail = rest.partition(END)
    if not sep or not sep2:
        raise ValueError(f'the settings-table markers {BEGIN} ... {END} are not in the doc')
    return f'{head}{BEGIN}\n{settings_table_markdown()}{END}{tail}'


def main() -> int:
    DOC.write_text(with_current_table(DOC.read_text()))
    print(f'wrote the settings table into {DOC}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())

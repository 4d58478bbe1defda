"""YAML reading with libyaml when PyYAML has it (~9x faster than the pure-Python loader).

Parameter files and bag metadata are read at every start of a replay or node; the pure-Python
loader spent ~25 ms of a 30-frame replay on them.

Files from users or from bags go through :func:`checked_load` / :func:`read_checked`: before
anything is built from the text, its event stream is scanned and the file is refused (one
:class:`YamlRejected` line naming the file and the key) if it uses aliases, anchors or merge
keys (a 2 KB file of nested aliases expands to gigabytes wherever it is walked), is larger than
:attr:`YamlLimits.max_bytes`, or has a list or mapping longer than :attr:`YamlLimits.max_items`
or nested deeper than :attr:`YamlLimits.max_depth` (rcl's own parser hangs on a 50 MB list).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .errors import InputError

_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
_MERGE_TAG = 'tag:yaml.org,2002:merge'


class YamlRejected(InputError):
    """A YAML file refused before loading (too large, aliases, ...); the message names the file and key.

    A parameter file refused here is reported like any other unusable input file."""


@dataclass(frozen=True)
class YamlLimits:
    """What a checked YAML file may hold."""

    max_bytes: int = 1 << 20
    max_items: int = 10_000  # elements of one list, entries of one mapping
    max_depth: int = 64  # nested lists / mappings


PARAMETER_LIMITS = YamlLimits()
# rosbag2 metadata.yaml: a bag split into many files or with many topics is still far below these
METADATA_LIMITS = YamlLimits(max_bytes=16 << 20, max_items=100_000)


def safe_load(text: str) -> Any:
    """``yaml.safe_load`` (same result and errors: ``yaml.YAMLError``), with the C loader if available."""
    return yaml.load(text, Loader=_LOADER)  # noqa: S506 - a safe loader


def checked_load(text: str, source: str, limits: YamlLimits = PARAMETER_LIMITS) -> Any:
    """:func:`safe_load` of ``text`` after :func:`check_yaml` (YamlRejected, or yaml.YAMLError if not YAML)."""
    check_yaml(text, source, limits)
    return safe_load(text)


def read_checked(path: str | Path, limits: YamlLimits = PARAMETER_LIMITS) -> Any:
    """The checked YAML content of a file; the size is checked before the file is read whole.

    OSError (FileNotFoundError, ...) as raised, for the caller to name what the file is;
    YamlRejected; InputError naming the file for text that is not UTF-8; yaml.YAMLError for
    text that is not YAML."""
    path = Path(path)
    with path.open('rb') as stream:
        data = stream.read(limits.max_bytes + 1)
    if len(data) > limits.max_bytes:
        raise YamlRejected(f'{path}: larger than {_size(limits.max_bytes)}: refused')
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise InputError(f'{path}: not UTF-8 text (byte {exc.start})') from None
    return checked_load(text, str(path), limits)


def check_yaml(text: str, source: str, limits: YamlLimits = PARAMETER_LIMITS) -> None:
    """YamlRejected if ``text`` breaks ``limits`` or uses aliases, anchors or merge keys.

    Works on the parser's event stream, so nothing is composed or expanded; a syntax error is
    left to the loader (raised as yaml.YAMLError when it is met here)."""
    size = len(text.encode('utf-8', errors='replace')) if len(text) * 4 > limits.max_bytes else len(text)
    if size > limits.max_bytes:
        raise YamlRejected(f'{source}: larger than {_size(limits.max_bytes)}: refused')
    stack: list[_Container] = []
    for event in yaml.parse(text, Loader=_LOADER):
        if isinstance(event, (yaml.DocumentStartEvent, yaml.StreamStartEvent,
                              yaml.DocumentEndEvent, yaml.StreamEndEvent)):
            continue
        if isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            stack.pop()
            continue
        parent = stack[-1] if stack else None
        is_key = parent is not None and parent.kind == 'mapping' and parent.children % 2 == 0
        where = _path(stack, is_key)
        if isinstance(event, yaml.AliasEvent):
            raise YamlRejected(f'{source}: YAML alias *{event.anchor} at {_shown(where)}: aliases are not allowed')
        if event.anchor is not None:
            raise YamlRejected(f'{source}: YAML anchor &{event.anchor} at {_shown(where)}: anchors are not allowed')
        if parent is not None:
            parent.children += 1
            items = parent.children if parent.kind == 'sequence' else (parent.children + 1) // 2
            if items > limits.max_items:
                what = 'list' if parent.kind == 'sequence' else 'mapping'
                raise YamlRejected(f'{source}: the {what} at {_shown(parent.path)} has more than '
                                   f'{limits.max_items} entries: refused')
        if isinstance(event, yaml.ScalarEvent):
            if is_key:
                if event.value == '<<' and event.implicit[0] or event.tag == _MERGE_TAG:
                    raise YamlRejected(f'{source}: YAML merge key << at {_shown(where)}: merge keys are not allowed')
                parent.key = event.value
            continue
        if is_key:
            parent.key = '?'  # a complex (non-scalar) key
        if len(stack) >= limits.max_depth:
            raise YamlRejected(f'{source}: nested deeper than {limits.max_depth} levels at {_shown(where)}: '
                               'refused')
        kind = 'sequence' if isinstance(event, yaml.SequenceStartEvent) else 'mapping'
        stack.append(_Container(kind, where))


@dataclass
class _Container:
    kind: str  # 'sequence' or 'mapping'
    path: str  # where it is ('' at the top level)
    children: int = 0  # nodes seen so far (a mapping's keys and values both count)
    key: str = ''  # a mapping's latest key


def _path(stack: list[_Container], is_key: bool) -> str:
    """Where the next node goes: ``a.b[3]`` ('' at the top level); a key is placed in its mapping."""
    if not stack:
        return ''
    top = stack[-1]
    if top.kind == 'sequence':
        return f'{top.path}[{top.children}]'
    if is_key:
        return top.path
    return f'{top.path}.{top.key}' if top.path else str(top.key)


def _shown(path: str) -> str:
    text = path or 'the top level'
    return text if len(text) <= 120 else '...' + text[-117:]


def _size(n: int) -> str:
    return f'{n >> 20} MB' if n >= 1 << 20 and n % (1 << 20) == 0 else f'{n} bytes'


def yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML error in one line: what went wrong and where (``line L, column C``)."""
    if isinstance(exc, yaml.MarkedYAMLError) and exc.problem:
        mark = exc.problem_mark
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
        return f'{exc.problem}{where}'
    return next((line.strip() for line in str(exc).splitlines() if line.strip()), type(exc).__name__)

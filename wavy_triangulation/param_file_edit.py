"""Set parameters in the text of a ROS 2 parameter file, keeping everything else byte for byte.

A parameter file is the user's document: comments, key order, spacing and number formats
matter to them. Instead of loading and re-dumping it (which drops every comment), the value
of each parameter is replaced where it is written, found by the positions of PyYAML's node
graph. A parameter may be written nested (``left: {distortion: {covariance: ...}}`` in block
style), dotted (``left.distortion.covariance: ...``) or mixed, as ROS 2 accepts; one that is
absent is added as a new line ``<rest of the name>: <value>`` after the last entry of the
deepest block mapping on its path, at that mapping's indentation.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import yaml

from .errors import InputError
from .settings.parameter_file import node_key

Value = float | int | str | bool | Sequence[float]


@dataclass(frozen=True)
class _Edit:
    start: int
    end: int
    text: str


def set_parameters(text: str, values: Mapping[str, Value], *, node: str | None = None) -> str:
    """``text`` with each dotted parameter of ``values`` set in ``node``'s ``ros__parameters``.

    ``node`` None: ``/**`` if the file has it, else its only node. Raises InputError for a
    file that is not a mapping of nodes to ``ros__parameters``."""
    for name, value in values.items():
        text = _set_one(text, name, value, node)
    return text


def _set_one(text: str, name: str, value: Value, node: str | None) -> str:
    params = _parameters_node(yaml.compose(text, Loader=yaml.SafeLoader), node)
    flow = _flow(value)
    found = list(_find(params, name.split('.')))
    if found:
        for target in sorted(found, key=lambda n: n.start_mark.index, reverse=True):
            text = text[:target.start_mark.index] + flow + text[_end(target):]
        return text
    mapping, rest = _deepest_block_mapping(params, name.split('.'))
    if not mapping.value or mapping.flow_style:
        raise InputError(f'cannot add {name}: its ros__parameters are empty or in flow style')
    last = mapping.value[-1][1]
    line_end = text.find('\n', _end(last))
    newline = '\r\n' if '\r\n' in text else '\n'
    indent = ' ' * mapping.value[0][0].start_mark.column
    new_line = f'{indent}{".".join(rest)}: {flow}'
    if line_end < 0:  # the last line of a file without a final newline
        return text + newline + new_line
    if text[line_end - 1:line_end] == '\r':
        line_end -= 1
    return text[:line_end] + newline + new_line + text[line_end:]


def _parameters_node(root: yaml.Node | None, node: str | None) -> yaml.MappingNode:
    if not isinstance(root, yaml.MappingNode):
        raise InputError('expected a mapping of node names to ros__parameters')
    nodes = {}
    for key, value in root.value:
        if isinstance(value, yaml.MappingNode):
            for k, v in value.value:
                if k.value == 'ros__parameters' and isinstance(v, yaml.MappingNode):
                    nodes[key.value] = v
    return nodes[node_key(nodes, node)]  # the block every reader of the file picks


def _find(mapping: yaml.MappingNode, parts: list[str]) -> list[yaml.Node]:
    """Every value node written for the dotted name ``parts`` below ``mapping``."""
    out: list[yaml.Node] = []
    for key, value in mapping.value:
        kparts = str(key.value).split('.')
        if kparts == parts:
            out.append(value)
        elif parts[:len(kparts)] == kparts and isinstance(value, yaml.MappingNode):
            out += _find(value, parts[len(kparts):])
    return out


def _deepest_block_mapping(mapping: yaml.MappingNode, parts: list[str]) -> tuple[yaml.MappingNode, list[str]]:
    """The deepest non-empty block-style mapping on the path of ``parts`` and the rest of the name."""
    for key, value in mapping.value:
        kparts = str(key.value).split('.')
        if (len(kparts) < len(parts) and parts[:len(kparts)] == kparts and isinstance(value, yaml.MappingNode)
                and value.value and not value.flow_style):
            return _deepest_block_mapping(value, parts[len(kparts):])
    return mapping, parts


def _end(node: yaml.Node) -> int:
    """Where the text of ``node`` ends: a block collection's own end mark runs on over the
    comments and indentation that follow it, so its last leaf's end is used."""
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)) and not node.flow_style and node.value:
        last = node.value[-1]
        return _end(last[1] if isinstance(last, tuple) else last)
    return node.end_mark.index


def _flow(value: Value) -> str:
    """``value`` as one line of flow-style YAML."""
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_flow(v) for v in value) + ']'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, float)):
        return repr(float(value)) if isinstance(value, float) else str(int(value))
    return yaml.safe_dump(value, default_flow_style=True, width=1 << 30).removesuffix('\n...\n').strip()

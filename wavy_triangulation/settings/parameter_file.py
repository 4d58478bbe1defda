"""A ROS 2 parameter file (``<node>: ros__parameters: ...``) read into dotted parameter names.

Nested YAML mappings and dotted keys are equivalent, as in ROS 2. The file is checked by
:mod:`..yaml_io` before anything is built from it. Every problem is a
:class:`~wavy_triangulation.errors.ParameterError` of one line naming the file.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from .. import yaml_io
from ..errors import InputError, ParameterError


def flatten_parameters(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested mappings -> ROS 2 dotted parameter names.

    ParameterError for a mapping reached twice (YAML aliases share one object: walking them
    again and again is what turns a 2 KB file into gigabytes) or nested absurdly deep."""
    flat: dict[str, Any] = {}
    _flatten_into(flat, tree, prefix, set(), 0)
    return flat


def _flatten_into(flat: dict[str, Any], tree: Mapping[str, Any], prefix: str, seen: set[int], depth: int) -> None:
    if id(tree) in seen:
        raise ParameterError(f'parameter {prefix.rstrip(".") or "tree"}: the same mapping appears twice '
                             '(a YAML alias)')
    if depth > yaml_io.PARAMETER_LIMITS.max_depth:
        raise ParameterError(f'parameter {prefix.rstrip(".")}: nested deeper than '
                             f'{yaml_io.PARAMETER_LIMITS.max_depth} levels')
    seen.add(id(tree))
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            _flatten_into(flat, value, f'{name}.', seen, depth + 1)
        else:
            flat[name] = value


def read_parameter_file(path: str | Path, *, node_name: str | None = None) -> dict[str, Any]:
    """The dotted ``ros__parameters`` of ``node_name`` (or of the only node) in a YAML file.

    The file is refused (ParameterError naming it and the key) before anything is built from it
    if it is larger than 1 MB, uses YAML aliases, anchors or merge keys, or has a list longer
    than 10 000 elements (see :mod:`..yaml_io`): every command reads parameter files here, and
    ``run`` does before rcl parses the same file."""
    path = Path(path)
    try:
        doc = yaml_io.read_checked(path, yaml_io.PARAMETER_LIMITS)
    except FileNotFoundError:
        raise ParameterError(f'parameter file not found: {path}') from None
    except IsADirectoryError:
        raise ParameterError(f'{path}: is a directory, not a parameter file') from None
    except OSError as exc:
        raise ParameterError(f'{path}: cannot be read ({exc.strerror or exc})') from None
    except yaml.YAMLError as exc:
        raise ParameterError(f'{path}: not valid YAML ({yaml_io.yaml_problem(exc)})') from None
    except InputError as exc:  # yaml_io's refusals (aliases, sizes, not UTF-8) name the file already
        raise ParameterError(str(exc)) from None
    if not isinstance(doc, Mapping) or not doc:
        raise ParameterError(f'{path}: expected a mapping of node names to ros__parameters')
    nodes = {k: v for k, v in doc.items() if isinstance(v, Mapping) and 'ros__parameters' in v}
    try:
        key = node_key(nodes, node_name)
    except ParameterError as exc:
        raise ParameterError(f'{path}: {exc}') from None
    params = nodes[key]['ros__parameters']
    if not isinstance(params, Mapping):
        raise ParameterError(f'{path}: {key}.ros__parameters is not a mapping of parameters')
    try:
        flat = flatten_parameters(params)
        for name, value in flat.items():
            _refuse_mixed_list(name, value)
    except ParameterError as exc:
        raise ParameterError(f'{path}: {exc}') from None
    return flat


def _refuse_mixed_list(name: str, value: Any) -> None:
    """rcl refuses a list of integers and decimals mixed (``[-0.1, 0, 0]``: "Sequence should be of same
    type"); every reader refuses it here, in the same words, so the node and the commands agree."""
    if isinstance(value, list) and any(isinstance(v, float) for v in value) and \
            any(isinstance(v, int) and not isinstance(v, bool) for v in value):
        raise ParameterError(f'parameter {name} mixes integers and decimals ({value}), which ROS refuses: '
                             'write every number with a decimal point (0.0, not 0)')


def node_key(keys: Iterable[str], node_name: str | None) -> str:
    """The key of a parameter file's node blocks ``keys`` that holds ``node_name``'s parameters.

    ``node_name`` None: ``/**`` if there is one, else the only block. Otherwise the name itself, or
    a key rcl matches for that node in some namespace (``/name``, ``/**/name``, ``/ns/name``) if
    exactly one does. ParameterError naming what is there when none fits."""
    keys = list(keys)
    if node_name is None:
        if '/**' in keys or len(keys) == 1:
            return '/**' if '/**' in keys else keys[0]
        raise ParameterError(f'{len(keys)} nodes with ros__parameters; name one of '
                             f'{", ".join(sorted(keys)) or "(none)"}')
    if node_name in keys:
        return node_name
    base = node_name.rsplit('/', 1)[-1]
    matches = [k for k in keys if k.rsplit('/', 1)[-1] == base]
    if len(matches) == 1:
        return matches[0]
    raise ParameterError(f'no ros__parameters for node {node_name!r} (found {", ".join(sorted(keys)) or "none"})')

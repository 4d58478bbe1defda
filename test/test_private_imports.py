"""No module imports another module's private names: what is shared across modules is public.

Walks the import statements of every module of the package (ast, nothing is imported) and
fails on ``from x import _name``, ``from ._module import ...`` or ``import pkg._module`` where
the private thing belongs to another module. Dunder names (``__version__``) are public.
"""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / 'wavy_triangulation'


def _private(name: str) -> bool:
    return name.startswith('_') and not (name.startswith('__') and name.endswith('__'))


def private_imports(source: str) -> list[str]:
    """The private names and modules imported by a module's text (``'from .x import _y'`` lines)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            module = node.module or ''
            shown = '.' * node.level + module
            if any(_private(part) for part in module.split('.') if part):
                found.append(f'from {shown} import ...')
            found += [f'from {shown} import {a.name}' for a in node.names if _private(a.name)]
        elif isinstance(node, ast.Import):
            found += [f'import {a.name}' for a in node.names if any(_private(p) for p in a.name.split('.'))]
    return found


def test_the_walker_finds_private_imports() -> None:
    text = ('from .flat_interface import FlatInterface, _newton_step\nfrom ..geometry._checks import finite_array\n'
            'import os._private\nfrom .. import __version__\nfrom __future__ import annotations\n'
            'def f():\n    from .x import _hidden\n')
    assert private_imports(text) == ['from .flat_interface import _newton_step', 'from ..geometry._checks import ...',
                                     'import os._private', 'from .x import _hidden']


def test_no_module_imports_a_private_name_of_another() -> None:
    offenders = []
    for path in sorted(PACKAGE.rglob('*.py')):
        for line in private_imports(path.read_text(encoding='utf-8')):
            offenders.append(f'{path.relative_to(PACKAGE.parent)}: {line}')
    assert not offenders, 'private names imported across modules:\n' + '\n'.join(offenders)

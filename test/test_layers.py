"""The layers: the core never imports the wiring floors (bag/, ros/, commands/) nor ROS.

Walks every import statement (``ast``, so a lazy import inside a function counts too) of every
core module and of every package module the core reaches from it, transitively; an import of
``wavy_triangulation.bag``, ``.ros``, ``.commands`` or ``.batch``, or of rclpy or a ROS message package, is a
failure naming the chain of modules that leads to it.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PKG = REPO / 'wavy_triangulation'
CORE = ('compiled', 'geometry', 'estimation', 'vision', 'pipeline', 'settings', 'frames', 'outputs')
WIRING = ('wavy_triangulation.bag', 'wavy_triangulation.ros', 'wavy_triangulation.commands',
          'wavy_triangulation.batch')
ROS = ('rclpy', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'sensor_msgs', 'geometry_msgs',
       'visualization_msgs', 'diagnostic_msgs', 'std_srvs', 'nav_msgs')


def module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def module_path(name: str) -> Path | None:
    base = REPO.joinpath(*name.split('.'))
    for candidate in (base.with_suffix('.py'), base / '__init__.py'):
        if candidate.is_file():
            return candidate
    return None


def imports_of(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports (``from . import x`` gives ``pkg.x`` if a module)."""
    name = module_name(path)
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit('.', node.level - 1)[0] if node.level > 1 else package
                target = f'{base}.{node.module}' if node.module else base
            else:
                target = node.module or ''
            out.add(target)
            for alias in node.names:  # `from .pkg import module`
                if module_path(f'{target}.{alias.name}') is not None:
                    out.add(f'{target}.{alias.name}')
    return out


def core_modules() -> list[str]:
    names = []
    for part in CORE:
        path = module_path(f'wavy_triangulation.{part}')
        assert path is not None, f'core part {part} not found'
        files = sorted(path.parent.rglob('*.py')) if path.name == '__init__.py' else [path]
        names += [module_name(f) for f in files]
    return names


def forbidden_chain(start: str) -> list[str] | None:
    """The import chain from ``start`` to a wiring or ROS module, or None."""
    seen, stack = {start}, [[start]]
    while stack:
        chain = stack.pop()
        path = module_path(chain[-1])
        if path is None:
            continue
        for target in sorted(imports_of(path)):
            if target.startswith(WIRING) or target.split('.')[0] in ROS:
                return chain + [target]
            if target.startswith('wavy_triangulation') and target not in seen:
                seen.add(target)
                stack.append(chain + [target])
    return None


@pytest.mark.parametrize('module', core_modules())
def test_core_module_reaches_neither_the_wiring_floors_nor_ros(module: str) -> None:
    chain = forbidden_chain(module)
    assert chain is None, ' -> '.join(chain)


def test_the_walk_finds_a_forbidden_import() -> None:
    """The checker itself: the node reaches rclpy, the replay command the bag package."""
    assert forbidden_chain('wavy_triangulation.ros.node')[-1].split('.')[0] in ROS
    assert forbidden_chain('wavy_triangulation.commands.replay')[-1].startswith(WIRING)

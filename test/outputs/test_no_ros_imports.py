"""The output layer is core: none of its modules imports rclpy, bag/, ros/ or commands/."""
from __future__ import annotations

import ast
from pathlib import Path

import wavy_triangulation.outputs as outputs

FORBIDDEN = ('rclpy', 'wavy_triangulation.bag', 'wavy_triangulation.ros', 'wavy_triangulation.commands')


def _imports(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved against the package)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = 'wavy_triangulation.outputs'.rsplit('.', node.level - 1)[0] if node.level else ''
            module = '.'.join(p for p in (base, node.module or '') if p)
            names.update([module] if node.module else [f'{base}.{a.name}' for a in node.names])
    return names


def test_outputs_import_neither_rclpy_nor_bag_ros_or_commands() -> None:
    files = sorted(Path(outputs.__file__).parent.glob('*.py'))
    assert len(files) >= 5
    for path in files:
        bad = {n for n in _imports(path) if n.split('.')[0] == 'rclpy' or n.startswith(FORBIDDEN[1:])}
        assert not bad, f'{path.name} imports {sorted(bad)}'
    assert 'wavy_triangulation.pipeline' in _imports(Path(outputs.__file__).parent / 'encoders.py')

"""The settings module is core: it imports neither rclpy nor the package's ros/, commands/ or bag/."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

SETTINGS = Path(__file__).resolve().parents[2] / 'wavy_triangulation' / 'settings'
FORBIDDEN = ('rclpy', 'rcl_interfaces', 'wavy_triangulation.ros', 'wavy_triangulation.commands',
             'wavy_triangulation.bag')


def _imports(path: Path) -> set[str]:
    """Absolute names of the modules ``path`` imports (relative imports resolved from the package)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = 'wavy_triangulation.settings'.rsplit('.', node.level - 1)[0] if node.level else ''
            names.add(f'{base}.{node.module}' if base and node.module else base or node.module or '')
    return names


def test_no_settings_module_imports_ros_commands_or_bag() -> None:
    files = sorted(SETTINGS.glob('*.py'))
    assert len(files) >= 6
    for path in files:
        bad = {n for n in _imports(path) if n.startswith(FORBIDDEN)}
        assert not bad, f'{path.name} imports {bad}'


def test_loading_settings_loads_no_rclpy() -> None:
    code = ('import sys; from wavy_triangulation.settings.settings import load_settings; '
            "load_settings('config/pool_rig.yaml'); "
            "print(sorted(m for m in sys.modules if m.startswith(('rclpy', 'wavy_triangulation.ros', "
            "'wavy_triangulation.commands'))))")
    out = subprocess.run([sys.executable, '-c', code], cwd=SETTINGS.parents[1], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == '[]', out.stdout

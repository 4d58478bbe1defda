"""The console scripts (``wavy-triangulation``, ``triangulation_node``), failing in one line
when a dependency is not importable.

colcon installs the scripts with the Python that runs colcon: colcon in a venv of its own
makes them run with that venv's Python, which lacks numpy, rclpy and the rest of
requirements.txt. This module imports nothing but the standard library before the real entry
point, so that case ends in one line naming the missing module, the Python and the fix
instead of a traceback.
"""
from __future__ import annotations

import importlib
import sys

from .stop import caused_by_interrupt  # standard library only

_PACKAGE = __name__.partition('.')[0]


def wavy_triangulation() -> int:
    """``wavy-triangulation``: :func:`wavy_triangulation.cli.main`."""
    return _call('wavy-triangulation', f'{_PACKAGE}.cli')


def triangulation_node() -> int:
    """``triangulation_node``: :func:`wavy_triangulation.ros.node.main`."""
    return _call('triangulation_node', f'{_PACKAGE}.ros.node')


def _call(prog: str, module: str) -> int:
    try:
        return importlib.import_module(module).main() or 0
    except KeyboardInterrupt:  # Ctrl-C during the imports (about a second): a stop, not a crash
        return 130
    except ImportError as exc:
        # Ctrl-C inside a C extension's initialisation (rclpy's pybind11 module) reaches us as an
        # ImportError caused by the KeyboardInterrupt: a stop as well
        if caused_by_interrupt(exc):
            return 130
        if not isinstance(exc, ModuleNotFoundError):
            raise
        missing = (exc.name or '').partition('.')[0]
        if not missing or missing == _PACKAGE:
            raise  # a broken install of this package itself: not a dependency problem
        print(missing_dependency_message(prog, missing), file=sys.stderr)
        return 1


def missing_dependency_message(prog: str, module: str) -> str:
    """The one line for a dependency ``module`` that this Python cannot import."""
    return (f'{prog}: {module} is not importable by {sys.executable}: install requirements.txt into that Python '
            '(for a colcon build: run colcon with the Python that has them, e.g. from the project\'s venv; '
            'see README)')

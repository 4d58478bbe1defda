"""YAML reading with libyaml when PyYAML has it (~9x faster than the pure-Python loader).

Parameter files and bag metadata are read at every start of a replay or node; the pure-Python
loader spent ~25 ms of a 30-frame replay on them.
"""
from __future__ import annotations

from typing import Any

import yaml

_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def safe_load(text: str) -> Any:
    """``yaml.safe_load`` (same result and errors: ``yaml.YAMLError``), with the C loader if available."""
    return yaml.load(text, Loader=_LOADER)  # noqa: S506 - a safe loader

"""Shared test fixtures: paths to the repository, its bags and the shared external data."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXTERNAL = REPO.parent / 'shared' / 'external'


@pytest.fixture
def repo() -> Path:
    return REPO


@pytest.fixture
def external() -> Path:
    if not EXTERNAL.is_dir():
        pytest.skip(f'third-party test data not present at {EXTERNAL}')
    return EXTERNAL

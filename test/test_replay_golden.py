"""``replay`` of the shipped bags gives bit-identical estimates to the golden digests (``replay_digest``).

The digests were taken before the wiring floors were consolidated; points, boxes and track
pixels must come out byte for byte the same (a refactor that changes one bit fails here)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from replay_digest import BAGS, GOLDEN, replay_digests


@pytest.mark.parametrize('bag', BAGS)
def test_replay_estimates_are_bit_identical_to_the_golden_digests(bag: str, tmp_path: Path) -> None:
    golden = json.loads(GOLDEN.read_text())[bag]
    assert replay_digests(bag, tmp_path) == golden

"""``replay`` of the shipped bags gives bit-identical estimates to the golden digests (``replay_digest``).

The digests were taken before the wiring floors were consolidated; points, boxes and track
pixels must come out byte for byte the same as one recorded variant (one per kind of machine: numpy's
and OpenCV's SIMD kernels differ in the last bits between CPUs) -- a refactor that changes one bit
fails here."""
from __future__ import annotations

from pathlib import Path

import pytest

from replay_digest import BAGS, golden_variants, machine, replay_digests


@pytest.mark.parametrize('bag', BAGS)
def test_replay_estimates_are_bit_identical_to_the_golden_digests(bag: str, tmp_path: Path) -> None:
    got = replay_digests(bag, tmp_path)
    variants = golden_variants()
    assert any(v[bag] == got for v in variants), (
        f'{bag}: the replay digests {got} match none of the {len(variants)} recorded variants. On a kind of '
        f'machine none was recorded on ({machine()}), check the code on a recorded one and add this one '
        '(python test/replay_digest.py --add); a change meant to alter the estimates: --replace')


def test_the_variants_are_whole() -> None:
    variants = golden_variants()
    assert variants and all(set(v) == {'machine', *BAGS} for v in variants)

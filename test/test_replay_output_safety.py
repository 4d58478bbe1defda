"""`replay --output` and `simulate --output` never destroy what they did not write (issue 13 point 1)."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from wavy_triangulation.cli import main

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
POOL = REPO / 'bags' / 'pool'
TINY = REPO / 'test' / 'sim' / 'tiny_scenario.yaml'


def _replay(bag: Path | str, out: Path | str, *extra: str) -> int:
    return main(['replay', str(bag), '--params', str(PARAMS), '--output', str(out), '--quiet', *extra])


def _one_error_line(capsys: pytest.CaptureFixture[str], fragment: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and fragment in err and 'Traceback' not in err, err
    assert 'PosixPath' not in err
    return err


@pytest.fixture
def user_dir(tmp_path: Path) -> Path:
    d = tmp_path / 'results'
    d.mkdir()
    (d / 'thesis.tex').write_text('three years of work')
    return d


def test_a_users_directory_is_refused_and_kept(user_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for extra in ((), ('--overwrite',)):
        assert _replay(POOL, user_dir, *extra) == 2
        _one_error_line(capsys, 'not a bag written by wavy-triangulation')
    assert (user_dir / 'thesis.tex').read_text() == 'three years of work'
    assert sorted(p.name for p in user_dir.parent.iterdir()) == ['results']


def test_a_bad_input_leaves_the_output_untouched(user_dir: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    assert _replay(tmp_path / 'no_such_bag', user_dir) == 2
    _one_error_line(capsys, 'bag not found')
    bad_params = tmp_path / 'bad.yaml'
    bad_params.write_text((PARAMS.read_text()).replace('surface_height: 0.15', 'surface_height: deep'))
    assert main(['replay', str(POOL), '--params', str(bad_params), '--output', str(user_dir), '--quiet']) == 2
    _one_error_line(capsys, 'surface_height')
    assert (user_dir / 'thesis.tex').exists()


def test_the_input_bag_is_never_the_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / 'pool'
    shutil.copytree(POOL, bag)
    before = sorted(p.name for p in bag.iterdir())
    for inp, out in ((bag, bag), (bag / 'pool.mcap', bag), (bag, bag / 'out'), (bag, tmp_path)):
        assert _replay(inp, out, '--overwrite') == 2
        _one_error_line(capsys, 'input')
    assert sorted(p.name for p in bag.iterdir()) == before


def test_the_current_directory_is_refused(user_dir: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(user_dir)
    assert _replay(POOL, '.', '--overwrite') == 2
    _one_error_line(capsys, 'current directory')
    assert (user_dir / 'thesis.tex').exists()


def test_an_earlier_output_is_replaced_only_with_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'out'
    assert _replay(POOL, out) == 0
    first = (out / 'metadata.yaml').read_text()
    capsys.readouterr()
    assert _replay(POOL, out) == 2
    _one_error_line(capsys, '--overwrite')
    assert (out / 'metadata.yaml').read_text() == first
    assert _replay(POOL, out, '--overwrite') == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out']
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith('.')) == ['metadata.yaml', 'out.mcap']


def test_simulate_refuses_before_rendering_and_replaces_only_with_overwrite(
        user_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ['simulate', str(TINY), '--supersample', '1', '--quiet', '--output']
    assert main([*args, str(user_dir)]) == 2
    _one_error_line(capsys, 'not a bag written by wavy-triangulation')
    assert (user_dir / 'thesis.tex').exists()
    out = tmp_path / 'sim'
    assert main([*args, str(out)]) == 0
    capsys.readouterr()
    assert main([*args, str(out)]) == 2
    _one_error_line(capsys, '--overwrite')
    assert main([*args, str(out), '--overwrite']) == 0
    assert (out / 'ground_truth.json').is_file() and not (tmp_path / 'sim.partial').exists()

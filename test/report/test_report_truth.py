"""``report --truth``: a file that is not a sidecar, or the sidecar of another bag, is refused in one line (rc 2)."""
from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
POOL_TRUTH = REPO / 'bags' / 'pool' / 'ground_truth.json'
LAB_TRUTH = REPO / 'bags' / 'lab_tank' / 'ground_truth.json'


def _one_line_error(done: Any, *names: str) -> str:
    """The stderr of a refused command: rc 2, one line, no traceback or reprs, naming every one of ``names``."""
    err = done.stderr.strip()
    assert done.returncode == 2, (done.returncode, err)
    assert len(err.splitlines()) == 1 and err.startswith('wavy-triangulation report: error: '), err
    for bad in ('Traceback', 'np.float64', 'PosixPath', 'array('):
        assert bad not in err, err
    for name in names:
        assert name in err, (name, err)
    return err


def _pool_truth(change: Callable[[dict], None]) -> dict:
    data = json.loads(POOL_TRUTH.read_text())
    change(data)
    return data


def _write(path: Path, content: bytes | str | dict | list) -> Path:
    if isinstance(content, (dict, list)):
        content = json.dumps(content)
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


@pytest.mark.parametrize('content, what', [
    ([1, 2], 'a list'),
    ({}, 'lacks scenario'),
    (_pool_truth(lambda d: d.pop('fps')), 'lacks fps'),
    (_pool_truth(lambda d: d.update(frames='thirty')), "'frames' must be an integer, got a string"),
    (_pool_truth(lambda d: d.update(cameras={})), "'cameras' must be a list"),
    (_pool_truth(lambda d: d['cameras'][1].update(K=[[500, 0], [0, 1]])), 'cameras[1].K'),
    (_pool_truth(lambda d: d['scenario'].update(fps=-1)), 'scenario'),
    ('{"fps": 30,', 'not JSON'),
    (b'\x89PNG\r\n\x1a\n\xff\x00', 'not UTF-8'),
])
def test_a_file_that_is_not_a_sidecar_is_one_line_naming_it(pool_out: Path, tmp_path: Path, run_cli: Callable,
                                                            content: object, what: str) -> None:
    bad = _write(tmp_path / 'truth.json', content)  # type: ignore[arg-type]
    _one_line_error(run_cli('report', str(pool_out), '--truth', str(bad)), str(bad), what)


def test_a_missing_truth_file_is_named(pool_out: Path, tmp_path: Path, run_cli: Callable) -> None:
    _one_line_error(run_cli('report', str(pool_out), '--truth', str(tmp_path / 'nope.json')), 'nope.json')


def test_another_scenes_truth_is_refused_by_its_frames(pool_out: Path, run_cli: Callable) -> None:
    # same start and fps as the pool, but 20 frames: the pool output's last 10 clouds are not in it
    err = _one_line_error(run_cli('report', str(pool_out), '--truth', str(LAB_TRUTH)), str(LAB_TRUTH), str(pool_out),
                          'lab_tank', 'has 20')
    assert '30 frames' in err


def test_a_scene_that_does_not_explain_the_tracks_is_refused(pool_out: Path, tmp_path: Path,
                                                           run_cli: Callable) -> None:
    # the pool's truth, but its targets 25 cm higher: stamps and cameras agree, the scene does not
    def lift(d: dict) -> None:
        for t in d['scenario']['targets']:
            t['center'][2] += 0.25
    moved = _write(tmp_path / 'moved.json', _pool_truth(lift))
    _one_line_error(run_cli('report', str(pool_out), '--truth', str(moved)), str(moved), 'track births')


def test_the_lab_tanks_bag_is_refused_with_the_pools_truth(lab_out: Path, lab_out_with_inputs: Path,
                                                          run_cli: Callable) -> None:
    # its 20 frames lie on the pool truth's grid, and it carries no CameraInfo: the scene tells
    _one_line_error(run_cli('report', str(lab_out), '--truth', str(POOL_TRUTH)), 'scene (pool)', 'track births')
    # with its CameraInfo in the output, the cameras already differ (the pool's lens has distortion)
    _one_line_error(run_cli('report', str(lab_out_with_inputs), '--truth', str(POOL_TRUTH)),
                    '/stereo/left/camera_info', 'distortion')
    # its own truth matches (the pool's Sigma_x is far below the tank's, but the gates allow for an unconfirmed
    # prior: a few estimates are published and scored)
    done = run_cli('report', str(lab_out_with_inputs), '--truth', str(LAB_TRUTH))
    assert done.returncode == 0 and 'does not match' not in done.stderr, done.stderr
    assert 'estimates with a known true point' in done.stdout


@pytest.mark.parametrize('shift_ns, what', [(10_000_000, '10.0 ms off'), (33_333_333, "before the truth's first")])
def test_stamps_off_the_truths_frames_are_refused(pool_out: Path, tmp_path: Path, run_cli: Callable,
                                                  shift_ns: int, what: str) -> None:
    shifted = _write(tmp_path / 'shifted.json', _pool_truth(lambda d: d.update(start_ns=d['start_ns'] + shift_ns)))
    _one_line_error(run_cli('report', str(pool_out), '--truth', str(shifted)), str(shifted), what)


def test_the_right_truth_is_accepted_and_a_longer_one_noted(pool_out: Path, tmp_path: Path,
                                                            run_cli: Callable) -> None:
    done = run_cli('report', str(pool_out), '--truth', str(POOL_TRUTH))
    assert done.returncode == 0 and done.stderr == '', done.stderr
    assert '| 16 |' in done.stdout
    longer = _write(tmp_path / 'longer.json', _pool_truth(lambda d: d.update(frames=40)))
    done = run_cli('report', str(pool_out), '--truth', str(longer))
    assert done.returncode == 0, done.stderr
    assert 'covers 30 of the 40 frames' in done.stderr

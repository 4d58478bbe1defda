"""Every command reads the parameter file through the settings: the same bad value gives the same
one-line message (exit 2, no traceback) from ``replay`` and ``run``; ``replay`` honours
``use_pressure`` and ``pressure_topic``. (The files ``calibrate``, ``learn-distortion`` and
``simulate`` write are loaded through the settings by their own tests.)"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from replay_digest import digests
from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.settings.settings import load_settings

REPO = Path(__file__).resolve().parents[2]
POOL = REPO / 'config' / 'pool_rig.yaml'
INFO_BAG = REPO / 'bags' / 'pool_rig_info'


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, 'PYTHONPATH': str(REPO), 'ROS_DOMAIN_ID': '41',
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    return subprocess.run([sys.executable, '-m', 'wavy_triangulation.cli', *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)


def _with(tmp_path: Path, old: str, new: str) -> Path:
    text = POOL.read_text()
    assert old in text
    path = tmp_path / 'params.yaml'
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(('old', 'new', 'message'), [
    ('    frame_id: rig\n', '    frame_id: rig\n    max_tracks: 10000\n',
     'parameter max_tracks = 10000 is out of range [1, 5000]'),
    ('    frame_id: rig\n', '    frame_id: rig\n    queue_size: 500\n',
     'parameter queue_size = 500 is out of range [1, 100]'),
    ('index: 1.333\n', 'index: 2.5\n', 'parameter water.index = 2.5 is out of range [1.0, 2.0]'),
    ('surface_height:', 'surface_hieght:', 'parameter water.surface_hieght is not a parameter of '
     'wavy_triangulation (did you mean water.surface_height?)'),
], ids=['max_tracks', 'queue_size', 'water.index', 'typo'])
def test_replay_and_run_refuse_a_bad_value_in_the_same_words(tmp_path: Path, old: str, new: str,
                                                              message: str) -> None:
    path = _with(tmp_path, old, new)
    said = {}
    for command in (['replay', str(INFO_BAG), '--output', str(tmp_path / 'out'), '--quiet'], ['run']):
        proc = _cli(*command, '--params', str(path))
        lines = [line for line in proc.stderr.splitlines() if line.strip()]
        assert proc.returncode == 2 and len(lines) == 1 and 'Traceback' not in proc.stderr, proc.stderr
        prefix = f'wavy-triangulation {command[0]}: error: '
        assert lines[0].startswith(prefix), lines[0]
        said[command[0]] = lines[0].removeprefix(prefix)
    assert said['replay'] == said['run'] == f'{path}: {message}'
    assert not (tmp_path / 'out').exists()


# the pool bag's pressure sensor says the surface is at 0.15 m; the parameter says otherwise here
HIGHER = ('surface_height: 0.15 ', 'surface_height: 0.19 ')


def _params(tmp_path: Path, name: str, extra: str = '') -> Path:
    (tmp_path / name).mkdir()
    text = POOL.read_text().replace(*HIGHER).replace('    frame_id: rig\n', f'    frame_id: rig\n{extra}', 1)
    path = tmp_path / name / 'params.yaml'
    path.write_text(text)
    return path


def test_without_use_pressure_the_water_height_is_the_parameters(tmp_path: Path) -> None:
    settings = load_settings(_params(tmp_path, 'off', '    use_pressure: false\n'))
    rig = settings.rig
    assert settings.pressure_topic is None and rig.water.surface_height == 0.19
    with_pressure = list(stereo_frames(REPO / 'bags' / 'pool', rig))
    assert all(f.surface_height == pytest.approx(0.15, abs=1e-3) for f in with_pressure)
    frames = list(stereo_frames(REPO / 'bags' / 'pool', rig, pressure_topic=settings.pressure_topic))
    assert len(frames) == len(with_pressure) and all(f.surface_height is None for f in frames)


def _replay(tmp_path: Path, params: Path, notes: list[str] | None = None) -> dict:
    out = params.parent / 'out'
    proc = _cli('replay', str(REPO / 'bags' / 'pool'), '--params', str(params), '--output', str(out), '--quiet')
    assert proc.returncode == 0, proc.stderr
    if notes is not None:
        notes += [line for line in proc.stderr.splitlines() if 'note:' in line]
    return digests(out)


def test_replay_honours_use_pressure_and_pressure_topic(tmp_path: Path) -> None:
    """Pressure off and a pressure topic the bag does not have are the same replay (the parameter's
    height), and not the replay that reads the bag's pressure (another height)."""
    without = _replay(tmp_path, _params(tmp_path, 'off', '    use_pressure: false\n'))
    notes: list[str] = []
    other_topic = _replay(tmp_path, _params(tmp_path, 'elsewhere', '    pressure_topic: /no/such/topic\n'), notes)
    with_pressure = _replay(tmp_path, _params(tmp_path, 'pressure'), notes)
    assert without == other_topic
    # the missing topic is said, once, with the FluidPressure topic the bag has
    assert len(notes) == 1 and '/no/such/topic' in notes[0] and '/rig/pressure' in notes[0], notes
    assert without['/wavy_triangulation/points']['sha256'] != with_pressure['/wavy_triangulation/points']['sha256']

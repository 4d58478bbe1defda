"""One root for the package's errors: each kind is one line and exit 2; a bug is a traceback.

Each kind of :mod:`wavy_triangulation.errors` is provoked once through the console script
(``wavy-triangulation ...`` in a subprocess: what a user sees), and checked to be the kind
expected in-process. A genuine bug inside ``Pipeline.process`` (a ValueError or a
ZeroDivisionError of our own code) must not be reported as bad input: it propagates.
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation import errors
from wavy_triangulation.bag import read_messages
from wavy_triangulation.frames.image_decode import decode_image
from wavy_triangulation.bag.output_dir import plan_output
from wavy_triangulation.bag.writer import BagWriter
from wavy_triangulation.cli import main
from wavy_triangulation.commands.replay import image_topics
from wavy_triangulation.pipeline import Pipeline
from wavy_triangulation.settings.settings import load_settings
from wavy_triangulation.sim.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
POOL = REPO / 'bags' / 'pool'
TINY = REPO / 'test' / 'sim' / 'tiny_scenario.yaml'
LEFT = '/stereo/left/image_raw/compressed'


def _cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    script = Path(sys.executable).with_name('wavy-triangulation')
    command = [str(script)] if script.is_file() else [sys.executable, '-m', 'wavy_triangulation.cli']
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    return subprocess.run(command + [str(a) for a in args], capture_output=True, text=True, env=env, timeout=300)


def _one_error_line(result: subprocess.CompletedProcess[str], command: str, *words: str) -> str:
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    assert 'Traceback' not in result.stderr, result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if 'error:' in line]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f'wavy-triangulation {command}: error: '), lines[0]
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def _copy_bag(tmp_path: Path, name: str, change) -> Path:  # type: ignore[no-untyped-def]
    out = tmp_path / name
    with BagWriter(out) as bag:
        for it in read_messages(POOL):
            bag.write(it.topic, it.log_time_ns, change(it.topic, it.message))
    return out


def test_the_kinds_share_one_root_and_none_is_a_value_error() -> None:
    kinds = [errors.ParameterError, errors.InputError, errors.BagReadError, errors.ImageDecodeError,
             errors.GeometryError, errors.OutputError]
    for kind in kinds:
        assert issubclass(kind, errors.WavyError) and not issubclass(kind, ValueError), kind


def test_a_parameter_error(tmp_path: Path) -> None:
    result = _cli('simulate', TINY, '--output', tmp_path / 'out', '--frames', '0', '--quiet')
    _one_error_line(result, 'simulate', '--frames must be >= 1')
    params = tmp_path / 'bad.yaml'
    params.write_text(PARAMS.read_text().replace('index: 1.333', 'index: wet'))
    with pytest.raises(errors.ParameterError, match='water.index'):
        load_settings(params).rig


def test_an_input_error_a_bag_without_the_camera_topics(tmp_path: Path) -> None:
    params = tmp_path / 'elsewhere.yaml'
    params.write_text(PARAMS.read_text().replace('/stereo/left/', '/nowhere/left/'))
    result = _cli('replay', POOL, '--params', params, '--output', tmp_path / 'out', '--quiet')
    _one_error_line(result, 'replay', 'nothing to replay', '/nowhere/left/image_raw')
    assert not (tmp_path / 'out').exists()  # refused before the output was touched
    with pytest.raises(errors.InputError, match='nothing to replay'):
        image_topics(POOL, load_settings(params).rig)


def test_a_bag_read_error_a_truncated_bag(tmp_path: Path) -> None:
    cut = tmp_path / 'cut'
    shutil.copytree(POOL, cut)
    mcap = next(cut.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:6 << 20])
    result = _cli('replay', cut, '--params', PARAMS, '--output', tmp_path / 'out', '--quiet')
    _one_error_line(result, 'replay', 'input ended early after')
    with pytest.raises(errors.BagReadError):
        for _ in read_messages(cut):
            pass


def test_an_image_decode_error_every_left_image_broken(tmp_path: Path) -> None:
    broken = np.frombuffer(b'\x89PNG\r\n\x1a\nbroken', np.uint8)
    bad = _copy_bag(tmp_path, 'bad', lambda t, m: dataclasses.replace(m, data=broken) if t == LEFT else m)
    result = _cli('replay', bad, '--params', PARAMS, '--output', tmp_path / 'out', '--quiet')
    _one_error_line(result, 'replay', 'camera(s) left', 'decoded')
    message = next(it.message for it in read_messages(bad, topics=[LEFT]))
    with pytest.raises(errors.ImageDecodeError):
        decode_image(message)


def test_an_output_error_a_refused_output(tmp_path: Path) -> None:
    mine = tmp_path / 'notes'
    mine.mkdir()
    (mine / 'thesis.txt').write_text('not a bag')
    result = _cli('replay', POOL, '--params', PARAMS, '--output', mine, '--quiet')
    _one_error_line(result, 'replay', 'not a bag written by wavy-triangulation')
    assert (mine / 'thesis.txt').read_text() == 'not a bag'
    with pytest.raises(errors.OutputError):
        plan_output(mine)


def test_an_output_error_a_report_into_a_file(tmp_path: Path) -> None:
    """``report --output`` naming a file: one line naming it (before: "[Errno 17] File exists")."""
    out = tmp_path / 'out'
    assert _cli('replay', POOL, '--params', PARAMS, '--output', out, '--quiet').returncode == 0
    plain = tmp_path / 'plainfile'
    plain.write_text('mine')
    result = _cli('report', out, '--output', plain)
    _one_error_line(result, 'report', f'--output {plain}: cannot write the report there')
    assert plain.read_text() == 'mine'


def test_a_geometry_error_a_housing_index_below_one(tmp_path: Path) -> None:
    scenario = tmp_path / 'leaky.yaml'
    scenario.write_text(TINY.read_text().replace(
        'size: [160, 120]}', 'size: [160, 120], housing: {indices: [1.0, 0.5, 1.333]}}'))
    result = _cli('simulate', scenario, '--output', tmp_path / 'out', '--quiet')
    _one_error_line(result, 'simulate', 'leaky.yaml', 'indices', '>= 1')
    with pytest.raises(errors.GeometryError, match='leaky.yaml'):
        load_scenario(scenario)


@pytest.mark.parametrize('bug', [ValueError('a shape our own code got wrong'), ZeroDivisionError('division by zero')])
def test_a_bug_in_the_pipeline_gives_its_traceback(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str], bug: Exception) -> None:
    def broken(self: Pipeline, *args: object, **kwargs: object) -> None:
        raise bug

    monkeypatch.setattr(Pipeline, 'process', broken)
    with pytest.raises(type(bug), match=str(bug)):
        main(['replay', str(POOL), '--params', str(PARAMS), '--output', str(tmp_path / 'out'), '--quiet'])
    err = capsys.readouterr().err
    assert 'input ended early' not in err and 'error:' not in err, err


@pytest.mark.parametrize(('args', 'said'), [
    (['--fix-layers', '7', '--distances', '0.005', '0.008'], '--fix-layers 7: the port has layers 0 to 1'),
    (['--indices', '1', '0.5', '1.33'], '--indices / --distances: FlatPortHousing.indices must all be >= 1'),
    (['--surface-height', '200'], '--surface-height = 200.0 is out of range'),
    (['--indices', '1.0', '1.49', '2.5'], '--indices (the last, the water) = 2.5 is out of range'),
])
def test_calibrate_checks_the_port_before_reading_the_bag(tmp_path: Path, args: list[str], said: str) -> None:
    """A mistake in the port's arguments is one line at once, not after minutes of calibration (before:
    an IndexError traceback, or a misleading 'no feasible port' at the end)."""
    result = _cli('calibrate', REPO / 'bags' / 'checkerboard', '--board', '10x8', '--square', '0.03',
                  '--output', tmp_path / 'rig.yaml', *args)
    _one_error_line(result, 'calibrate', said)
    assert not (tmp_path / 'rig.yaml').exists()


def test_ctrl_c_inside_a_c_extension_import_is_a_stop(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    """A Ctrl-C while a command imports a C extension lazily (rclpy's pybind11 module in `run`) reaches
    main as an ImportError caused by the KeyboardInterrupt: one stop line and 130, as any Ctrl-C; an
    ImportError of another cause stays a bug (raised)."""
    from wavy_triangulation.commands import describe_rig

    def interrupted_import(args):  # what rpyutils.import_c_library raises then
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError('initialization failed') from exc

    monkeypatch.setattr(describe_rig, 'run', interrupted_import)
    assert main(['describe-rig', 'bags/pool', '--params', 'config/pool_rig.yaml']) == 130
    assert capsys.readouterr().err.strip() == 'wavy-triangulation describe-rig: stopped by SIGINT'

    def broken_import(args):
        raise ImportError('a real one')

    monkeypatch.setattr(describe_rig, 'run', broken_import)
    with pytest.raises(ImportError, match='a real one'):
        main(['describe-rig', 'bags/pool', '--params', 'config/pool_rig.yaml'])

"""The command line: help, the describe-rig demo on the shipped bag, one-line errors."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from wavy_triangulation.cli import main


def test_help_lists_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(['--help'])
    assert exc.value.code == 0
    assert 'describe-rig' in capsys.readouterr().out


def test_no_command_prints_help_and_fails(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert 'usage' in capsys.readouterr().out


def test_describe_rig_on_shipped_bag(repo: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(['describe-rig', str(repo / 'bags' / 'pool_rig_info'),
               '--params', str(repo / 'config' / 'pool_rig.yaml')])
    out = capsys.readouterr().out
    assert rc == 0
    assert 'water surface at z = 0.1500 m (from /rig/pressure)' in out
    assert '[left]' in out and '[right]' in out
    roundtrips = [float(x) for x in re.findall(r'(\d\.\d\de[-+]\d\d)\s*$', out, flags=re.M)]
    assert len(roundtrips) == 6 and max(roundtrips) < 1e-6


@pytest.mark.parametrize('args, fragment', [
    (['describe-rig', 'no/such/bag', '--params', 'config/pool_rig.yaml'], 'bag not found'),
    (['describe-rig', 'bags/pool_rig_info', '--params', 'no/such.yaml'], 'parameter file not found'),
    (['describe-rig', 'bags/pool_rig_info', '--params', 'config/pool_rig.yaml', '--heights', '0.1'],
     'not above the water surface'),
])
def test_bad_input_is_one_line(repo: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                               args: list[str], fragment: str) -> None:
    monkeypatch.chdir(repo)
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert fragment in err and len(err.splitlines()) == 1 and 'Traceback' not in err


def test_bad_params_value_is_one_line(repo: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    text = (repo / 'config' / 'pool_rig.yaml').read_text().replace('surface_height: 0.15', 'surface_height: deep')
    params = tmp_path / 'bad.yaml'
    params.write_text(text)
    assert main(['describe-rig', str(repo / 'bags' / 'pool_rig_info'), '--params', str(params)]) == 2
    err = capsys.readouterr().err.strip()
    assert 'water.surface_height' in err and len(err.splitlines()) == 1


def test_describe_rig_names_a_refused_camera_info(repo: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """describe-rig reads CameraInfo and pressure through the frame assembler: a camera whose every
    CameraInfo is refused (fx = 0) is named with the reason, in one line."""
    import dataclasses

    import numpy as np

    from wavy_triangulation.bag import read_messages
    from wavy_triangulation.bag.writer import BagWriter
    bag = tmp_path / 'no_left_lens'
    with BagWriter(bag) as out:
        for item in read_messages(repo / 'bags' / 'pool_rig_info'):
            msg = item.message
            if item.topic == '/stereo/left/camera_info':
                k = np.array(msg.k, dtype=np.float64)
                k[0] = 0.0
                msg = dataclasses.replace(msg, k=k)
            out.write(item.topic, item.log_time_ns, msg)
    assert main(['describe-rig', str(bag), '--params', str(repo / 'config' / 'pool_rig.yaml')]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'no valid CameraInfo for camera(s) left (/stereo/left/camera_info: refused' in err[0]
    assert 'fx must be > 0' in err[0], err


def test_a_command_imports_its_own_module_only() -> None:
    """``build_parser(only=...)`` (what ``main`` builds for the command given) imports that command's module and
    no other; with no command none; every command is still listed by name and help, and ``build_parser()``
    has every command's arguments."""
    import subprocess
    import sys
    code = ('import sys; from wavy_triangulation.cli import build_parser; p = build_parser(only={!r}); '
            "print(sorted(m for m in sys.modules if m.startswith('wavy_triangulation.commands.'))); "
            "print(p.format_help())")
    for only, want in (('replay-batch', ['wavy_triangulation.commands.replay_batch']), ('', [])):
        done = subprocess.run([sys.executable, '-c', code.format(only)], capture_output=True, text=True, timeout=60,
                              check=True)
        first, help_text = done.stdout.split('\n', 1)
        assert first == str(want)
        assert all(name in help_text for name in ('describe-rig', 'replay-batch', 'learn-distortion', 'calibrate'))
    from wavy_triangulation.cli import build_parser
    args = build_parser().parse_args(['replay', 'bag', '--params', 'p.yaml', '--output', 'out'])
    assert args.command == 'replay' and callable(args.handler)

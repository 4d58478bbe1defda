"""``replay`` with a pose source: the bag's Imu or Odometry is read, a missing one is noted once and each
frame's missing pose said once per run, in lines, never a traceback."""
from __future__ import annotations

from pathlib import Path

import pytest

from wavy_triangulation.cli import main
from wavy_triangulation.report.output_bag import read_output_bag

REPO = Path(__file__).resolve().parents[2]


def _params(tmp_path: Path, source: str) -> Path:
    text = (REPO / 'config' / 'pool_rig.yaml').read_text()
    anchor = '    frame_id: rig\n'
    assert anchor in text
    path = tmp_path / f'{source}.yaml'
    path.write_text(text.replace(anchor, anchor + f'    pose_source: {source}\n'))
    return path


def test_odometry_the_bag_lacks_is_noted_and_each_frame_s_missing_pose_said_once(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(['replay', str(REPO / 'bags' / 'pool'), '--params', str(_params(tmp_path, 'odometry')),
               '--output', str(tmp_path / 'out'), '--quiet'])
    err = capsys.readouterr().err
    assert rc in (0, 2) and 'Traceback' not in err  # 2: no frame measured (the pipeline skips a frame without pose)
    assert ('replay: note: ' + str(REPO / 'bags' / 'pool') + ' has no /rig/odom (odom_topic) -- it has no Odometry '
            'topic; no frame has a rig pose (pose_source odometry)') in err
    assert err.count('no rig pose yet for the frame') == 1, err  # 30 frames, one line


def test_imu_poses_come_from_the_bag_s_imu_and_the_outputs_are_in_the_world_frame(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / 'out'
    assert main(['replay', str(REPO / 'bags' / 'pool'), '--params', str(_params(tmp_path, 'imu')),
                 '--output', str(out), '--quiet']) == 0
    err = capsys.readouterr().err
    assert 'no rig pose' not in err and 'note:' not in err
    assert read_output_bag(out).frame_id == 'odom'

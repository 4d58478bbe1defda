"""An output bag with the rig's poses (a pose source): the report reads them back and plots the trajectory."""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from output_estimates import sample_estimates
from wavy_triangulation.bag.writer import BagWriter
from wavy_triangulation.commands import report
from wavy_triangulation.bag.output_frames import write_frame
from wavy_triangulation.frames.pose_buffer import RigPose
from wavy_triangulation.outputs.encoders import OutputEncoder
from wavy_triangulation.report.output_bag import read_output_bag

PNG = b'\x89PNG\r\n\x1a\n'


def _moving_rig_output(path: Path, frames: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """An output bag of ``frames`` frames of a rig circling and heaving in 'odom' (frame 5 without a pose);
    the positions and quaternions written."""
    encoder = OutputEncoder(frame_id='odom', world_frame_id='odom')
    positions, quats = [], []
    with BagWriter(path, command='test') as out:
        for k in range(frames):
            est = sample_estimates(6, seed=k, stamp_ns=1_700_000_000_000_000_000 + k * 100_000_000)
            if k != 5:
                a = 0.1 * k
                rot = Rotation.from_euler('xyz', [0.05 * np.sin(a), 0.0, a + np.pi / 2])
                est.pose = RigPose(est.stamp_ns, rot.as_matrix(), np.array([2 * np.cos(a), 2 * np.sin(a),
                                                                            -1.5 + 0.05 * np.sin(3 * a)]))
                positions.append(est.pose.translation)
                quats.append(rot.as_quat())
            write_frame(out, est, encoder, ['left', 'right'])
    return np.array(positions), np.array(quats)


def test_the_rig_poses_are_read_back_and_plotted_beside_the_points(tmp_path: Path, monkeypatch) -> None:
    bag = tmp_path / 'moving_out'
    positions, quats = _moving_rig_output(bag)
    frames = read_output_bag(bag)
    traj = frames.trajectory
    assert traj is not None and len(traj) == 39 and traj.frame_id == 'odom' and frames.frame_id == 'odom'
    assert 1_700_000_000_500_000_000 not in traj.stamps_ns.tolist()  # the frame without a pose
    np.testing.assert_allclose(traj.positions, positions, atol=1e-12)
    same_sign = np.where(np.sum(traj.quaternions * quats, axis=1, keepdims=True) < 0, -quats, quats)
    np.testing.assert_allclose(traj.quaternions, same_sign, atol=1e-12)
    out = tmp_path / 'report'
    for slow in ('points_with_boxes', 'uncertainty_over_time'):  # the other plots have their own tests
        monkeypatch.setattr(report.plots, slow, lambda frames, path, *a, **k: path.write_bytes(PNG))
    assert report.run(argparse.Namespace(bag=str(bag), truth=None, params=None, output=str(out))) == 0
    md = (out / 'summary.md').read_text(encoding='utf-8')
    assert "[the rig's trajectory in the world frame: top view and height over time (with a pose source)]" \
           '(rig_trajectory.png)' in md
    assert md.index('points_and_boxes.png') < md.index('rig_trajectory.png')
    png = out / 'rig_trajectory.png'
    assert png.read_bytes()[:8] == PNG and png.stat().st_size > 20_000


def test_a_static_rig_s_output_has_no_trajectory(pool_out: Path) -> None:
    frames = read_output_bag(pool_out)
    assert frames.trajectory is None and frames.frame_id == 'rig'


def test_a_moving_rigs_relative_error_is_from_where_the_rig_was() -> None:
    from wavy_triangulation.report.ground_truth import rig_origins
    from wavy_triangulation.sim.scenario import load_scenario

    sc = load_scenario('drift')
    truth = type('Truth', (), {'scenario': sc, 'start_ns': 0, 'fps': sc.fps})()  # what rig_origins reads
    got = rig_origins(truth, np.array([0, int(1e9), int(20e9)]))
    np.testing.assert_allclose(got, np.asarray(sc.motion.pose(np.array([0.0, 1.0, 20.0]))[1]))
    assert np.linalg.norm(got[2]) > 2.0  # 20 s of drift: the range is not measured from where it began

"""The Pipeline with a pose source: a rig that does not move gives the static answer; a rig pose that
is missing, jumps or puts a camera above the water is one line and a defined behaviour."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.frames.pose_buffer import RigPose
from wavy_triangulation.geometry.rotations import rotation_from_rpy
from wavy_triangulation.pipeline import Pipeline, PipelineParams
from wavy_triangulation.rig import world_cameras
from wavy_triangulation.settings.settings import load_settings

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope='module')
def rig_and_frames() -> tuple:
    rig = load_settings(REPO / 'config' / 'pool_rig.yaml').rig
    return rig, list(stereo_frames(REPO / 'bags' / 'pool', rig))[:16]


def posed(frame, rotation=np.eye(3), translation=np.zeros(3), epoch: int = 0, height: float | None = None):
    """``frame`` with a pose source: every camera's pose ``(rotation, translation)`` of the rig in the world."""
    poses = [RigPose(s, np.asarray(rotation, float), np.asarray(translation, float), epoch) for s in frame.stamps_ns]
    return dataclasses.replace(frame, poses=poses, pose_required=True,
                               surface_height=frame.surface_height if height is None else height)


def test_a_pose_source_that_says_the_rig_is_still_gives_the_static_estimates(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    params = PipelineParams(min_frames=4)
    with Pipeline(rig, params) as still, Pipeline(rig, params) as moving:
        for f in frames:
            a, b = still.process(f), moving.process(posed(f))
    assert b.pose is not None and a.pose is None
    assert np.array_equal(a.ids, b.ids) and len(a) > 50  # the same landmarks, born and tracked alike
    half = 0.5 * (a.box_max - a.box_min)
    assert np.all(np.abs(a.points - b.points) <= 0.1 * half)
    ratio = (b.box_max - b.box_min) / (a.box_max - a.box_min)  # young landmarks' linearisations differ a little
    assert np.median(np.abs(ratio - 1.0)) < 0.03 and np.abs(ratio - 1.0).max() < 0.1


def test_a_moved_rig_finds_the_same_world_points(rig_and_frames: tuple) -> None:
    """The rig 5 cm higher and yawed 90 deg in a world frame: the estimates are the static ones placed
    by that pose (the images are the same: the world moved with the rig)."""
    rig, frames = rig_and_frames
    rot, shift = rotation_from_rpy([0.0, 0.0, np.pi / 2]), np.array([1.0, -2.0, 0.05])
    params = PipelineParams(min_frames=4)
    with Pipeline(rig, params) as still, Pipeline(rig, params) as moving:
        for f in frames:
            height = (f.surface_height if f.surface_height is not None else rig.water.surface_height) + 0.05
            a, b = still.process(f), moving.process(posed(f, rot, shift, height=height))
    placed = a.points @ rot.T + shift
    half = 0.5 * (a.box_max - a.box_min)
    assert np.array_equal(a.ids, b.ids)
    assert np.all(np.abs(placed - b.points) <= 0.1 * half[:, [1, 0, 2]])  # x and y swap under the yaw


def test_no_pose_means_no_measurement_and_a_jump_restarts_the_landmarks(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    with Pipeline(rig, PipelineParams(min_frames=4)) as p:
        for f in frames[:8]:
            last = p.process(posed(f))
        missing = dataclasses.replace(posed(frames[8]), poses=None,
                                      problems=['no rig pose for the frame at 1.0 s: ...'])
        out = p.process(missing)
        assert not out.measured and out.pose is None
        assert np.array_equal(out.ids, last.ids) and np.array_equal(out.points, last.points)
        assert np.array_equal(out.n_frames, last.n_frames)  # nothing changed
        out = p.process(posed(frames[9], epoch=1))
        assert any('jumped' in m and 'restarted' in m for m in out.problems)
        assert not set(out.track_ids.tolist()) & set(last.track_ids.tolist())


def test_a_pose_that_puts_a_camera_above_the_water_skips_the_frame(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    with Pipeline(rig) as p:
        for f in frames[:5]:
            last = p.process(posed(f))
        out = p.process(posed(frames[5], translation=[0.0, 0.0, 1.0]))
        assert not out.measured and any('cannot place the cameras' in m for m in out.problems)
        assert np.array_equal(out.points, last.points)
        assert p.process(posed(frames[6])).measured  # and the next good pose goes on


def test_world_cameras_follow_the_composition_rule(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    base = list(rig.build_cameras(frames[0].lenses).values())
    rot, shift = rotation_from_rpy([0.05, -0.03, 0.4]), np.array([0.3, 0.1, -0.02])
    poses = [RigPose(0, rot, shift)] * len(base)
    cams = world_cameras(base, poses, surface_height=0.2, water=rig.water)
    for cam, c in zip(base, cams):
        np.testing.assert_allclose(c.R_rig_cam, rot @ cam.R_rig_cam)
        np.testing.assert_allclose(c.t_rig_cam, shift + rot @ cam.t_rig_cam)
        np.testing.assert_allclose(c.interface.normal, [0.0, 0.0, 1.0])
        assert c.interface.offset == 0.2 and c.lens is cam.lens
        # a world point is seen where the rig-frame point is seen through a surface tilted into the rig frame
        x = np.array([[0.1, 0.2, 1.5]])
        local = (x - shift) @ rot
        # (the world plane z = h is n . X_rig = h - t_z with n = R^T e_z in the rig frame)
        tilted = dataclasses.replace(cam, interface=dataclasses.replace(
            cam.interface, normal=rot.T @ [0.0, 0.0, 1.0], offset=0.2 - shift[2]))
        np.testing.assert_allclose(c.project(x).pixels, tilted.project(local).pixels, atol=1e-9)

"""The shipped bags read as paired frames (the frame assembly itself: test/frames)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.settings.settings import load_settings

REPO = Path(__file__).resolve().parents[2]


def test_shipped_pool_bag_reads_as_paired_frames_matching_its_sidecar() -> None:
    rig = load_settings(REPO / 'config' / 'pool_rig.yaml').rig
    frames = list(stereo_frames(REPO / 'bags' / 'pool', rig))
    truth = json.loads((REPO / 'bags' / 'pool' / 'ground_truth.json').read_text())
    assert len(frames) == truth['frames']
    f = frames[0]
    assert set(f.lenses) == {'left', 'right'}  # the right CameraInfo is logged just after the right image
    assert not f.problems and all(im is not None and im.shape == (480, 640) for im in f.images)
    assert f.stamps_ns[1] - f.stamps_ns[0] == truth['right_delay_ns']
    assert np.allclose(f.lenses['left'].K, truth['cameras'][0]['K'])
    assert f.surface_height == pytest.approx(truth['mean_water_level'], abs=1e-3)


def test_no_pressure_topic_means_the_water_height_of_the_parameters() -> None:
    rig = load_settings(REPO / 'config' / 'pool_rig.yaml').rig
    with_pressure = list(stereo_frames(REPO / 'bags' / 'pool', rig))
    frames = list(stereo_frames(REPO / 'bags' / 'pool', rig, pressure_topic=None))
    assert all(f.surface_height is None for f in frames) and all(f.surface_height for f in with_pressure)
    assert [f.stamps_ns for f in frames] == [f.stamps_ns for f in with_pressure]


def test_pose_source_imu_reads_the_bags_imu_and_pressure_into_each_frame_s_poses() -> None:
    """bags/pool's rig is still and level, its pressure that of the mean surface over the sensor: every
    frame's poses are the identity at the world origin (the rig origin at rest), for each camera's stamp,
    and its water height is the parameter's, a world z."""
    from wavy_triangulation.settings.parameter_file import read_parameter_file
    from wavy_triangulation.settings.settings import settings_from_dotted
    s = settings_from_dotted({**read_parameter_file(REPO / 'config' / 'pool_rig.yaml'), 'pose_source': 'imu'})
    static = list(stereo_frames(REPO / 'bags' / 'pool', s.rig))
    frames = list(stereo_frames(REPO / 'bags' / 'pool', s.rig, pressure_topic=s.pressure_topic, **s.pose_topics,
                                pose=s.pose))
    assert [f.stamps_ns for f in frames] == [f.stamps_ns for f in static]
    for f in frames:
        assert f.pose_required and not f.problems and f.surface_height == s.rig.water.surface_height
        assert [p.stamp_ns for p in f.poses] == f.stamps_ns
        for pose in f.poses:
            np.testing.assert_allclose(pose.rotation, np.eye(3), atol=1e-9)
            np.testing.assert_allclose(pose.translation, 0.0, atol=2e-3)


@pytest.mark.parametrize('info_once', [False, True])
def test_frames_from_a_time_on_are_those_of_the_whole_bag(tmp_path: Path, info_once: bool) -> None:
    """bags/pool (and a copy with each CameraInfo logged once, at the start) read from frame 20's stamp on
    (a late time chunk: ``images_from_ns``): the frames from there on of the whole read, stamps, images,
    lenses, water heights and problems alike; the CameraInfo sent once is in force there."""
    from wavy_triangulation.bag.reader import read_messages
    from wavy_triangulation.bag.writer import BagWriter
    rig = load_settings(REPO / 'config' / 'pool_rig.yaml').rig
    bag = REPO / 'bags' / 'pool'
    if info_once:
        seen: set[str] = set()
        with BagWriter(tmp_path / 'once') as out:
            for m in read_messages(bag):
                if m.topic.endswith('camera_info'):
                    if m.topic in seen:
                        continue
                    seen.add(m.topic)
                out.write(m.topic, m.log_time_ns, m.message)
        bag = tmp_path / 'once'
    whole = list(stereo_frames(bag, rig))
    start = whole[20].stamp_ns
    late = [f for f in stereo_frames(bag, rig, images_from_ns=start) if f.stamp_ns >= start]
    assert len(late) == len(whole) - 20 and late
    for a, b in zip(late, whole[20:]):
        assert a.stamps_ns == b.stamps_ns and a.surface_height == b.surface_height and a.problems == b.problems
        assert all(np.array_equal(x, y) for x, y in zip(a.images, b.images))
        assert set(a.lenses) == {'left', 'right'} and all(np.array_equal(a.lenses[k].K, b.lenses[k].K) for k in a.lenses)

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

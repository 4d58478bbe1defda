"""The Pipeline object itself: camera (re)building, restarts, skipped frames, the published subset."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.pipeline import Pipeline, PipelineParams
from wavy_triangulation.pipeline_config import pipeline_settings
from wavy_triangulation.rig import load_rig

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def rig_and_frames() -> tuple:
    rig = load_rig(REPO / 'config' / 'pool_rig.yaml')
    return rig, list(stereo_frames(REPO / 'bags' / 'pool', rig))[:12]


def test_estimates_appear_after_min_frames_and_sit_above_the_water(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    with Pipeline(rig, PipelineParams(min_frames=4)) as p:
        outs = [p.process(f) for f in frames]
    assert len(outs[0]) == 0 and len(outs[2]) == 0 and len(outs[3]) > 50  # 4th frame: first publishable
    last = outs[-1]
    assert (last.n_frames >= 4).all() and (last.points[:, 2] > rig.water.surface_height).all()
    assert ((last.box_min <= last.points) & (last.points <= last.box_max)).all()
    assert set(last.ids) <= set(last.track_ids) and last.tracks_alive == len(last.track_ids)


def test_depth_change_rebuilds_the_cameras_and_restarts_tracks(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    with Pipeline(rig) as p:
        for f in frames[:5]:
            p.process(f)
        ids_before = set(p.front_end.ids.tolist())
        deeper = dataclasses.replace(frames[5], surface_height=frames[5].surface_height + 0.05)
        out = p.process(deeper)
        assert any('water height' in m and 'restarted' in m for m in out.problems)
        assert not ids_before & set(out.track_ids.tolist())  # new tracks, new ids
        assert abs(p.front_end.cameras[0].depth - (frames[5].surface_height + 0.05)) < 1e-9
        small = dataclasses.replace(frames[6], surface_height=frames[6].surface_height + 0.05 + 0.001)
        assert not any('restarted' in m for m in p.process(small).problems)  # within the tolerance


def test_stamps_going_backwards_restart_and_missing_images_skip(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    with Pipeline(rig) as p:
        for f in frames[:4]:
            p.process(f)
        out = p.process(frames[1])
        assert any('not after the previous frame' in m for m in out.problems)
        hole = dataclasses.replace(frames[5], images=[frames[5].images[0], None], problems=[])
        out = p.process(hole)
        assert len(out) == 0 and any('missing' in m for m in out.problems)
        nolens = dataclasses.replace(frames[6], lenses={})
        assert any('no CameraInfo' in m for m in p.process(nolens).problems)


def test_pipeline_settings_are_validated() -> None:
    params, pairing = pipeline_settings({'slop': 0.02, 'queue_size': 5, 'min_frames': 2, 'max_tracks': 100})
    assert pairing.slop_ns == 20_000_000 and pairing.queue_size == 5
    assert params.min_frames == 2 and params.front_end.max_tracks == 100
    for bad, name in (({'slop': 'x'}, 'slop'), ({'queue_size': 0}, 'queue_size'), ({'min_frames': 1.5}, 'min_frames'),
                      ({'max_tracks': True}, 'max_tracks'), ({'slop': 2.0}, 'slop')):
        with pytest.raises(ValueError, match=name):
            pipeline_settings(bad)
    with pytest.raises(ValueError, match='min_frames'):
        PipelineParams(min_frames=0)
    assert np.isfinite(PipelineParams().depth_tolerance_m)


def test_lookahead_tracking_gives_exactly_the_serial_results(rig_and_frames: tuple) -> None:
    # the next frame's LK begun during this frame's estimation: the same tracks, bit for bit; a
    # lookahead that is not the next frame processed (or a restart between) is discarded
    rig, frames = rig_and_frames
    with Pipeline(rig) as p:
        serial = [p.process(f) for f in frames]
    with Pipeline(rig) as p:
        ahead = [p.process(f, lookahead=frames[k + 1] if k + 1 < len(frames) else None)
                 for k, f in enumerate(frames)]
    with Pipeline(rig) as p:  # told the wrong next frame (the one after it) every time
        wrong = [p.process(f, lookahead=frames[min(k + 2, len(frames) - 1)]) for k, f in enumerate(frames)]
    for a, b, c in zip(serial, ahead, wrong):
        for got in (b, c):
            np.testing.assert_array_equal(got.track_ids, a.track_ids)
            np.testing.assert_array_equal(got.track_pixels, a.track_pixels)
            np.testing.assert_array_equal(got.points, a.points)
            np.testing.assert_array_equal(got.box_max, a.box_max)
    assert len(serial[-1]) > 50

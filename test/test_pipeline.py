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
from wavy_triangulation.errors import ParameterError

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


def _state(p: Pipeline) -> tuple:
    """Everything a frame could change: live ids and pixels, and every estimate of the accumulator."""
    b = p.accumulator.estimates()
    return (p.front_end.ids.copy(), p.front_end.pixels.copy(), b.ids, b.points, b.box_min, b.box_max, b.n_frames)


def _same(a: tuple, b: tuple) -> bool:
    return all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b))


def _shifted(frame, dt_ns: int):
    return dataclasses.replace(frame, stamps_ns=[s + dt_ns for s in frame.stamps_ns], problems=[])


def test_duplicate_and_slightly_older_frames_are_dropped_without_a_restart(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    with Pipeline(rig) as p:
        for f in frames[:4]:
            p.process(f)
        before = _state(p)
        out = p.process(frames[1])  # 67 ms older than the previous frame: reordered input, not a loop
        assert out.skipped and not out.measured and any('older than the previous' in m for m in out.problems)
        out = p.process(frames[3])  # the same stamp again
        assert out.skipped and any('duplicate' in m for m in out.problems)
        assert _same(before, _state(p)) and not any('restarted' in m for m in out.problems)
        out = p.process(frames[4])  # the tracks go on
        assert out.measured and set(before[0].tolist()) & set(out.track_ids.tolist())


def test_a_jump_back_beyond_time_jump_restarts_and_a_gap_ends_stale_tracks(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    with Pipeline(rig, PipelineParams(time_jump_s=1.0, max_gap_s=1.0)) as p:
        for f in frames[:4]:
            p.process(f)
        ids = set(p.front_end.ids.tolist())
        out = p.process(_shifted(frames[4], -5_000_000_000))  # a looped bag
        assert any('before the previous frame' in m and 'restarted' in m for m in out.problems)
        assert not ids & set(out.track_ids.tolist())
        for f in frames[5:8]:
            p.process(_shifted(f, -5_000_000_000))
        ids = set(p.front_end.ids.tolist())
        assert ids
        out = p.process(_shifted(frames[8], -5_000_000_000 + 3_000_000_000))  # 3 s without input
        assert any('stale tracks ended' in m for m in out.problems)
        assert not ids & set(out.track_ids.tolist())


def test_frames_without_a_new_measurement_change_nothing(rig_and_frames: tuple) -> None:
    # black, frozen (the same images again) and undecodable frames: no estimate moves, n_frames stays
    rig, frames = rig_and_frames
    with Pipeline(rig) as p:
        for f in frames[:6]:
            p.process(f)
        published = p.process(frames[6])
        before = _state(p)
        black = [np.zeros_like(im) for im in frames[7].images]
        dt = frames[1].stamp_ns - frames[0].stamp_ns
        for k in range(1, 11):
            out = p.process(dataclasses.replace(_shifted(frames[6], k * dt), images=black))
            assert not out.measured and any('black frame' in m for m in out.problems)
        for k in range(11, 21):  # a frozen driver: frame 6's images, new stamps
            out = p.process(_shifted(frames[6], k * dt))
            assert not out.measured and any('frozen' in m for m in out.problems)
        hole = dataclasses.replace(_shifted(frames[7], 21 * dt), images=[frames[7].images[0], None])
        out = p.process(hole)
        assert not out.measured and any('missing' in m for m in out.problems)
        assert _same(before, _state(p))
        # what is published meanwhile is the last measured frame's estimates, unchanged
        assert np.array_equal(out.ids, published.ids) and np.array_equal(out.n_frames, published.n_frames)
        assert np.array_equal(out.box_min, published.box_min) and np.array_equal(out.points, published.points)
        nolens = dataclasses.replace(_shifted(frames[7], 22 * dt), lenses={})
        assert any('no CameraInfo' in m for m in p.process(nolens).problems)


def test_pipeline_settings_are_validated() -> None:
    params, pairing = pipeline_settings({'slop': 0.02, 'queue_size': 5, 'min_frames': 2, 'max_tracks': 100})
    assert pairing.slop_ns == 20_000_000 and pairing.queue_size == 5
    assert params.min_frames == 2 and params.front_end.max_tracks == 100
    for bad, name in (({'slop': 'x'}, 'slop'), ({'queue_size': 0}, 'queue_size'), ({'min_frames': 1.5}, 'min_frames'),
                      ({'max_tracks': True}, 'max_tracks'), ({'slop': 2.0}, 'slop')):
        with pytest.raises((ValueError, ParameterError), match=name):
            pipeline_settings(bad)
    with pytest.raises((ValueError, ParameterError), match='min_frames'):
        PipelineParams(min_frames=0)
    with pytest.raises((ValueError, ParameterError), match='time_jump .* larger than slop'):
        pipeline_settings({'slop': 0.2, 'time_jump': 0.1})
    params, pairing = pipeline_settings({'time_jump': 2.0, 'max_frame_gap': 5.0})
    assert params.time_jump_s == 2.0 and pairing.jump_ns == 2_000_000_000 and params.max_gap_s == 5.0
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

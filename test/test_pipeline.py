"""The Pipeline object itself: camera (re)building, restarts, skipped frames, the published subset."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.estimation.track_accumulator import TrackBatch
from wavy_triangulation.estimation.track_estimate import EstimateStatus
from wavy_triangulation.pipeline import FrameEstimates, Pipeline, PipelineParams, published_rows
from wavy_triangulation.settings.settings import load_settings
from wavy_triangulation.errors import ParameterError

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def rig_and_frames() -> tuple:
    rig = load_settings(REPO / 'config' / 'pool_rig.yaml').rig
    return rig, list(stereo_frames(REPO / 'bags' / 'pool', rig))[:12]


def test_estimates_appear_after_min_frames_and_sit_above_the_water(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    with Pipeline(rig, PipelineParams(min_frames=4)) as p:
        outs = [p.process(f) for f in frames]
    assert len(outs[0]) == 0 and len(outs[2]) == 0 and len(outs[3]) > 50  # 4th frame: first publishable
    last = outs[-1]
    assert (last.n_frames >= 4).all() and (last.points[:, 2] > rig.water.surface_height).all()
    assert ((last.box_min <= last.points) & (last.points <= last.box_max)).all()
    assert last.tracks_alive == len(last.track_ids)
    # published: the live landmarks and the stale ones (lost, still published: flagged LOST)
    stale = ~np.isin(last.ids, last.track_ids)
    assert ((last.status[stale] & int(EstimateStatus.LOST)) != 0).all()
    assert ((last.status[~stale] & int(EstimateStatus.LOST)) == 0).all()


def test_depth_change_rebuilds_the_cameras_and_restarts_tracks(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    with Pipeline(rig) as p:
        for f in frames[:5]:
            last = p.process(f)
        ids_before = set(last.track_ids.tolist())  # landmark ids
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
        for f in frames[5:11]:  # landmarks of 6 frames: ones re-detection looks for
            last = p.process(_shifted(f, -5_000_000_000))
        ids = set(last.track_ids.tolist())
        assert ids
        tracks = set(p.front_end.ids.tolist())
        out = p.process(_shifted(frames[11], -5_000_000_000 + 3_000_000_000))  # 3 s without input
        assert any('stale tracks ended' in m for m in out.problems)
        # the tracks ended (none of the old ones goes on) ...
        assert not tracks & set(p.front_end.ids.tolist())
        # ... but the static points' landmarks did not: new tracks on the same points continue them
        assert ids & set(out.track_ids.tolist())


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


def test_pipeline_params_are_validated() -> None:
    # (the parameter file's values: test/settings/test_settings.py)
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


def test_published_rows_are_the_usable_live_estimates_with_enough_frames() -> None:
    # every combination of the status flags and n_frames around min_frames, against the rule spelled
    # out: nothing flagged but skipped NaN pixels, and at least min_frames frames
    status = np.repeat(np.arange(256, dtype=np.int64), 3)
    n_frames = np.tile(np.array([2, 3, 4], np.int64), 256)
    batch = TrackBatch(ids=np.arange(len(status)), n_frames=n_frames, status=status)
    benign = int(EstimateStatus.NAN_INPUT | EstimateStatus.LOST)  # LOST: a stale landmark, still published
    expected = [(s & ~benign) == 0 and n >= 3 for s, n in zip(status, n_frames)]
    assert np.array_equal(published_rows(batch, min_frames=3), expected)
    assert sum(expected) == 8  # OK, NAN_INPUT, LOST and both, at 3 and 4 frames


def test_frame_estimates_wrap_the_batch_and_read_its_published_rows() -> None:
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(5, 3))
    batch = TrackBatch(ids=np.array([3, 5, 8, 9, 12]), points=pts, box_min=pts - 0.1, box_max=pts + 0.2,
                       covariance=rng.normal(size=(5, 3, 3)), n_frames=np.array([1, 4, 5, 6, 2]),
                       status=np.zeros(5, np.int64))
    mask = np.array([False, True, True, False, True])
    est = FrameEstimates(7, batch, mask, tracks_alive=6)
    assert est.batch is batch and len(est) == 3 and est.tracks_alive == 6
    for name in ('ids', 'points', 'box_min', 'box_max', 'covariance', 'n_frames', 'status'):
        assert np.array_equal(getattr(est, name), getattr(batch, name)[mask]), name
    assert est.estimates is est.estimates  # selected once
    with pytest.raises(AttributeError, match='nope'):
        _ = est.nope
    whole = FrameEstimates.from_arrays(8, batch.ids, pts, pts - 0.1, pts + 0.2, batch.covariance, batch.n_frames)
    assert len(whole) == 5 and np.array_equal(whole.points, pts) and (whole.status == 0).all()
    empty = FrameEstimates.empty(9, ['why'])
    assert len(empty) == 0 and empty.points.shape == (0, 3) and empty.covariance.shape == (0, 3, 3)
    assert empty.ids.dtype == np.int64 and empty.problems == ['why'] and empty.track_pixels.shape == (0, 2, 2)


def test_a_frame_publishes_the_batch_rows_of_the_publish_rule(rig_and_frames: tuple) -> None:
    rig, frames = rig_and_frames
    with Pipeline(rig, PipelineParams(min_frames=4)) as p:
        outs = [p.process(f) for f in frames]
    for out in outs:
        b = out.batch
        rule = ((b.status & ~int(EstimateStatus.NAN_INPUT | EstimateStatus.LOST)) == 0) & (b.n_frames >= 4)
        # the batch: every live landmark (in track order), then the stale ones
        assert np.array_equal(b.ids[:len(out.track_ids)], out.track_ids) and len(out) == rule.sum()
        assert ((b.status[len(out.track_ids):] & int(EstimateStatus.LOST)) != 0).all()
        assert np.array_equal(out.ids, b.ids[rule]) and np.array_equal(out.points, b.points[rule])
        assert np.array_equal(out.box_min, b.box_min[rule]) and np.array_equal(out.n_frames, b.n_frames[rule])
    assert len(outs[2].batch) > 50 and len(outs[2]) == 0 and len(outs[-1]) > 50  # some published, some not

"""The world-frame accumulator of a moving rig: the static answer when nothing moves, the truth when it does."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wavy_triangulation.estimation import DistortionModel
from wavy_triangulation.estimation.synthetic_tracks import pool_rig, random_points
from wavy_triangulation.estimation.track_accumulator import AccumulatorConfig, TrackAccumulator
from wavy_triangulation.estimation.world_accumulator import WorldTrackAccumulator
from wavy_triangulation.geometry.rotations import rotation_from_rpy

CAMS = pool_rig()
GAUSS = [DistortionModel.isotropic(5.0)] * 2
MIXTURE = [DistortionModel.isotropic(5.0, kind='mixture')] * 2
CONFIG = AccumulatorConfig(correct_correlation=False)


def buoy(t: float, scale: float = 1.0) -> list:
    """The rig's cameras in the world at time t: heave 3 cm, roll 4 deg, pitch 3 deg (a moored buoy)."""
    rot = rotation_from_rpy(scale * np.radians([4.0 * np.sin(2.07 * t), 3.0 * np.sin(1.70 * t), 0.0]))
    shift = np.array([0.0, 0.0, scale * 0.03 * np.sin(2.83 * t)])
    return [dataclasses.replace(c, R_rig_cam=rot @ c.R_rig_cam, t_rig_cam=shift + rot @ c.t_rig_cam) for c in CAMS]


def drift(t: float) -> list:
    """A vehicle drifting 0.12 m/s forward while it yaws 3 deg/s."""
    rot = rotation_from_rpy(np.radians([2.0 * np.sin(1.9 * t), 0.0, 3.0 * t]))
    shift = np.array([0.12 * t, 0.03 * t, 0.0])
    return [dataclasses.replace(c, R_rig_cam=rot @ c.R_rig_cam, t_rig_cam=shift + rot @ c.t_rig_cam) for c in CAMS]


def run(motion, models, frames: int, n_points: int = 40, seed: int = 0, heights: tuple = (0.8, 2.0)):
    """World points seen by the moving rig: the world accumulator's and the static one's batches (the
    static one is what ignoring the motion gives)."""
    rng = np.random.default_rng(seed)
    pts = random_points(np.random.default_rng(seed), CAMS, n_points, heights=heights)
    world, static = WorldTrackAccumulator(CAMS, models, CONFIG), TrackAccumulator(CAMS, models, CONFIG)
    ids = np.arange(n_points)
    for f in range(frames):
        cams = motion(f / 30.0)
        px = np.stack([c.project(pts).pixels for c in cams], axis=1) + rng.normal(0.0, 5.0, (n_points, 2, 2))
        start = pts + rng.normal(0.0, 0.05, pts.shape) if f == 0 else None
        world.set_cameras(cams)
        bw, bs = world.update(ids, px, starts=start), static.update(ids, px, starts=start)
    return pts, bw, bs


@pytest.mark.parametrize('models', [GAUSS, MIXTURE], ids=['gaussian', 'mixture'])
def test_a_rig_that_does_not_move_gives_the_static_answer(models: list) -> None:
    pts, world, static = run(lambda t: CAMS, models, 100)
    half = 0.5 * (static.box_max - static.box_min)
    # the linearisations are all that differs: the world's within 2 % of the range (3 cm at 1.5 m) of the
    # estimate, the static one's Jacobian within 2 x relinearize_distance_m: a few % of information each
    assert np.all(np.abs(world.points - static.points) < 0.1 * half)
    np.testing.assert_allclose(world.box_max - world.box_min, static.box_max - static.box_min, rtol=0.04)
    assert world.usable.all() and (world.n_frames == 100).all()


@pytest.mark.parametrize('motion', [buoy, drift], ids=['buoy', 'drift'])
def test_a_moving_rig_converges_on_the_world_points_and_its_boxes_hold(motion) -> None:
    pts, world, ignored = run(motion, MIXTURE, 100)
    _, still, _ = run(lambda t: CAMS, MIXTURE, 100)
    err = np.linalg.norm(world.points - pts, axis=1)
    err_still = np.linalg.norm(still.points - pts, axis=1)
    assert np.median(err) < 1.3 * np.median(err_still)
    assert np.median(np.linalg.norm(ignored.points - pts, axis=1)) > 3.0 * np.median(err)
    inside = ((pts >= world.box_min) & (pts <= world.box_max)).all(axis=1)
    assert inside.mean() >= 0.9


def test_memory_stays_bounded_and_the_frame_counts_add_up() -> None:
    pts = random_points(np.random.default_rng(3), CAMS, 5)
    acc = WorldTrackAccumulator(CAMS, GAUSS, AccumulatorConfig(window=8, capacity=8, correct_correlation=False))
    sizes = None
    for f in range(100):
        cams = buoy(f / 30.0)
        acc.set_cameras(cams)
        px = np.stack([c.project(pts).pixels for c in cams], axis=1)
        b = acc.update(np.arange(5), px, starts=pts if f == 0 else None)
        if f in (20, 99):
            now = {k: v.nbytes for k, v in vars(acc._state).items() if isinstance(v, np.ndarray)}
            assert sizes is None or now == sizes
            sizes = now
    # noiseless pixels: the exact point, whatever the motion
    np.testing.assert_allclose(b.points, pts, atol=1e-5)
    assert (b.n_frames == 100).all()


def test_predictions_are_through_the_current_cameras() -> None:
    pts = random_points(np.random.default_rng(4), CAMS, 6)
    acc = WorldTrackAccumulator(CAMS, GAUSS, CONFIG)
    for f in range(5):
        acc.set_cameras(buoy(f / 30.0))
        acc.update(np.arange(6), np.stack([c.project(pts).pixels for c in buoy(f / 30.0)], axis=1),
                   starts=pts if f == 0 else None)
    later = buoy(1.1)
    acc.set_cameras(later)
    expected = np.stack([c.project(pts).pixels for c in later], axis=1)
    np.testing.assert_allclose(acc.predicted_pixels(np.arange(6)), expected, atol=1e-3)
    with pytest.raises(ValueError, match='views'):
        acc.set_cameras(later[:1])


def test_far_landmarks_skip_relinearisations_within_their_range_and_deviation_at_no_cost_in_accuracy(
        monkeypatch) -> None:
    """Points 4-6 m away: their estimates wander by centimetres a frame inside boxes of decimetres. Skipping
    the window's relinearisations within 2 % of the range and half a deviation saves most of them (70 % on
    the drift_far scene) and leaves the estimates and boxes those of relinearising at every 3 cm."""
    from wavy_triangulation.estimation import world_accumulator

    calls: list[int] = []
    original = WorldTrackAccumulator._relinearize_slots

    def counted(self, rows, slots):
        calls.append(len(rows))
        return original(self, rows, slots)

    monkeypatch.setattr(WorldTrackAccumulator, '_relinearize_slots', counted)
    pts, skipping, _ = run(drift, GAUSS, 90, heights=(4.0, 6.0))
    skipped = sum(calls)
    calls.clear()
    monkeypatch.setattr(world_accumulator, '_RELINEARIZE_SIGMAS', 0.0)
    monkeypatch.setattr(world_accumulator, '_RELINEARIZE_RANGE_FRACTION', 0.0)
    _, every, _ = run(drift, GAUSS, 90, heights=(4.0, 6.0))
    assert skipped < 0.5 * sum(calls), (skipped, sum(calls))  # 20 % here
    half = 0.5 * (every.box_max - every.box_min)
    assert np.median(np.abs(skipping.points - every.points) / half) < 0.1
    assert np.all(np.abs(skipping.points - every.points) < 0.5 * half)
    np.testing.assert_allclose(skipping.box_max - skipping.box_min, every.box_max - every.box_min, rtol=0.05)
    inside = ((pts >= skipping.box_min) & (pts <= skipping.box_max)).all(axis=1)
    assert inside.mean() >= 0.9

"""frames.pose_buffer: interpolation to image stamps, and every pose it refuses to make up."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wavy_triangulation.frames.pose_buffer import PoseBuffer, PoseBufferParams, RigPose

S = 1_000_000_000


def roll(t: float) -> np.ndarray:
    """A rolling buoy: 4 deg at 0.33 Hz."""
    return Rotation.from_euler('x', np.radians(4.0) * np.sin(2 * np.pi * 0.33 * t)).as_quat()


def heave(t: float) -> np.ndarray:
    return np.array([0.0, 0.0, 0.03 * np.sin(2 * np.pi * 0.45 * t)])


def filled(rate_hz: float = 100.0, seconds: float = 2.0, **params) -> PoseBuffer:
    buf = PoseBuffer(PoseBufferParams(**params))
    for t in np.arange(0.0, seconds, 1.0 / rate_hz):
        assert buf.add(int(round(t * S)), roll(t), heave(t)) is None
    return buf


def test_interpolates_between_samples_to_the_truth():
    buf = filled()
    for t in (0.1234, 0.5, 1.0051, 1.98):
        pose = buf.at(int(t * S))
        assert isinstance(pose, RigPose)
        # 100 Hz samples of a smooth motion: interpolation error far below a pixel's worth (~1e-3 rad)
        want = Rotation.from_quat(roll(t)).as_matrix()
        assert np.degrees(Rotation.from_matrix(pose.rotation.T @ want).magnitude()) < 2e-3
        np.testing.assert_allclose(pose.translation, heave(t), atol=2e-5)


def test_exact_at_a_sample_and_linear_between_two():
    buf = PoseBuffer()
    q0, q1 = Rotation.from_euler('z', 0.1).as_quat(), Rotation.from_euler('z', 0.3).as_quat()
    buf.add(0, q0, [0, 0, 0])
    buf.add(S // 10, q1, [0.4, 0, 0])
    mid = buf.at(S // 40)  # a quarter of the way
    np.testing.assert_allclose(Rotation.from_matrix(mid.rotation).as_euler('xyz'), [0, 0, 0.15], atol=1e-12)
    np.testing.assert_allclose(mid.translation, [0.1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(buf.at(0).rotation, Rotation.from_quat(q0).as_matrix(), atol=1e-12)


def test_samples_out_of_order_are_sorted_in():
    buf = PoseBuffer()
    for t in (0.0, 0.02, 0.01, 0.03):
        assert buf.add(int(t * S), roll(t), heave(t)) is None
    np.testing.assert_allclose(buf.at(int(0.015 * S)).translation, 0.5 * (heave(0.01) + heave(0.02)), atol=1e-12)


def test_stale_and_early_stamps_get_no_pose():
    buf = filled(seconds=1.0, max_age_s=0.05)
    held = buf.at(int(1.03 * S))  # 40 ms after the newest sample: held
    assert isinstance(held, RigPose)
    np.testing.assert_allclose(held.translation, heave(0.99), atol=1e-12)
    assert 'older' in buf.at(int(1.2 * S))
    assert 'before the first' in buf.at(-S)
    assert 'no rig pose yet' in PoseBuffer().at(0)


def test_a_gap_in_the_samples_gets_no_pose():
    buf = PoseBuffer(PoseBufferParams(max_gap_s=0.2))
    buf.add(0, roll(0), heave(0))
    buf.add(S, roll(1), heave(1))
    assert 'apart' in buf.at(S // 2)


def test_a_jump_starts_a_new_epoch_and_drops_the_old_samples():
    buf = filled(seconds=1.0)
    assert buf.epoch == 0
    line = buf.add(int(1.0 * S), roll(1.0), heave(1.0) + [3.0, 0, 0])  # an odometry reset
    assert line is not None and 'jumped' in line
    assert buf.epoch == 1 and len(buf) == 1
    assert 'before the first' in buf.at(int(0.5 * S))  # nothing interpolated across the reset
    assert buf.at(int(1.0 * S)).epoch == 1


@pytest.mark.parametrize('q, t, why', [
    ([0, 0, 0, 0], [0, 0, 0], 'unit quaternion'),
    ([0, 0, 0, 1], [np.nan, 0, 0], 'finite'),
    ([0, 0, 0, 1], [0, 0], 'finite'),
])
def test_bad_samples_are_refused_and_change_nothing(q, t, why):
    buf = filled(seconds=0.5)
    n = len(buf)
    line = buf.add(int(0.6 * S), np.array(q, float), np.array(t, float))
    assert line is not None and why in line
    assert len(buf) == n


def test_duplicates_and_too_old_samples_are_refused():
    buf = filled(seconds=0.5, horizon_s=1.0)
    assert 'already' in buf.add(0, roll(0), heave(0))
    buf.add(int(3 * S), roll(3), heave(3))  # moves the horizon: the first samples fall out
    assert buf.at(int(0.2 * S)).startswith('no rig pose')
    assert 'older than' in buf.add(int(0.1 * S), roll(0.1), heave(0.1))


def test_parameters_are_validated():
    with pytest.raises(ValueError, match='max_age_s'):
        PoseBufferParams(max_age_s=0)
    with pytest.raises(ValueError, match='horizon_s'):
        PoseBufferParams(horizon_s=0.1, max_gap_s=0.5)

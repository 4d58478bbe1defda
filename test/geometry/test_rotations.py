"""geometry.rotations against scipy's Rotation (an independent implementation) and closed forms."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wavy_triangulation.errors import GeometryError
from wavy_triangulation.geometry.rotations import (matrix_to_quaternion, quaternion_to_matrix, rotation_from_rpy,
                                                   slerp, unit_quaternion, without_yaw)

RNG = np.random.default_rng(7)
QUATS = Rotation.random(200, random_state=3).as_quat()  # (x, y, z, w), as ROS


def test_quaternion_to_matrix_is_scipys():
    np.testing.assert_allclose(quaternion_to_matrix(QUATS), Rotation.from_quat(QUATS).as_matrix(), atol=1e-12)


def test_matrix_to_quaternion_inverts_and_keeps_w_non_negative():
    mats = Rotation.from_quat(QUATS).as_matrix()
    q = matrix_to_quaternion(mats)
    assert (q[:, 3] >= 0).all()
    np.testing.assert_allclose(quaternion_to_matrix(q), mats, atol=1e-12)
    # the four branches of Shepperd's method: near-identity and half turns about x, y, z
    for m in (np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])):
        np.testing.assert_allclose(quaternion_to_matrix(matrix_to_quaternion(m)), m, atol=1e-12)


def test_rpy_is_fixed_axis_xyz():
    rpy = np.array([0.1, -0.2, 0.7])
    np.testing.assert_allclose(rotation_from_rpy(rpy), Rotation.from_euler('xyz', rpy).as_matrix(), atol=1e-12)


def test_slerp_is_scipys_and_follows_the_shorter_arc():
    from scipy.spatial.transform import Slerp
    a, b = QUATS[:50], QUATS[50:100]
    s = RNG.uniform(0, 1, 50)
    for k in range(50):
        want = Slerp([0.0, 1.0], Rotation.from_quat([a[k], b[k]]))([s[k]]).as_matrix()[0]
        np.testing.assert_allclose(quaternion_to_matrix(slerp(a[k], b[k], s[k])), want, atol=1e-10)
    # -q is the same attitude: interpolating towards it goes nowhere
    np.testing.assert_allclose(quaternion_to_matrix(slerp(a, -a, s)), quaternion_to_matrix(a), atol=1e-10)
    # a constant rotation rate about z: the angle is linear in s
    q0, q1 = Rotation.from_euler('z', 0.2).as_quat(), Rotation.from_euler('z', 0.8).as_quat()
    got = Rotation.from_quat(slerp(q0, q1, 0.25)).as_euler('xyz')
    np.testing.assert_allclose(got, [0, 0, 0.35], atol=1e-12)
    # nearly equal attitudes: no division by ~0
    np.testing.assert_allclose(slerp(a[0], a[0] + 1e-12, 0.5), a[0], atol=1e-9)


def test_without_yaw_keeps_roll_and_pitch():
    rpy = np.array([0.05, -0.04, 2.5])
    got = without_yaw(rotation_from_rpy(rpy))
    np.testing.assert_allclose(got, rotation_from_rpy([0.05, -0.04, 0.0]), atol=1e-12)


@pytest.mark.parametrize('q', [[0, 0, 0, 0], [0, 0, 0, 2.0], [np.nan, 0, 0, 1], [1, 0, 0]])
def test_not_a_rotation_is_one_clear_error(q):
    with pytest.raises(GeometryError, match='quaternion|4 components'):
        unit_quaternion(np.array(q, dtype=float))

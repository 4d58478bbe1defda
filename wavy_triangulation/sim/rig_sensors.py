"""The messages a moving rig's sensors write into a simulated bag: ``/rig/imu``, ``/rig/pressure``, ``/rig/odom``.

All three read the same pose function the cameras are rendered with (``RigMotion.pose``), at
their own rates from the first frame's stamp to the end of the bag (a sample at or after every
camera stamp), plus the configured white noise:

* ``/rig/imu`` (sensor_msgs/Imu, frame_id ``rig``): the IMU is mounted with the identity in the
  rig frame, so its orientation is ``R_world_rig`` (x, y, z, w) turned by a random rotation
  vector of ``imu_noise_deg`` per axis (body frame) and its covariance that variance; the angular
  velocity (body frame) and the specific force ``R^T (a + g e_z)`` are the exact derivatives
  (noise-free, covariance 1e-12).
* ``/rig/pressure`` (sensor_msgs/FluidPressure, frame_id ``rig``, absolute Pa): the sensor at the
  rig origin, ``P_ATM + RHO g (mean_level - z_world) + noise`` (the mean level, not the waves).
* ``/rig/odom`` (nav_msgs/Odometry, ``odom`` -> ``rig``): ``t_world_rig`` plus ``odom_noise_m``
  per axis, the attitude turned by ``odom_noise_deg``, the twist in the rig frame (exact).

Each stream draws its noise from its own generator seeded by ``(seed, stream)``, so one sensor's
noise does not depend on which others are written, nor on the images' noise.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..bag.writer import fluid_pressure, imu, odometry
from ..geometry.rotations import matrix_to_quaternion
from ..rig import GRAVITY
from .rig_motion import RigMotion, rotation_vector_matrix

P_ATM, RHO = 101325.0, 1000.0
WORLD_FRAME, RIG_FRAME = 'odom', 'rig'
TOPICS = {'imu': '/rig/imu', 'pressure': '/rig/pressure', 'odom': '/rig/odom'}
_STREAM = {'imu': 1, 'pressure': 2, 'odom': 3}
_TINY = 1e-12  # the variance of what is exact (a covariance of zeros would read as unknown)


def sample_stamps(start_ns: int, end_ns: int, rate_hz: float) -> np.ndarray:
    """``start_ns + round(k 1e9 / rate)`` from k = 0 up to the first one at or after ``end_ns`` (int64)."""
    period = 1e9 / rate_hz
    count = int(np.ceil((end_ns - start_ns) / period - 1e-9)) + 1
    return start_ns + np.round(np.arange(count) * period).astype(np.int64)


def _noise(seed: int, stream: str, sigma: float, shape: tuple[int, ...]) -> np.ndarray:
    if sigma == 0.0:
        return np.zeros(shape)
    return np.random.default_rng([seed, _STREAM[stream]]).normal(0.0, sigma, shape)


def sensor_messages(motion: RigMotion, mean_level: float, start_ns: int, end_ns: int, seed: int
                    ) -> list[tuple[int, str, Any]]:
    """``(stamp_ns, topic, message)`` of every sensor ``motion.sensors`` names (module docstring);
    ``seed`` is used where the motion gives none."""
    seed = motion.seed if motion.seed is not None else int(seed)
    out: list[tuple[int, str, Any]] = []
    for sensor in motion.sensors:
        rate = {'imu': motion.imu_rate, 'pressure': motion.pressure_rate, 'odom': motion.odom_rate}[sensor]
        stamps = sample_stamps(start_ns, end_ns, rate)
        t = (stamps - start_ns) * 1e-9
        rot, trans = motion.pose(t)
        if sensor == 'pressure':
            sigma = motion.pressure_noise_pa
            p = P_ATM + RHO * GRAVITY * (mean_level - trans[:, 2]) + _noise(seed, sensor, sigma, t.shape)
            out += [(int(s), TOPICS[sensor], fluid_pressure(v, int(s), RIG_FRAME, variance=max(sigma ** 2, _TINY)))
                    for s, v in zip(stamps, p)]
            continue
        omega = motion.angular_velocity(t)
        if sensor == 'imu':
            sigma = np.radians(motion.imu_noise_deg)
            q = matrix_to_quaternion(rot @ rotation_vector_matrix(_noise(seed, sensor, sigma, t.shape + (3,))))
            force = np.einsum('nji,nj->ni', rot, motion.acceleration(t) + [0.0, 0.0, GRAVITY])
            out += [(int(s), TOPICS[sensor], _imu(qq, int(s), max(sigma ** 2, _TINY), w, f))
                    for s, qq, w, f in zip(stamps, q, omega, force)]
        else:
            sm, sr = motion.odom_noise_m, np.radians(motion.odom_noise_deg)
            noise = _noise(seed, sensor, 1.0, t.shape + (6,))  # position then attitude, unit sigma
            pos = trans + sm * noise[:, :3]
            q = matrix_to_quaternion(rot @ rotation_vector_matrix(sr * noise[:, 3:]))
            cov = np.diag([max(sm ** 2, _TINY)] * 3 + [max(sr ** 2, _TINY)] * 3)
            linear = np.einsum('nji,nj->ni', rot, motion.velocity(t))  # the twist is in the child (rig) frame
            out += [(int(s), TOPICS[sensor], odometry(x, qq, int(s), WORLD_FRAME, RIG_FRAME, pose_covariance=cov,
                                                      linear_velocity=v, angular_velocity=w,
                                                      twist_covariance=np.eye(6) * _TINY))
                    for s, x, qq, v, w in zip(stamps, pos, q, linear, omega)]
    return out


def _imu(q: np.ndarray, stamp_ns: int, variance: float, omega: np.ndarray, force: np.ndarray) -> Any:
    """:func:`~wavy_triangulation.bag.writer.imu` with the orientation's variance, the rates and the specific force."""
    msg = imu(q, stamp_ns, RIG_FRAME)
    vec = type(msg.angular_velocity)
    msg.orientation_covariance = np.eye(3).reshape(-1) * variance
    msg.angular_velocity = vec(x=float(omega[0]), y=float(omega[1]), z=float(omega[2]))
    msg.angular_velocity_covariance = np.eye(3).reshape(-1) * _TINY
    msg.linear_acceleration = vec(x=float(force[0]), y=float(force[1]), z=float(force[2]))
    msg.linear_acceleration_covariance = np.eye(3).reshape(-1) * _TINY
    return msg

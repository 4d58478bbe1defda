"""The rig's motion in the world (a heaving, rolling buoy; a drifting vehicle) and its sensor model.

The optional scenario block ``rig.motion`` (lengths in metres, angles in degrees, frequencies in Hz)::

    motion:
      kind: buoy               # none (default) | buoy | drift
      heave_m: 0.03            # buoy: z = heave_m sin(2 pi heave_hz t + heave_phase_deg)
      heave_hz: 0.45
      roll_deg: 4.0            # buoy and drift: roll = roll_deg sin(2 pi roll_hz t + roll_phase_deg)
      roll_hz: 0.33
      pitch_deg: 3.0           # likewise (drift: 0 unless given)
      pitch_hz: 0.27
      yaw_deg: 0.0             # buoy: an optional yaw sinusoid (yaw_hz, yaw_phase_deg)
      # drift: forward_mps (along the rig's heading), sideways_mps (along its left, +y),
      #        yaw_rate_dps, heading_deg (the heading at t = 0)
      imu_rate: 100            # Hz of /rig/imu, /rig/odom, /rig/pressure
      odom_rate: 50
      pressure_rate: 20
      imu_noise_deg: 0.05      # white noise on the attitude (per axis, 1 sigma)
      odom_noise_m: 0.002      # white noise on the odometry's position, per axis
      odom_noise_deg: 0.05     # and on its attitude
      pressure_noise_pa: 5.0
      sensors: [imu, pressure, odom]   # written to the bag (buoy default; drift: [odom, imu])
      seed: 0                  # of the sensor noise (default: simulate's seed)

World frame ``odom`` (REP 103: gravity-aligned, +z up), rig body frame ``rig``; the attitude is
``R_world_rig = Rz(yaw) Ry(pitch) Rx(roll)``. A buoy only heaves (no horizontal motion). A drifting
vehicle moves at a constant velocity ``(forward, sideways)`` in its own horizontal frame while its
heading turns at a constant rate, so its path is an arc, integrated in closed form:
``x + i y = (forward + i sideways) e^{i psi0} t e^{i w t / 2} sinc(w t / 2)``. Everything is
analytic and vectorised over ``t``, with exact first derivatives (angular velocity in the body
frame, velocity) and the world acceleration.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ..errors import InputError

KINDS = ('none', 'buoy', 'drift')
SENSORS = ('imu', 'pressure', 'odom')
_SENSOR_KEYS = ('imu_rate', 'odom_rate', 'pressure_rate', 'imu_noise_deg', 'odom_noise_m', 'odom_noise_deg',
                'pressure_noise_pa', 'sensors', 'seed')
_SWAY = ('roll_deg', 'roll_hz', 'roll_phase_deg', 'pitch_deg', 'pitch_hz', 'pitch_phase_deg')
_KEYS = {
    'none': (),
    'buoy': ('heave_m', 'heave_hz', 'heave_phase_deg') + _SWAY + ('yaw_deg', 'yaw_hz', 'yaw_phase_deg'),
    'drift': ('forward_mps', 'sideways_mps', 'yaw_rate_dps', 'heading_deg') + _SWAY,
}
_DEFAULTS: dict[str, dict[str, Any]] = {
    'none': {},
    'buoy': dict(heave_m=0.03, heave_hz=0.45, roll_deg=4.0, roll_hz=0.33, pitch_deg=3.0, pitch_hz=0.27,
                 sensors=('imu', 'pressure', 'odom')),
    'drift': dict(forward_mps=0.12, sideways_mps=0.03, yaw_rate_dps=3.0, roll_deg=2.0, roll_hz=0.3,
                  sensors=('odom', 'imu')),
}
_MAX_TILT_DEG = 30.0  # roll or pitch amplitude: a rig looking up, not a capsizing one
_MAX_RATE_HZ = 1000.0


@dataclass(frozen=True)
class RigMotion:
    """``rig.motion`` of a scenario (module docstring), in the file's units; :meth:`pose` and
    its derivatives are analytic. ``kind`` none is the rig at rest: the rig frame is the world.
    The defaults of a file's buoy and drift are :func:`motion_from_spec`'s (the fields here
    default to no motion)."""

    kind: str = 'none'
    heave_m: float = 0.0
    heave_hz: float = 0.0
    heave_phase_deg: float = 0.0
    roll_deg: float = 0.0
    roll_hz: float = 0.0
    roll_phase_deg: float = 0.0
    pitch_deg: float = 0.0
    pitch_hz: float = 0.0
    pitch_phase_deg: float = 0.0
    yaw_deg: float = 0.0
    yaw_hz: float = 0.0
    yaw_phase_deg: float = 0.0
    forward_mps: float = 0.0
    sideways_mps: float = 0.0
    yaw_rate_dps: float = 0.0
    heading_deg: float = 0.0
    imu_rate: float = 100.0
    odom_rate: float = 50.0
    pressure_rate: float = 20.0
    imu_noise_deg: float = 0.05
    odom_noise_m: float = 0.002
    odom_noise_deg: float = 0.05
    pressure_noise_pa: float = 5.0
    sensors: tuple[str, ...] = field(default=())
    seed: int | None = None

    @property
    def moving(self) -> bool:
        return self.kind != 'none'

    # ----------------------------------------------------------------- angles
    def _sines(self, t: np.ndarray, amp_deg: float, hz: float, phase_deg: float) -> tuple[np.ndarray, np.ndarray]:
        w = 2.0 * np.pi * hz
        arg = w * t + np.radians(phase_deg)
        a = np.radians(amp_deg)
        return a * np.sin(arg), a * w * np.cos(arg)

    def angles(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Roll, pitch, yaw (rad), stacked (..., 3), and their time derivatives (..., 3)."""
        t = np.asarray(t, dtype=np.float64)
        roll, droll = self._sines(t, self.roll_deg, self.roll_hz, self.roll_phase_deg)
        pitch, dpitch = self._sines(t, self.pitch_deg, self.pitch_hz, self.pitch_phase_deg)
        if self.kind == 'drift':
            rate = np.radians(self.yaw_rate_dps)
            yaw, dyaw = np.radians(self.heading_deg) + rate * t, np.full(t.shape, rate)
        else:
            yaw, dyaw = self._sines(t, self.yaw_deg, self.yaw_hz, self.yaw_phase_deg)
        return np.stack([roll, pitch, yaw], axis=-1), np.stack([droll, dpitch, dyaw], axis=-1)

    # ------------------------------------------------------------------- pose
    def pose(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``R_world_rig`` (..., 3, 3) and ``t_world_rig`` (..., 3) at times ``t`` (s, (...))."""
        t = np.asarray(t, dtype=np.float64)
        if not self.moving:
            return np.broadcast_to(np.eye(3), t.shape + (3, 3)).copy(), np.zeros(t.shape + (3,))
        rpy, _ = self.angles(t)
        return rotation_rpy(rpy), self.position(t)

    def position(self, t: float | np.ndarray) -> np.ndarray:
        """``t_world_rig`` (..., 3): the rig origin in the world."""
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros(t.shape + (3,))
        if self.kind == 'buoy':
            out[..., 2] = self.heave_m * np.sin(2.0 * np.pi * self.heave_hz * t + np.radians(self.heave_phase_deg))
        elif self.kind == 'drift':
            w, psi0 = np.radians(self.yaw_rate_dps), np.radians(self.heading_deg)
            half = 0.5 * w * t
            arc = t * np.sinc(half / np.pi)  # t sin(w t / 2) / (w t / 2): the chord of the turn, exact at w = 0
            c, s = arc * np.cos(psi0 + half), arc * np.sin(psi0 + half)  # int_0^t cos(psi), int_0^t sin(psi)
            u, v = self.forward_mps, self.sideways_mps
            out[..., 0] = u * c - v * s
            out[..., 1] = u * s + v * c
        return out

    def velocity(self, t: float | np.ndarray) -> np.ndarray:
        """``d t_world_rig / dt`` (..., 3), world frame."""
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros(t.shape + (3,))
        if self.kind == 'buoy':
            w = 2.0 * np.pi * self.heave_hz
            out[..., 2] = self.heave_m * w * np.cos(w * t + np.radians(self.heave_phase_deg))
        elif self.kind == 'drift':
            psi = np.radians(self.heading_deg) + np.radians(self.yaw_rate_dps) * t
            u, v = self.forward_mps, self.sideways_mps
            out[..., 0] = u * np.cos(psi) - v * np.sin(psi)
            out[..., 1] = u * np.sin(psi) + v * np.cos(psi)
        return out

    def acceleration(self, t: float | np.ndarray) -> np.ndarray:
        """``d^2 t_world_rig / dt^2`` (..., 3), world frame (gravity not included)."""
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros(t.shape + (3,))
        if self.kind == 'buoy':
            w = 2.0 * np.pi * self.heave_hz
            out[..., 2] = -self.heave_m * w * w * np.sin(w * t + np.radians(self.heave_phase_deg))
        elif self.kind == 'drift':
            rate = np.radians(self.yaw_rate_dps)
            psi = np.radians(self.heading_deg) + rate * t
            u, v = self.forward_mps, self.sideways_mps
            out[..., 0] = -rate * (u * np.sin(psi) + v * np.cos(psi))
            out[..., 1] = rate * (u * np.cos(psi) - v * np.sin(psi))
        return out

    def angular_velocity(self, t: float | np.ndarray) -> np.ndarray:
        """The body-frame angular velocity (..., 3) rad/s: ``R^T dR/dt = [omega]x`` (what a gyro reads)."""
        (roll, pitch, _), (dr, dp, dy) = (np.moveaxis(a, -1, 0) for a in self.angles(t))
        return np.stack([dr - dy * np.sin(pitch),
                         dp * np.cos(roll) + dy * np.cos(pitch) * np.sin(roll),
                         -dp * np.sin(roll) + dy * np.cos(pitch) * np.cos(roll)], axis=-1)


def rotation_rpy(rpy: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (..., 3, 3) of angles (..., 3) in rad (vectorised
    ``geometry.rotations.rotation_from_rpy``)."""
    r, p, y = np.moveaxis(np.asarray(rpy, dtype=np.float64), -1, 0)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
        np.stack([-sp, cp * sr, cp * cr], axis=-1),
    ], axis=-2)


def rotation_vector_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (Rodrigues; exact identity at 0)."""
    v = np.asarray(rotvec, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1)[..., None, None]
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    safe = np.where(angle > 0, angle, 1.0)
    a = np.where(angle > 0, np.sin(safe) / safe, 1.0)
    b = np.where(angle > 0, (1.0 - np.cos(safe)) / (safe * safe), 0.5)
    return np.eye(3) + a * k + b * (k @ k)


def _number(spec: Mapping[str, Any], key: str, default: float, *, low: float | None = None,
            high: float | None = None, positive: bool = False) -> float:
    value = spec.get(key, default)
    where = f'scenario rig.motion.{key}'
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InputError(f'{where} must be a finite number, got {value!r}')
    value = float(value)
    if positive and not value > 0:
        raise InputError(f'{where} must be > 0, got {value:g}')
    if low is not None and value < low:
        raise InputError(f'{where} must be >= {low:g}, got {value:g}')
    if high is not None and value > high:
        raise InputError(f'{where} must be <= {high:g}, got {value:g}')
    return value


def motion_from_spec(spec: object) -> RigMotion:
    """The validated ``rig.motion`` block (None or absent: at rest); errors name the field."""
    if spec is None:
        return RigMotion()
    if not isinstance(spec, Mapping):
        raise InputError(f'scenario rig.motion must be a mapping, got {spec!r}')
    kind = spec.get('kind', 'none')
    if kind not in KINDS:
        raise InputError(f"scenario rig.motion.kind must be one of {', '.join(KINDS)}, got {kind!r}")
    known = _KEYS[kind] + (_SENSOR_KEYS if kind != 'none' else ())
    unknown = sorted(str(k) for k in set(spec) - set(known) - {'kind'})
    if unknown:
        raise InputError(f'scenario rig.motion has unknown keys {unknown} for kind {kind} '
                         f'(known: kind{"".join(", " + k for k in known)})')
    if kind == 'none':
        return RigMotion()
    defaults = {f.name: f.default for f in fields(RigMotion)} | _DEFAULTS[kind]
    values: dict[str, Any] = {'kind': kind}
    for key in _KEYS[kind]:
        if key.endswith('_hz') or key in ('heave_m',):
            values[key] = _number(spec, key, defaults[key], low=0.0)
        elif key in ('roll_deg', 'pitch_deg'):
            values[key] = _number(spec, key, defaults[key], low=0.0, high=_MAX_TILT_DEG)
        elif key == 'yaw_deg':
            values[key] = _number(spec, key, defaults[key], low=0.0, high=180.0)
        else:
            values[key] = _number(spec, key, defaults[key])
    for key in ('imu_rate', 'odom_rate', 'pressure_rate'):
        values[key] = _number(spec, key, defaults[key], positive=True, high=_MAX_RATE_HZ)
    for key in ('imu_noise_deg', 'odom_noise_m', 'odom_noise_deg', 'pressure_noise_pa'):
        values[key] = _number(spec, key, defaults[key], low=0.0)
    sensors = spec.get('sensors', list(defaults['sensors']))
    if not isinstance(sensors, (list, tuple)) or not all(isinstance(s, str) and s in SENSORS for s in sensors) \
            or len(set(sensors)) != len(sensors):
        raise InputError(f"scenario rig.motion.sensors must be a list of distinct names among "
                         f"{', '.join(SENSORS)}, got {sensors!r}")
    values['sensors'] = tuple(sensors)
    seed = spec.get('seed')
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise InputError(f'scenario rig.motion.seed must be an integer >= 0, got {seed!r}')
    values['seed'] = seed
    return RigMotion(**values)

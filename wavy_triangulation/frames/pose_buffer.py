"""The rig pose at any image stamp, from timestamped pose samples (odometry, or IMU attitude plus depth).

Pose samples arrive at their own rate (IMU 50-200 Hz, odometry 10-100 Hz) and the cameras' stamps fall
between them, a few ms apart from each other. :class:`PoseBuffer` keeps the samples of the last
``horizon_s`` seconds, sorted by stamp, and gives the pose at a stamp by interpolation between the two
samples around it: ``slerp`` of the attitude (Shoemake 1985) and linear in the position. What it will not
do is one clear reason, never a guessed pose:

* a stamp before the first sample, or more than ``max_age_s`` after the newest (the source stopped or
  lags): no pose; within ``max_age_s`` after the newest the newest is held (a live frame is not delayed
  for the next sample);
* two samples around the stamp more than ``max_gap_s`` apart (the source dropped out): no pose;
* a step between consecutive samples larger than ``jump_m`` or ``jump_rad`` (an odometry reset, a
  re-initialised filter): a *discontinuity*: the samples before it are dropped and ``epoch`` counts up,
  so whoever holds world-frame state made under the old epoch (landmarks) knows to start anew.

Samples that are not finite, not a rotation, duplicated or older than the horizon are refused with a
line naming the problem; the buffer keeps what it had. No ROS: the caller unpacks the messages.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import GeometryError
from ..geometry.rotations import quaternion_to_matrix, slerp, unit_quaternion
from ..settings.table import default

_NS = 1e-9


@dataclass(frozen=True)
class PoseBufferParams:
    """Limits of :class:`PoseBuffer` (module docstring; validated on construction). The defaults are the
    settings table's ``pose.max_age``, ``pose.max_gap``, ``pose.jump_m``, ``pose.jump_rad``."""

    max_age_s: float = default('pose.max_age')
    max_gap_s: float = default('pose.max_gap')
    jump_m: float = default('pose.jump_m')
    jump_rad: float = default('pose.jump_rad')
    horizon_s: float = 10.0

    def __post_init__(self) -> None:
        for name in ('max_age_s', 'max_gap_s', 'jump_m', 'jump_rad', 'horizon_s'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f'PoseBufferParams.{name} must be a positive number, got {value!r}')
        if self.horizon_s < self.max_gap_s:
            raise ValueError(f'PoseBufferParams.horizon_s ({self.horizon_s}) must be >= max_gap_s '
                             f'({self.max_gap_s}): a gap is only seen inside the horizon')


@dataclass(frozen=True)
class RigPose:
    """The rig body frame in the world frame at ``stamp_ns``: ``rotation`` ``R_world_rig`` (3, 3),
    ``translation`` ``t_world_rig`` (3,) (the rig origin in the world), ``epoch`` the buffer's
    discontinuity count when it was made (poses of different epochs are not comparable)."""

    stamp_ns: int
    rotation: np.ndarray
    translation: np.ndarray
    epoch: int = 0


@dataclass
class PoseBuffer:
    """Pose samples of one source, and the pose at any stamp (module docstring)."""

    params: PoseBufferParams = field(default_factory=PoseBufferParams)
    epoch: int = 0

    def __post_init__(self) -> None:
        self._stamps = np.zeros(0, np.int64)
        self._quats = np.zeros((0, 4))
        self._trans = np.zeros((0, 3))

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def newest_ns(self) -> int | None:
        return int(self._stamps[-1]) if len(self._stamps) else None

    def clear(self) -> None:
        """Forget every sample (the epoch stays)."""
        self.__post_init__()

    def add(self, stamp_ns: int, quaternion: np.ndarray, translation: np.ndarray) -> str | None:
        """Keep one sample: attitude ``quaternion`` (4,) ``(x, y, z, w)`` of the rig in the world and the rig
        origin ``translation`` (3,) in the world. Returns None, or the line saying why it was refused or that
        it starts a new epoch (a discontinuity; the sample itself is kept)."""
        stamp = int(stamp_ns)
        t = np.asarray(translation, dtype=np.float64).reshape(-1)
        if t.shape != (3,) or not np.isfinite(t).all():
            return f'pose sample at {stamp * _NS:.3f} s refused: the position is not 3 finite numbers ({t.tolist()})'
        try:
            q = unit_quaternion(quaternion, name='the attitude')
        except GeometryError as exc:
            return f'pose sample at {stamp * _NS:.3f} s refused: {exc}'
        if len(self._stamps) and stamp < self._stamps[-1] - self.params.horizon_s / _NS:
            return (f'pose sample at {stamp * _NS:.3f} s refused: older than the {self.params.horizon_s:g} s kept '
                    f'(newest {self._stamps[-1] * _NS:.3f} s)')
        i = int(np.searchsorted(self._stamps, stamp))
        if i < len(self._stamps) and self._stamps[i] == stamp:
            return f'pose sample at {stamp * _NS:.3f} s refused: a sample with this stamp is already kept'
        problem = None
        if i > 0 and self._jump(i - 1, q, t):
            if i < len(self._stamps):  # an old sample breaking the sequence is more likely wrong than the others
                return f'pose sample at {stamp * _NS:.3f} s refused: out of order and off its neighbours'
            step, angle = self._step(i - 1, q, t)
            problem = (f'rig pose jumped by {step:.3f} m / {np.degrees(angle):.1f} deg between '
                       f'{self._stamps[i - 1] * _NS:.3f} s and {stamp * _NS:.3f} s (odometry reset?): new landmarks '
                       f'from here (limits jump_m {self.params.jump_m:g} m, jump_rad {self.params.jump_rad:g})')
            self.clear()
            self.epoch += 1
            i = 0
        elif i < len(self._stamps) and self._jump(i, q, t):
            return f'pose sample at {stamp * _NS:.3f} s refused: out of order and off its neighbours'
        self._stamps = np.insert(self._stamps, i, stamp)
        self._quats = np.insert(self._quats, i, q, axis=0)
        self._trans = np.insert(self._trans, i, t, axis=0)
        keep = self._stamps >= self._stamps[-1] - self.params.horizon_s / _NS
        if not keep.all():
            self._stamps, self._quats, self._trans = self._stamps[keep], self._quats[keep], self._trans[keep]
        return problem

    def _step(self, i: int, q: np.ndarray, t: np.ndarray) -> tuple[float, float]:
        step = float(np.linalg.norm(t - self._trans[i]))
        angle = float(2.0 * np.arccos(np.clip(abs(float(np.dot(q, self._quats[i]))), 0.0, 1.0)))
        return step, angle

    def _jump(self, i: int, q: np.ndarray, t: np.ndarray) -> bool:
        step, angle = self._step(i, q, t)
        return step > self.params.jump_m or angle > self.params.jump_rad

    def at(self, stamp_ns: int) -> RigPose | str:
        """The pose at ``stamp_ns`` (module docstring), or the line saying why there is none."""
        where = bracket(self._stamps, int(stamp_ns), self.params, thing='rig pose', sample='pose sample')
        if isinstance(where, str):
            return where
        i, j, s = where
        q = self._quats[i] if i == j else slerp(self._quats[i], self._quats[j], s)
        t = (1.0 - s) * self._trans[i] + s * self._trans[j]
        return RigPose(int(stamp_ns), quaternion_to_matrix(q), t, self.epoch)


def bracket(stamps: np.ndarray, stamp: int, params: PoseBufferParams, *, thing: str, sample: str,
            first: str | None = None) -> tuple[int, int, float] | str:
    """Where ``stamp`` falls among the sorted sample ``stamps`` (N,): ``(i, j, s)``, the value there being
    ``(1 - s) v_i + s v_j`` (``i == j``: the newest, held within ``max_age_s``), or the line saying why
    there is none (no sample, before the first, stale, a gap: module docstring). ``thing`` and
    ``sample`` name what is interpolated and its samples in that line (``first``: the words for none at
    all, default ``thing``)."""
    if not len(stamps):
        return f'no {first or thing} yet for the frame at {stamp * _NS:.3f} s'
    if stamp < stamps[0]:
        return f'no {thing} for the frame at {stamp * _NS:.3f} s: before the first {sample} kept ({stamps[0] * _NS:.3f} s)'
    if stamp >= stamps[-1]:
        age = (stamp - int(stamps[-1])) * _NS
        if age > params.max_age_s:
            return (f'no {thing} for the frame at {stamp * _NS:.3f} s: the newest {sample} is {age:.3f} s older '
                    f'(max_age {params.max_age_s:g} s)')
        return len(stamps) - 1, len(stamps) - 1, 0.0
    j = int(np.searchsorted(stamps, stamp, side='right'))
    t0, t1 = int(stamps[j - 1]), int(stamps[j])
    gap = (t1 - t0) * _NS
    if gap > params.max_gap_s:
        return (f'no {thing} for the frame at {stamp * _NS:.3f} s: the {sample}s around it are {gap:.3f} s apart '
                f'(max_gap {params.max_gap_s:g} s)')
    return j - 1, j, (stamp - t0) / (t1 - t0)

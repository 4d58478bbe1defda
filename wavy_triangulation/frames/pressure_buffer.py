"""The water pressure at any image stamp, from timestamped readings (no ROS).

A moving rig's depth changes between two pressure readings, so the pressure of a camera's image is
interpolated linearly between the readings around its stamp, not taken from the latest one. The
rules are those of :class:`~wavy_triangulation.frames.pose_buffer.PoseBuffer` (its
:class:`~wavy_triangulation.frames.pose_buffer.PoseBufferParams`): a stamp before the first reading
or more than ``max_age_s`` after the newest has none (within ``max_age_s`` the newest is held), two
readings around it more than ``max_gap_s`` apart give none; readings older than ``horizon_s`` before
the newest are forgotten. Each "none" is the line saying why.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .pose_buffer import PoseBufferParams, bracket

_NS = 1e-9


@dataclass
class PressureBuffer:
    """Pressure readings (Pa) of one sensor, and the pressure at any stamp (module docstring)."""

    params: PoseBufferParams = field(default_factory=PoseBufferParams)

    def __post_init__(self) -> None:
        self._stamps = np.zeros(0, np.int64)
        self._values = np.zeros(0)

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def newest_ns(self) -> int | None:
        return int(self._stamps[-1]) if len(self._stamps) else None

    def clear(self) -> None:
        self.__post_init__()

    def add(self, stamp_ns: int, pressure_pa: float) -> str | None:
        """Keep one reading (a valid pressure: the caller checks it); None, or why it was not kept."""
        stamp = int(stamp_ns)
        if not np.isfinite(pressure_pa):
            return f'pressure reading at {stamp * _NS:.3f} s refused: not a finite number ({pressure_pa!r})'
        if len(self._stamps) and stamp < self._stamps[-1] - self.params.horizon_s / _NS:
            return (f'pressure reading at {stamp * _NS:.3f} s refused: older than the {self.params.horizon_s:g} s '
                    f'kept (newest {self._stamps[-1] * _NS:.3f} s)')
        i = int(np.searchsorted(self._stamps, stamp))
        if i < len(self._stamps) and self._stamps[i] == stamp:
            return None  # the same reading twice (a bag's duplicate): nothing new
        self._stamps = np.insert(self._stamps, i, stamp)
        self._values = np.insert(self._values, i, float(pressure_pa))
        keep = self._stamps >= self._stamps[-1] - self.params.horizon_s / _NS
        if not keep.all():
            self._stamps, self._values = self._stamps[keep], self._values[keep]
        return None

    def at(self, stamp_ns: int) -> float | str:
        """The pressure (Pa) at ``stamp_ns``, linear between the readings around it, or why there is none."""
        where = bracket(self._stamps, int(stamp_ns), self.params, thing='pressure', sample='reading',
                        first='pressure reading')
        if isinstance(where, str):
            return where
        i, j, s = where
        return float((1.0 - s) * self._values[i] + s * self._values[j])

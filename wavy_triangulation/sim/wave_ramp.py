"""A sea state that changes during the sequence: the wave elevation ramped in time.

A ramp ``(start_s t0, duration_s T, factor F)`` multiplies the elevation of a surface by

    a(t) = 1 + (F - 1) clip((t - t0) / T, 0, 1)

(1 before ``t0``, linear to ``F`` at ``t0 + T``, ``F`` after), so the ramped surface is

    eta_r(x, y, t) = a(t) eta(x, y, t),   grad eta_r(x, y, t) = a(t) grad eta(x, y, t)

(``a`` does not depend on x, y). The slopes, and with them the refractive distortion
(about linear in the slopes at these angles), grow by ``F`` over ``T`` seconds. Every user of
the scenario's surface (renderer, true distorted pixels, ``pixel_truth``, the statistics)
queries it through :class:`RampedSurface`, so all of them see the same ramped sea. Scenario
YAML: ``waves: {..., ramp: {start_s: 0.0, duration_s: 20.0, factor: 4.0}}`` (``start_s``
defaults to 0).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from numbers import Real
from typing import Mapping

import numpy as np

from ..errors import InputError
from .ray_tracer import HeightField, height_and_slopes
from .wave_surface import SurfaceStatistics, WaveParameters

RAMP_KEYS = ('start_s', 'duration_s', 'factor')


def _checked(name: str, value: object, minimum: float, strict: bool) -> float:
    """``value`` as a float if it is a finite real number ``>= minimum`` (``> minimum`` when ``strict``)."""
    ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < minimum or (strict and value == minimum):
        bound = f'{"> " if strict else ">= "}{minimum:g}'
        raise InputError(f'{name} must be a finite number {bound}, got {value!r}')
    return float(value)


@dataclass(frozen=True)
class HeightRamp:
    """The elevation factor ``a(t) = 1 + (factor - 1) clip((t - start_s) / duration_s, 0, 1)``.

    ``start_s`` >= 0 (s), ``duration_s`` > 0 (s), ``factor`` > 0 (``a`` after the ramp; < 1 calms the sea)."""

    start_s: float = 0.0
    duration_s: float = 20.0
    factor: float = 4.0

    def __post_init__(self) -> None:
        _checked('ramp.start_s', self.start_s, 0.0, strict=False)
        _checked('ramp.duration_s', self.duration_s, 0.0, strict=True)
        _checked('ramp.factor', self.factor, 0.0, strict=True)

    def __call__(self, t: float | np.ndarray) -> float | np.ndarray:
        """``a(t)`` for a time ``t`` (s) or an array of them (same shape)."""
        frac = np.clip((np.asarray(t, dtype=np.float64) - self.start_s) / self.duration_s, 0.0, 1.0)
        a = 1.0 + (self.factor - 1.0) * frac
        return float(a) if a.ndim == 0 else a


def ramp_from_spec(spec: object) -> HeightRamp:
    """The ``waves.ramp`` mapping of a scenario, validated: one InputError naming the field."""
    if not isinstance(spec, Mapping):
        raise InputError(f'scenario waves.ramp must be a mapping {{start_s, duration_s, factor}}, got {spec!r}')
    unknown = sorted(set(spec) - set(RAMP_KEYS))
    if unknown:
        raise InputError(f'scenario waves.ramp has unknown keys {unknown} (known: {", ".join(RAMP_KEYS)})')
    missing = [k for k in ('duration_s', 'factor') if k not in spec]
    if missing:
        raise InputError(f'scenario waves.ramp lacks {", ".join(missing)} (start_s defaults to 0)')
    try:
        return HeightRamp(**{k: spec[k] for k in RAMP_KEYS if k in spec})
    except InputError as exc:
        raise InputError(f'scenario waves.{exc}') from None


class RampedSurface:
    """``eta_r(x, y, t) = a(t) eta(x, y, t)`` of a ``surface`` (``ray_tracer.HeightField``) and a :class:`HeightRamp`.

    Point queries, grids and grid statistics of the wrapped surface, each scaled by ``a(t)``
    (heights and slopes alike); ``parameters`` are the wrapped surface's (those of ``a = 1``)."""

    def __init__(self, surface: HeightField, ramp: HeightRamp) -> None:
        if not isinstance(ramp, HeightRamp):
            raise TypeError(f'ramp must be a HeightRamp, got {type(ramp).__name__}')
        self.surface = surface
        self.ramp = ramp

    @property
    def parameters(self) -> WaveParameters | None:
        return getattr(self.surface, 'parameters', None)

    def factor(self, t: float) -> float:
        """``a(t)`` of the ramp."""
        return float(self.ramp(t))

    def height(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        """``a(t) eta(x, y, t)`` (metres)."""
        return self.factor(t) * self.surface.height(x, y, t)

    def slopes(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``a(t) (d eta/dx, d eta/dy)``."""
        a = self.factor(t)
        ex, ey = self.surface.slopes(x, y, t)
        return a * ex, a * ey

    def height_and_slopes(self, x: np.ndarray, y: np.ndarray, t: float
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``a(t) (eta, eta_x, eta_y)`` in one pass of the wrapped surface."""
        a = self.factor(t)
        eta, ex, ey = height_and_slopes(self.surface, x, y, t)
        return a * eta, a * ex, a * ey

    def normals(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        """Upward unit normals (..., 3) = (-eta_r,x, -eta_r,y, 1) / |.| of the ramped surface."""
        hx, hy = self.slopes(x, y, t)
        n = np.stack([-hx, -hy, np.ones_like(hx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def height_grid(self, t: float) -> np.ndarray:
        """``a(t) eta`` at the wrapped surface's grid nodes (a new array)."""
        return self.factor(t) * self.surface.height_grid(t)

    def slope_grid(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``a(t) (d eta/dx, d eta/dy)`` at the nodes (new arrays)."""
        a = self.factor(t)
        ex, ey = self.surface.slope_grid(t)
        return a * ex, a * ey

    def statistics(self, t: float = 0.0) -> SurfaceStatistics:
        """The wrapped surface's grid statistics at ``t`` with heights and slopes times ``a(t)`` (Cox-Munk kept)."""
        st = self.surface.statistics(t)
        a = self.factor(t)
        return dataclasses.replace(st, rms_height=a * st.rms_height, peak_to_peak=a * st.peak_to_peak,
                                   rms_slope_x=a * st.rms_slope_x, rms_slope_y=a * st.rms_slope_y,
                                   rms_slope_upwind=a * st.rms_slope_upwind,
                                   rms_slope_crosswind=a * st.rms_slope_crosswind)

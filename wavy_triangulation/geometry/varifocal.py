"""Pixel-wise varifocal camera model: fast forward projection through a flat port.

"A pixel-wise varifocal camera model ... flat housings" §4, generalised from
two layers (air gap ``d_a``, glass ``d_g``) to any stack of ``k`` layers. In
the virtual camera ``C_v`` the screen is the outer port surface ``S_g`` and
the ray leaving ``S_g`` at radius ``r_g`` comes from the virtual centre
``(0, -f(r_g))`` on the axis (eq. 4-8). ``f`` is radially symmetric, so it is
tabulated once per housing (:class:`VarifocalTable`).

Forward projection of a point at ``(r_q, z_q)`` (radial, axial from ``S_g``):

1. recurrence (eq. 10) for the start, ``r_{j+1} = r_q f(r_j) / (z_q + f(r_j))``
   from ``f(0)``, read through the table;
2. Newton on ``E(r_w) = E_b(r_w) - E_f(r_w)`` (eq. 14-16), ``r_w = sin(theta_w)``:

       E_b = sum_i d_i mu_w r_w / sqrt(mu_i^2 - mu_w^2 r_w^2)        (eq. 15)
       E_f = r_q - z_q r_w / sqrt(1 - r_w^2)                         (eq. 14)
       E'  = sum_i d_i mu_w mu_i^2 / (mu_i^2 - mu_w^2 r_w^2)^(3/2)
             + z_q / (1 - r_w^2)^(3/2)                               (eq. 17)

   ``E`` is increasing and convex (eq. 18), so Newton converges globally
   (the paper's proof) and quadratically. The start from the recurrence lies
   below the root, so the first step overshoots; for very wide rays it can
   land past the pole of ``E_b`` (``mu_w r_w -> min mu_i``), and is then pulled
   back half-way to the pole, which is still above the root.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import GeometryError
from .flat_port import FlatPortHousing

_TABLE_SIZE = 4096


@dataclass(frozen=True)
class VarifocalTable:
    """The radial table ``f(r_g)`` of a housing, built once (§4.1)."""

    housing: FlatPortHousing
    radius: np.ndarray = field(init=False, repr=False)
    focal: np.ndarray = field(init=False, repr=False)
    invariant: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        h = self.housing
        if h.num_layers == 0:
            raise GeometryError('VarifocalTable: a housing without layers has no varifocal table')
        p_max = min(h.max_invariant, h.outer_index) * (1.0 - 1e-9)
        # dense near the edge of the field, where r_g(p) grows fastest
        u = np.linspace(0.0, 1.0, _TABLE_SIZE)
        p = p_max * np.sin(0.5 * np.pi * u)
        radius = h.radial_offset(p)
        focal = h.total_thickness - h.axis_crossing(p)
        for name, arr in (('radius', radius), ('focal', focal), ('invariant', p)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def focal_length(self, r_g: np.ndarray) -> np.ndarray:
        """``f(r_g)``, linearly interpolated in the table."""
        return np.interp(r_g, self.radius, self.focal)

    def invariant_at(self, r_g: np.ndarray) -> np.ndarray:
        """Snell invariant of the ray leaving the port at radius ``r_g``."""
        return np.interp(r_g, self.radius, self.invariant)


def _energy(housing: FlatPortHousing, r_w: np.ndarray, r_q: np.ndarray,
            z_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``E(r_w)`` and ``E'(r_w)`` of eq. 16-17, for any number of layers."""
    mu_w = housing.outer_index
    pw = mu_w * r_w
    e_val = z_q * r_w / np.sqrt(1.0 - r_w * r_w) - r_q
    e_der = z_q / (1.0 - r_w * r_w) ** 1.5
    for d, mu in zip(housing.distances, housing.indices):
        g = mu * mu - pw * pw
        e_val = e_val + d * pw / np.sqrt(g)
        e_der = e_der + d * mu_w * mu * mu / (g * np.sqrt(g))
    return e_val, e_der


def varifocal_project(
    table: VarifocalTable,
    points: np.ndarray,
    *,
    recurrence_steps: int = 3,
    newton_iterations: int | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Camera-frame points in the outer medium (..., 3) -> unit camera rays (..., 3).

    Args:
        table: the housing's varifocal table.
        recurrence_steps: eq. 10 steps for the initial guess.
        newton_iterations: fixed number of Newton steps, or None to iterate
            until ``|dr_w| < 1e-15`` (at most 60).

    Returns:
        ``(rays, valid, newton_steps_taken)``.
    """
    housing = table.housing
    u_x, u_y, e_r = housing.por_coordinates(points)
    r_q, z_q = u_x, u_y - housing.total_thickness
    valid = z_q > 0.0
    f = np.full_like(r_q, table.focal[0])
    r_g = r_q * f / (z_q + f)
    for _ in range(recurrence_steps - 1):
        f = table.focal_length(r_g)
        r_g = r_q * f / (z_q + f)
    mu_w = housing.outer_index
    r_pole = min(min(housing.indices) / mu_w, 1.0)
    r_w = table.invariant_at(r_g) / mu_w
    steps = 0
    for _ in range(60 if newton_iterations is None else newton_iterations):
        e_val, e_der = _energy(housing, r_w, r_q, z_q)
        new = r_w - e_val / e_der
        # E is convex: a step from below may overshoot past the pole of E_b;
        # fall back half-way to it (still right of the root, then monotone).
        new = np.where(new >= r_pole, 0.5 * (r_w + r_pole), new)
        delta, r_w = new - r_w, new
        steps += 1
        if newton_iterations is None and not np.any(np.abs(delta) > 1e-15):
            break
    sin0 = mu_w * r_w / housing.indices[0]
    valid &= np.isfinite(sin0) & (sin0 < 1.0)
    rays = housing.camera_ray(np.where(valid, sin0, np.nan), e_r)
    return rays, valid, steps

"""Flat-port housing: a stack of parallel flat refractive layers (an axial camera).

Agrawal et al. 2012, §2-3. The camera centre is the origin of the camera
optical frame. All interfaces share the unit normal ``n`` (the *axis*), which
points from the camera out into the water. Layer ``i`` (``i = 0 .. k-1``) has
thickness ``d_i`` along the axis and index ``mu_i``; layer 0 is the gap between
the camera centre and the first interface (usually air), so the interfaces sit
at axial distances ``d_0, d_0 + d_1, ...``. ``mu_k`` is the outer medium
(water). A camera with no housing is the stack with ``k = 0``.

Because every interface has the same normal, a light path stays in the plane of
refraction (POR) spanned by the axis and the camera ray, and the Snell
invariant ``p = mu_i sin(theta_i)`` (theta_i measured from the axis) is the
same in every layer. Everything axial reduces to functions of ``p``:

    radial offset at the outer surface   r_g(p) = sum_i d_i p / sqrt(mu_i^2 - p^2)
    axis crossing of the outer ray       z_c(p) = D - r_g(p) / tan(theta_k)
                                                = D - sum_i d_i mu_k cos(theta_k) / sqrt(mu_i^2 - p^2)

with ``D = sum_i d_i``. ``z_c`` is where the water ray, extended backwards,
meets the axis: the pixel-wise virtual centre of the varifocal model
(varifocal paper §4.1, eq. 4-8: ``f = D - z_c`` measured from the outer
surface).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import GeometryError
from .checks import ValueEquality, positive_lengths, refractive_indices, unit_vector
from .small_linalg import dot_const
from .snell import refract


@dataclass(frozen=True, eq=False)
class FlatPortHousing(ValueEquality):
    """Parallel flat layers in front of a camera (all lengths in metres).

    Attributes:
        normal: (3,) axis in the camera optical frame, pointing into the water.
        distances: (k,) ``d_0`` (camera centre to first interface) then the
            layer thicknesses ``d_1 .. d_{k-1}``.
        indices: (k+1,) ``mu_0`` (medium at the camera) .. ``mu_k`` (outside).
    """

    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    distances: tuple[float, ...] = (0.01, 0.01)
    indices: tuple[float, ...] = (1.0, 1.49, 1.333)

    def __post_init__(self) -> None:
        normal = unit_vector(self.normal, name='FlatPortHousing.normal')
        normal.setflags(write=False)
        object.__setattr__(self, 'normal', normal)
        dists = positive_lengths(self.distances, name='FlatPortHousing.distances') if len(
            self.distances) else ()
        idx = refractive_indices(self.indices, name='FlatPortHousing.indices')
        if len(idx) != len(dists) + 1:
            raise GeometryError(
                'FlatPortHousing.indices must have one more entry than distances '
                f'(layers plus the outer medium), got {len(idx)} indices for {len(dists)} distances')
        object.__setattr__(self, 'distances', dists)
        object.__setattr__(self, 'indices', idx)

    @classmethod
    def none(cls, medium_index: float = 1.0, *, normal: Sequence[float] = (0.0, 0.0, 1.0)) -> FlatPortHousing:
        """A bare camera directly in a medium (no refraction before the outer world)."""
        return cls(normal=np.asarray(normal, dtype=float), distances=(), indices=(medium_index,))

    @classmethod
    def single_interface(cls, *, d0: float, mu_in: float = 1.0, mu_out: float = 1.333,
                         normal: Sequence[float] = (0.0, 0.0, 1.0)) -> FlatPortHousing:
        """Agrawal Case 1: one refraction at distance ``d0`` (e.g. a thin port)."""
        return cls(normal=np.asarray(normal, dtype=float), distances=(d0,), indices=(mu_in, mu_out))

    # ----------------------------------------------------------------- scalars
    @property
    def num_layers(self) -> int:
        return len(self.distances)

    @property
    def outer_index(self) -> float:
        return self.indices[-1]

    @property
    def total_thickness(self) -> float:
        """``D``: axial distance from the camera centre to the outer surface."""
        return float(sum(self.distances))

    @property
    def max_invariant(self) -> float:
        """Largest Snell invariant a ray can carry through every medium."""
        return min(self.indices)

    def paraxial_axis_crossing(self) -> float:
        """``z_c(0) = D - sum_i d_i mu_k / mu_i``: the paraxial virtual centre."""
        mu_k = self.outer_index
        return self.total_thickness - sum(d * mu_k / mu for d, mu in zip(self.distances, self.indices))

    # ------------------------------------------------------ radial (POR) maps
    def radial_offset(self, p: np.ndarray) -> np.ndarray:
        """``r_g(p)``: radial distance from the axis where the ray leaves the port."""
        p = np.asarray(p, dtype=np.float64)
        out = np.zeros_like(p)
        for d, mu in zip(self.distances, self.indices):
            out = out + d * p / np.sqrt(mu * mu - p * p)
        return out

    def axis_crossing(self, p: np.ndarray) -> np.ndarray:
        """``z_c(p)``: axial coordinate where the outer ray (extended) meets the axis."""
        p = np.asarray(p, dtype=np.float64)
        mu_k = self.outer_index
        pp = p * p
        acc = 0.0
        for d, mu in zip(self.distances, self.indices):
            acc = acc + d / np.sqrt(mu * mu - pp)
        return self.total_thickness - np.sqrt(mu_k * mu_k - pp) * acc

    def radial_reach(self, tan0: np.ndarray, u_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Radial distance at axial coordinate ``u_y`` of the light path whose
        camera ray has ``tan(theta_0) = tan0``, and its derivative in ``tan0``.

        ``r = sum_{i<k} d_i tan(theta_i) + (u_y - D) tan(theta_k)`` with
        ``tan(theta_i) = x / sqrt(a_i + (a_i - 1) x^2)``, ``a_i = (mu_i/mu_0)^2``
        (Agrawal eq. 9 on the POR). Each term is concave in ``x`` when
        ``mu_i >= mu_0``, so Newton on ``r(x) = u_x`` from below is monotone.
        """
        x = np.asarray(tan0, dtype=np.float64)
        lengths = list(self.distances) + [np.asarray(u_y, dtype=np.float64) - self.total_thickness]
        reach = np.zeros_like(x)
        slope = np.zeros_like(x)
        for length, mu in zip(lengths, self.indices):
            a = (mu / self.indices[0]) ** 2
            g = a + (a - 1.0) * x * x
            sq = np.sqrt(g)
            reach = reach + length * x / sq
            slope = slope + length * a / (g * sq)
        return reach, slope

    # ------------------------------------------- plane-of-refraction helpers
    def por_coordinates(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Camera-frame points (..., 3) -> POR coordinates (Agrawal §4).

        Returns ``(u_x (...), u_y (...), e_r (..., 3))``: the radial distance
        from the axis, the axial coordinate, and the unit radial direction
        (an arbitrary perpendicular for points on the axis).
        """
        pts = np.asarray(points, dtype=np.float64)
        n = self.normal
        u_y = pts @ n
        radial = pts - u_y[..., None] * n
        u_x = np.linalg.norm(radial, axis=-1)
        fallback = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        fallback /= np.linalg.norm(fallback)
        e_r = np.where((u_x > 0.0)[..., None], radial / np.where(u_x > 0.0, u_x, 1.0)[..., None], fallback)
        return u_x, u_y, e_r

    def camera_ray(self, sin_theta0: np.ndarray, e_r: np.ndarray) -> np.ndarray:
        """Unit camera ray (..., 3) at angle ``asin(sin_theta0)`` from the axis towards ``e_r``."""
        s0 = np.asarray(sin_theta0, dtype=np.float64)
        return s0[..., None] * e_r + np.sqrt(np.clip(1.0 - s0 * s0, 0.0, None))[..., None] * self.normal

    # --------------------------------------------------------- back-projection
    def backproject(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Trace camera rays out through every layer (Agrawal eq. 2-3).

        Args:
            rays: (..., 3) unit camera rays in the camera optical frame.

        Returns:
            ``(origins (..., 3), directions (..., 3), valid (...))``: the point on
            the outer surface and the unit direction in the outer medium. Rays
            that miss the port (pointing away from it) or are totally internally
            reflected are NaN with ``valid`` False.
        """
        v = np.asarray(rays, dtype=np.float64)
        n = self.normal
        origin = np.zeros_like(v)
        valid = np.ones(v.shape[:-1], dtype=bool)
        for i, d in enumerate(self.distances):
            cos_t = v @ n
            valid &= cos_t > 0.0
            origin = origin + (d / np.where(cos_t > 0.0, cos_t, np.nan))[..., None] * v
            v, ok = refract(v, n, self.indices[i], self.indices[i + 1])
            valid &= ok
        if not self.distances:
            valid &= np.isfinite(v).all(axis=-1)
        bad = ~valid
        origin = np.where(bad[..., None], np.nan, origin)
        v = np.where(bad[..., None], np.nan, v)
        return origin, v, valid

    def backproject_with_tangents(
        self, rays: np.ndarray, tangents: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`backproject` with forward-mode derivatives, in closed form.

        ``tangents`` (..., 3, K) = d(rays)/d(theta). Returns
        ``(origins, d_origins, directions, d_directions, valid)`` with the
        derivative arrays shaped (..., 3, K).

        The invariant makes the whole stack one formula of the camera ray ``v``
        (unit, ``c = v.n``, ``s^2 = 1 - c^2``, ``a = mu_0 / mu_k``):
        ``origin = (v - c n) G + D n`` with ``G = sum_i d_i mu_0 / sqrt(mu_i^2 - mu_0^2 s^2)``
        and ``direction = a (v - c n) + sqrt(1 - a^2 s^2) n`` (vector Snell
        through parallel layers), so its derivative costs the same for any
        number of layers.
        """
        v = np.asarray(rays, dtype=np.float64)
        dv = np.asarray(tangents, dtype=np.float64)
        n = self.normal
        mu0 = self.indices[0]
        c = v @ n
        dc = dot_const(n, dv)  # (..., K)
        s2 = np.maximum(1.0 - c * c, 0.0)
        ds2 = -2.0 * c[..., None] * dc
        valid = c > 0.0
        g = np.zeros_like(c)
        dg_ds2 = np.zeros_like(c)
        for d, mu in zip(self.distances, self.indices):
            q = mu * mu - mu0 * mu0 * s2
            valid &= q > 0.0
            root = np.sqrt(np.where(q > 0.0, q, np.nan))
            g = g + d * mu0 / root
            dg_ds2 = dg_ds2 + 0.5 * d * mu0 ** 3 / (q * root)
        a = mu0 / self.outer_index
        qk = 1.0 - a * a * s2
        valid &= qk > 0.0
        ck = np.sqrt(np.where(qk > 0.0, qk, np.nan))
        radial = v - c[..., None] * n
        dradial = dv - n[:, None] * dc[..., None, :]
        origin = radial * g[..., None] + self.total_thickness * n
        dorigin = dradial * g[..., None, None] + radial[..., :, None] * (dg_ds2[..., None] * ds2)[..., None, :]
        direction = a * radial + ck[..., None] * n
        ddirection = a * dradial + n[:, None] * (-0.5 * a * a / ck[..., None] * ds2)[..., None, :]
        bad = ~valid
        origin = np.where(bad[..., None], np.nan, origin)
        direction = np.where(bad[..., None], np.nan, direction)
        return origin, dorigin, direction, ddirection, valid

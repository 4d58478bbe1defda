"""A flat refracting plane between two media: the flat water-air interface (WAI).

Alterman et al. 2017 §2.2, eq. (6)-(11): a submerged camera's line of sight in
water refracts at the flat WAI (normal = zenith) into the air, eq. (9). The same
code serves the reverse direction of alterman2017 §8 (a camera in air looking
down into water): only the indices swap. The plane is ``{X : N.X = offset}``
with the unit normal ``N`` pointing from the camera's (near) side to the far
side; ``mu_near`` is the medium the camera's rays arrive from.

Forward problem solved here ("central" path): given a point ``V`` on the near
side and ``X`` on the far side, find the point ``S`` on the plane such that
``V -> S -> X`` obeys Snell's law. In the vertical plane through ``V`` and
``X``, with ``h`` and ``H`` their distances to the interface and ``rho`` their
lateral separation, let ``t`` be the tangent of the ray angle in the medium of
*lower* index ("a", distance ``L_a``) and ``r = mu_a / mu_b < 1``. Snell gives
``tan(theta_b) = r t / sqrt(1 + (1 - r^2) t^2)`` and the path closes when

    G(t) = L_a t + L_b r t / sqrt(1 + (1 - r^2) t^2) - rho = 0.

``G`` is increasing and concave on ``t >= 0``, and the paraxial start
``t0 = rho / (L_a + r L_b)`` has ``G(t0) <= 0``, so Newton's method converges
monotonically from it (no bracketing needed; Kincaid & Cheney, as used in the
varifocal paper §4.3.2). In this variable the edge of Snell's window is not a
singularity, so grazing rays converge as fast as central ones.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .checks import ValueEquality, finite_array, refractive_indices, unit_vector
from .ray_residual import intersect_plane_with_tangents
from .snell import refract, refract_with_tangents

_NEWTON_MAX_ITERS = 60
_NEWTON_TOL = 1e-15


@dataclass(frozen=True, eq=False)
class FlatInterface(ValueEquality):
    """A refracting plane ``N.X = offset`` (metres) with indices on each side."""

    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    offset: float = 0.0
    mu_near: float = 1.333
    mu_far: float = 1.0

    def __post_init__(self) -> None:
        normal = unit_vector(self.normal, name='FlatInterface.normal')
        normal.setflags(write=False)
        object.__setattr__(self, 'normal', normal)
        object.__setattr__(self, 'offset', float(finite_array(self.offset, name='FlatInterface.offset')))
        mu_near, mu_far = refractive_indices((self.mu_near, self.mu_far), name='FlatInterface indices')
        object.__setattr__(self, 'mu_near', mu_near)
        object.__setattr__(self, 'mu_far', mu_far)

    @classmethod
    def water_surface(cls, *, height: float, mu_water: float = 1.333, mu_air: float = 1.0) -> FlatInterface:
        """The flat WAI at ``z = height`` of a gravity-aligned frame (+z to the zenith)."""
        return cls(normal=np.array([0.0, 0.0, 1.0]), offset=height, mu_near=mu_water, mu_far=mu_air)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """``N.X - offset``: negative on the camera's side, positive beyond."""
        return np.asarray(points, dtype=np.float64) @ self.normal - self.offset

    # ------------------------------------------------------------ backward
    def refract_rays(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Intersect near-side rays with the plane and refract them (eq. 9-11).

        Args:
            origins, directions: (..., 3) rays on the near side (unit directions).

        Returns:
            ``(points (..., 3), far_directions (..., 3), valid (...))``. Rays that
            never reach the plane, start beyond it, or are totally internally
            reflected (outside Snell's window) are NaN with ``valid`` False.
        """
        o = np.asarray(origins, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64)
        gap = self.offset - o @ self.normal
        cos_d = d @ self.normal
        valid = (gap >= 0.0) & (cos_d > 0.0)
        tau = gap / np.where(valid, cos_d, np.nan)
        points = o + tau[..., None] * d
        far, ok = refract(d, self.normal, self.mu_near, self.mu_far)
        valid &= ok
        bad = ~valid[..., None]
        return np.where(bad, np.nan, points), np.where(bad, np.nan, far), valid

    def refract_rays_with_tangents(
        self, origins: np.ndarray, d_origins: np.ndarray, directions: np.ndarray, d_directions: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`refract_rays` with forward-mode derivatives ((..., 3, K) tangents)."""
        points, far, valid = self.refract_rays(origins, directions)
        _, _, dpoints = intersect_plane_with_tangents(
            origins, d_origins, directions, d_directions, self.normal, self.offset)
        _, dfar, _ = refract_with_tangents(directions, d_directions, self.normal, self.mu_near, self.mu_far)
        return points, dpoints, far, dfar, valid

    # ------------------------------------------------------------- forward
    def lateral_solve(
        self, h: np.ndarray, big_h: np.ndarray, rho: np.ndarray, *,
        t_init: np.ndarray | None = None, max_iters: int = _NEWTON_MAX_ITERS,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Solve ``G(t) = 0`` (module docstring) on scalars.

        Args:
            h, big_h: (...) distances of ``V`` and ``X`` from the plane.
            rho: (...) their lateral separation.
            t_init: warm start (the paraxial ``t0`` when None).
            max_iters: Newton steps at most (stops earlier once converged).

        Returns:
            ``(t, s)``: the Newton variable and the lateral distance from the
            foot of ``V`` to the refraction point ``S``.
        """
        l_a, lb_r, one_r2 = self.newton_terms(h, big_h)
        t = rho / (l_a + lb_r) if t_init is None else np.asarray(t_init, dtype=np.float64)
        for _ in range(max_iters):
            t, step = newton_step(t, l_a, lb_r, one_r2, rho)
            if not np.any(np.abs(step) > _NEWTON_TOL * (1.0 + np.abs(t))):
                break
        return t, self.lateral_offset(t, h)

    def newton_terms(self, h: np.ndarray, big_h: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(L_a, L_b r, 1 - r^2)`` of ``G`` for this pair of media."""
        r = min(self.mu_near, self.mu_far) / max(self.mu_near, self.mu_far)
        if self.mu_near <= self.mu_far:
            return h, big_h * r, 1.0 - r * r
        return big_h, h * r, 1.0 - r * r

    def lateral_offset(self, t: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Lateral distance ``s`` from the foot of ``V`` to ``S`` for Newton variable ``t``."""
        if self.mu_near <= self.mu_far:
            return h * t
        r = self.mu_far / self.mu_near
        return h * (r * t / np.sqrt(1.0 + (1.0 - r * r) * t * t))

    def solve_path(
        self, near_points: np.ndarray, far_points: np.ndarray, *, t_init: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Refraction point of the Snell path ``V -> S -> X`` (module docstring).

        Args:
            near_points: (..., 3) ``V``, strictly on the near side.
            far_points: (..., 3) ``X``, on the far side (or on the plane).
            t_init: optional warm start for the Newton variable ``t``.

        Returns:
            ``(S (..., 3), near_direction (..., 3) unit V->S, t (...), valid (...))``.
        """
        v = np.asarray(near_points, dtype=np.float64)
        x = np.asarray(far_points, dtype=np.float64)
        n = self.normal
        h = self.offset - v @ n
        big_h = x @ n - self.offset
        valid = (h > 0.0) & (big_h >= 0.0) & np.isfinite(h) & np.isfinite(big_h)
        lateral = (x - v) - ((x - v) @ n)[..., None] * n
        rho = np.linalg.norm(lateral, axis=-1)
        e_h = lateral / np.where(rho > 0.0, rho, 1.0)[..., None]
        with np.errstate(invalid='ignore', over='ignore', divide='ignore'):
            t, s = self.lateral_solve(h, big_h, rho, t_init=t_init)
        # X on the plane beyond the edge of Snell's window has no path (t -> inf)
        valid &= np.isfinite(t) & np.isfinite(s)
        points = v + h[..., None] * n + s[..., None] * e_h
        near_dir = h[..., None] * n + s[..., None] * e_h
        with np.errstate(invalid='ignore', divide='ignore'):  # invalid rows become NaN below
            near_dir = near_dir / np.linalg.norm(near_dir, axis=-1, keepdims=True)
        bad = ~valid[..., None]
        return np.where(bad, np.nan, points), np.where(bad, np.nan, near_dir), t, valid


def newton_step(t: np.ndarray, l_a: np.ndarray, lb_r: np.ndarray, one_r2: float,
                 rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One Newton step on ``G(t) = L_a t + L_b r t / sqrt(1 + (1-r^2) t^2) - rho``."""
    q = 1.0 + one_r2 * t * t
    sq = np.sqrt(q)
    step = (l_a * t + lb_r * t / sq - rho) / (l_a + lb_r / (q * sq))
    return t - step, step

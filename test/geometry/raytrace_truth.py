"""Independent brute-force ray-tracing reference for the geometry tests.

Nothing here imports ``wavy_triangulation``: refraction is written from scratch
as *scalar* Snell's law on the plane of refraction (angles measured from the
interface normal, ``mu_a sin(theta_a) = mu_b sin(theta_b)``), and forward
projection (point -> camera ray) is found by brute force:

* flat-port stack (any number of parallel layers, any normal tilt): bisection,
  vectorised over points, on the camera-ray angle ``theta_0`` from the port
  axis, so that the traced path reaches the point's radial distance at the
  point's axial coordinate (the reach is increasing in ``theta_0``);
* housing + flat water-air interface with a tilted camera (the port and the
  WAI are then not parallel, the path is not planar): a 2-D root-find on the
  normalised image point, using the from-scratch 3-D tracer below (vectorised
  Newton with finite-difference Jacobians, then ``scipy.optimize.least_squares``
  per point for anything left); a point is solved only when the traced ray
  passes within 1e-12 m of it;
* a single refracting plane between two points: bisection on the lateral
  position of the refraction point (Snell's law as Fermat's stationarity).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

BISECTION_STEPS = 80


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _radial_basis(dirs: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle from ``axis`` (...,) and unit radial direction (..., 3) of vectors ``dirs``."""
    along = dirs @ axis
    radial = dirs - along[..., None] * axis
    rad_len = np.linalg.norm(radial, axis=-1)
    theta = np.arctan2(rad_len, along)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    fallback = _unit(np.cross(axis, helper))
    e_r = np.where((rad_len > 1e-300)[..., None], radial / np.maximum(rad_len, 1e-300)[..., None], fallback)
    return theta, e_r


# ------------------------------------------------------------------ flat port (any number of layers)
@dataclass(frozen=True)
class PortStack:
    """Parallel layers: ``axis`` (camera frame, pointing out), ``distances`` d_0..d_{k-1}, ``indices`` mu_0..mu_k."""

    axis: np.ndarray
    distances: tuple[float, ...]
    indices: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'axis', _unit(self.axis))
        assert len(self.indices) == len(self.distances) + 1

    @property
    def thickness(self) -> float:
        return float(sum(self.distances))

    def layer_angles(self, theta0: np.ndarray) -> list[np.ndarray]:
        """Scalar Snell: theta_i = asin(mu_0 sin(theta_0) / mu_i) (NaN beyond the critical angle)."""
        s0 = self.indices[0] * np.sin(theta0)
        out = []
        for mu in self.indices:
            s = s0 / mu
            out.append(np.where(np.abs(s) < 1.0, np.arcsin(np.clip(s, -1.0, 1.0)), np.nan))
        return out

    def trace(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera rays (..., 3) -> (exit point on the outer surface, unit outer direction); NaN if blocked."""
        rays = _unit(rays)
        theta0, e_r = _radial_basis(rays, self.axis)
        angles = self.layer_angles(theta0)
        ok = theta0 < 0.5 * np.pi
        origin = np.zeros(rays.shape)
        for d, th in zip(self.distances, angles):
            origin = origin + d * (self.axis + np.tan(th)[..., None] * e_r)
            ok = ok & np.isfinite(th)
        th_k = angles[-1]
        ok = ok & np.isfinite(th_k)
        direction = np.cos(th_k)[..., None] * self.axis + np.sin(th_k)[..., None] * e_r
        bad = ~ok[..., None]
        return np.where(bad, np.nan, origin), np.where(bad, np.nan, direction)

    def reach(self, theta0: np.ndarray, axial: np.ndarray) -> np.ndarray:
        """Radial distance from the axis, at axial coordinate ``axial``, of the path with camera angle theta0."""
        angles = self.layer_angles(theta0)
        r = np.zeros(np.broadcast(theta0, axial).shape)
        for d, th in zip(self.distances, angles):
            r = r + d * np.tan(th)
        return r + (axial - self.thickness) * np.tan(angles[-1])

    def theta_max(self) -> float:
        """Largest camera angle whose ray gets through every layer (exclusive)."""
        s = min(1.0, min(self.indices) / self.indices[0])
        return float(np.arcsin(s)) if s < 1.0 else 0.5 * np.pi

    def project(self, points: np.ndarray, steps: int = BISECTION_STEPS) -> np.ndarray:
        """Points (..., 3) beyond the port -> unit camera rays (..., 3) by bisection on theta_0 (NaN if none)."""
        pts = np.asarray(points, dtype=np.float64)
        axial = pts @ self.axis
        radial_vec = pts - axial[..., None] * self.axis
        radial = np.linalg.norm(radial_vec, axis=-1)
        _, e_r = _radial_basis(pts, self.axis)
        lo = np.zeros(radial.shape)
        hi = np.full(radial.shape, self.theta_max())
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            with np.errstate(invalid='ignore'):
                r = self.reach(mid, axial)
            below = np.isfinite(r) & (r < radial)
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
        theta = 0.5 * (lo + hi)
        ok = (axial > self.thickness) & (theta < self.theta_max() * (1 - 1e-12))
        ray = np.cos(theta)[..., None] * self.axis + np.sin(theta)[..., None] * e_r
        return np.where(ok[..., None], ray, np.nan)


def point_line_distance(points: np.ndarray, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Distance from points to the lines ``origin + t direction`` (all (..., 3))."""
    d = _unit(directions)
    diff = points - origins
    return np.linalg.norm(diff - (diff * d).sum(-1, keepdims=True) * d, axis=-1)


# ------------------------------------------------------------------ one refracting plane
def refraction_point(near: np.ndarray, far: np.ndarray, normal: np.ndarray, offset: float,
                     mu_near: float, mu_far: float, steps: int = BISECTION_STEPS) -> np.ndarray:
    """Point S on ``normal . X = offset`` of the Snell path near -> S -> far, by bisection.

    On the segment between the feet of the two points, ``f(s) = mu_near sin(theta_near)
    - mu_far sin(theta_far)`` is increasing in the lateral distance ``s`` of S from
    the foot of ``near``, negative at 0 and positive at ``rho``.
    """
    n = _unit(normal)
    near = np.asarray(near, dtype=np.float64)
    far = np.asarray(far, dtype=np.float64)
    h = offset - near @ n
    big_h = far @ n - offset
    foot_near = near + h[..., None] * n
    foot_far = far - big_h[..., None] * n
    lat = foot_far - foot_near
    rho = np.linalg.norm(lat, axis=-1)
    e = lat / np.where(rho > 0, rho, 1.0)[..., None]
    lo = np.zeros(rho.shape)
    hi = rho.copy()
    for _ in range(steps):
        s = 0.5 * (lo + hi)
        f = mu_near * s / np.hypot(s, h) - mu_far * (rho - s) / np.hypot(rho - s, big_h)
        lo = np.where(f < 0, s, lo)
        hi = np.where(f < 0, hi, s)
    s = 0.5 * (lo + hi)
    return foot_near + s[..., None] * e


def refract_scalar(directions: np.ndarray, normal: np.ndarray, mu_in: float, mu_out: float) -> np.ndarray:
    """Refract unit directions at a plane of normal ``normal`` (either orientation) by angles; NaN on TIR."""
    n = _unit(normal)
    d = _unit(directions)
    cos_in = np.sum(d * n, axis=-1)
    n_eff = np.where((cos_in < 0)[..., None], -n, n)
    along = np.abs(cos_in)
    tang = d - (d * n_eff).sum(-1, keepdims=True) * n_eff
    sin_in = np.linalg.norm(tang, axis=-1)
    theta_in = np.arctan2(sin_in, along)
    e_t = tang / np.where(sin_in > 0, sin_in, 1.0)[..., None]
    s_out = mu_in * np.sin(theta_in) / mu_out
    theta_out = np.where(s_out < 1.0, np.arcsin(np.clip(s_out, 0.0, 1.0)), np.nan)
    return np.cos(theta_out)[..., None] * n_eff + np.sin(theta_out)[..., None] * e_t


# ------------------------------------------------------------------ camera + port + flat WAI
@dataclass(frozen=True)
class RigCamera:
    """Pinhole (focal ``f`` px, principal point ``c``) in a port stack, below the WAI ``z = height``.

    ``R`` maps camera vectors to the rig frame, ``t`` is the camera centre (rig).
    The stack's outer medium is the water (``mu_water``); ``mu_air`` is above.
    """

    stack: PortStack
    R: np.ndarray
    t: np.ndarray
    height: float
    mu_water: float = 1.333
    mu_air: float = 1.0
    f: float = 800.0
    c: tuple[float, float] = (640.0, 480.0)

    def to_pixels(self, m: np.ndarray) -> np.ndarray:
        return self.f * np.asarray(m) + np.asarray(self.c)

    def to_normalized(self, u: np.ndarray) -> np.ndarray:
        return (np.asarray(u) - np.asarray(self.c)) / self.f

    def trace(self, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised image points (..., 2) -> airborne rays (point on the WAI, unit direction), rig frame."""
        m = np.asarray(m, dtype=np.float64)
        ray = np.concatenate([m, np.ones(m.shape[:-1] + (1,))], axis=-1)
        o_cam, d_cam = self.stack.trace(ray)
        o = o_cam @ self.R.T + self.t
        d = d_cam @ self.R.T
        with np.errstate(invalid='ignore', divide='ignore'):
            lam = (self.height - o[..., 2]) / d[..., 2]
            ok = (d[..., 2] > 0) & (lam >= 0)
            s = o + lam[..., None] * d
            # scalar Snell at the horizontal WAI: theta from the zenith
            theta_w = np.arccos(np.clip(d[..., 2], -1.0, 1.0))
            horiz = np.concatenate([d[..., :2], np.zeros(d.shape[:-1] + (1,))], axis=-1)
            hn = np.linalg.norm(horiz, axis=-1)
            e_h = horiz / np.where(hn > 0, hn, 1.0)[..., None]
            sin_a = self.mu_water * np.sin(theta_w) / self.mu_air
            ok = ok & (sin_a < 1.0)
            theta_a = np.arcsin(np.clip(sin_a, 0.0, 1.0))
            d_air = np.cos(theta_a)[..., None] * np.array([0.0, 0.0, 1.0]) + np.sin(theta_a)[..., None] * e_h
        bad = ~ok[..., None]
        return np.where(bad, np.nan, s), np.where(bad, np.nan, d_air)

    def _guess(self, x: np.ndarray) -> np.ndarray:
        """Start: the direct direction with its zenith angle compressed by Snell's law at the WAI."""
        v = _unit(x - self.t)
        theta = np.arccos(np.clip(v[2], -1, 1))
        th_w = np.arcsin(np.sin(theta) * self.mu_air / self.mu_water)
        hn = np.hypot(v[0], v[1])
        e = v[:2] / hn if hn > 0 else np.zeros(2)
        w = np.array([np.sin(th_w) * e[0], np.sin(th_w) * e[1], np.cos(th_w)])
        # undo the port: the camera ray whose outer ray is w (Snell invariant about the port axis)
        w_cam = self.R.T @ w
        th_k, e_r = _radial_basis(w_cam, self.stack.axis)
        s0 = min(self.stack.indices[-1] * np.sin(th_k) / self.stack.indices[0], 0.999)
        ray = np.sqrt(1.0 - s0 * s0) * self.stack.axis + s0 * e_r
        return ray[:2] / ray[2]

    def residual(self, m: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Where the airborne ray of ``m`` reaches the height of ``x``, minus ``x`` (horizontal, metres)."""
        s, d = self.trace(m)
        lam = (x[..., 2] - s[..., 2]) / d[..., 2]
        return (s + lam[..., None] * d - x)[..., :2]

    def _jacobian_fd(self, m: np.ndarray, x: np.ndarray, step: float = 1e-7) -> np.ndarray:
        """Central-difference d residual / d m (N, 2, 2)."""
        cols = []
        for k in range(2):
            dm = np.zeros(2)
            dm[k] = step
            cols.append((self.residual(m + dm, x) - self.residual(m - dm, x)) / (2.0 * step))
        return np.stack(cols, axis=-1)

    def project(self, points: np.ndarray, tol: float = 1e-12, scipy_only: bool = False) -> np.ndarray:
        """Airborne points (N, 3) -> normalised image points (N, 2) by a 2-D root-find (NaN if none).

        A vectorised Newton iteration with finite-difference Jacobians does the
        bulk; points where it does not reach ``|residual| < tol`` metres are
        handed to ``scipy.optimize.least_squares`` (Levenberg-Marquardt), one
        point at a time. A point counts as solved only when the traced ray
        actually passes within ``tol`` of it.
        """
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        above = pts[:, 2] > self.height
        m = np.stack([self._guess(x) if a else np.zeros(2) for x, a in zip(pts, above)])
        if not scipy_only:
            with np.errstate(invalid='ignore', divide='ignore'):
                for _ in range(30):
                    r = self.residual(m, pts)
                    jac = self._jacobian_fd(m, pts)
                    good = np.isfinite(r).all(-1) & np.isfinite(jac).all((-1, -2)) & (np.abs(np.linalg.det(jac)) > 0)
                    step = np.zeros_like(m)
                    step[good] = np.linalg.solve(jac[good], r[good][..., None])[..., 0]
                    m = m - step
                    if np.all(np.abs(step[good]) < 1e-15):
                        break
                r = self.residual(m, pts)
            done = above & np.all(np.abs(r) < tol, axis=-1)
        else:
            done = np.zeros(len(pts), dtype=bool)
        out = np.where(done[:, None], m, np.nan)
        for i in np.flatnonzero(above & ~done):
            x = pts[i]

            def fun(mm: np.ndarray, x: np.ndarray = x) -> np.ndarray:
                with np.errstate(invalid='ignore', divide='ignore'):
                    r = self.residual(mm[None, :], x[None, :])[0]
                return np.where(np.isfinite(r), r, 1e3)

            sol = least_squares(fun, self._guess(x), method='lm', xtol=1e-15, ftol=1e-15, gtol=1e-15,
                                max_nfev=400)
            if np.all(np.abs(fun(sol.x)) < tol):
                out[i] = sol.x
        return out


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation matrix about a unit ``axis`` by ``angle`` radians."""
    k = _unit(axis)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * kx @ kx


def tilted_axis(rng: np.random.Generator, max_deg: float, base: np.ndarray | None = None) -> np.ndarray:
    """A unit vector within ``max_deg`` of ``base`` (default +z), random azimuth."""
    base = np.array([0.0, 0.0, 1.0]) if base is None else _unit(base)
    tilt = np.deg2rad(rng.uniform(0.0, max_deg))
    helper = np.array([1.0, 0.0, 0.0]) if abs(base[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = _unit(np.cross(base, helper))
    e2 = np.cross(base, e1)
    az = rng.uniform(0.0, 2.0 * np.pi)
    return np.cos(tilt) * base + np.sin(tilt) * (np.cos(az) * e1 + np.sin(az) * e2)


def random_rays_in_fov(rng: np.random.Generator, n: int, half_diag_deg: float = 45.0,
                       aspect: tuple[float, float] = (4.0, 3.0)) -> np.ndarray:
    """Unit camera rays (n, 3) uniform over a pinhole image of the given half-diagonal field of view."""
    half = np.tan(np.deg2rad(half_diag_deg))
    w, h = aspect
    diag = np.hypot(w, h)
    mx = rng.uniform(-1, 1, n) * half * w / diag
    my = rng.uniform(-1, 1, n) * half * h / diag
    return _unit(np.stack([mx, my, np.ones(n)], axis=-1))

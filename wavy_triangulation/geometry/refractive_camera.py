"""The full refractive camera: lens -> flat port -> water -> flat WAI -> air.

Alterman et al. 2017 §2.2 (eq. 6-11) generalised with the flat-port housing of
Agrawal et al. 2012. Frames (REP 103): the camera optical frame (z forward,
x right, y down) and the gravity-aligned rig frame (+z to the zenith, in which
the WAI is the plane ``z = height``). ``R_rig_cam`` maps camera-frame vectors
into the rig frame and ``t_rig_cam`` is the camera centre in the rig frame.

Forward map ``x_flat(X)`` (airborne point -> pixel, the estimator's hot path).
The housing is an axial camera: the water segment of every light path, extended
backwards, meets the port axis at ``z_c(p)`` (``FlatPortHousing.axis_crossing``)
where ``p`` is the Snell invariant of the path. Given a trial virtual centre
``V = C + z_c(p) A`` the water-air path ``V -> S -> X`` is a one-dimensional
Snell problem (``FlatInterface``, Newton on ``G(t)``) whose water direction has
an invariant ``p'``. The root of ``F(p) = p'(p) - p`` is the exact projection;
it is found by secant steps interleaved with single Newton steps on ``t``. The
plain fixed point ``z_c <- z_c(p')`` would also do for ordinary rays (its slope
is about ``d_housing * theta / depth``) but diverges for very wide rays
through a thick port. The camera ray is finally the vector Snell refraction of
the water direction back into the camera medium at the port normal (the
invariant survives parallel layers).

Jacobian ``d x_flat / dX``: implicit differentiation of the back-projection
residual ``F(m, X) = E^T (P(m, X) - X) = 0`` where ``P`` is where the airborne
ray of normalised image point ``m`` reaches the plane through ``X`` parallel to
the WAI: ``dm/dX = -(dF/dm)^-1 dF/dX``, with ``dF/dm`` from exact forward-mode
tangents of the back-projection chain.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import GeometryError
from .checks import ValueEquality, finite_array, rotation_matrix
from .small_linalg import mat_const, solve2
from .flat_interface import FlatInterface, newton_step
from .flat_port import FlatPortHousing
from .lens import LensModel
from .ray_residual import normalized_rays_with_tangents, ray_plane_residual

_MAX_SWEEPS = 60
_INVARIANT_TOL = 1e-12  # on p = mu sin(theta): ~1e-9 px at f = 800 px, above its float noise floor
_UNCONVERGED_M = 1e-9  # fixed-point residual in z_c beyond which a projection is flagged invalid
_ZENITH = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class AirRays:
    """Airborne lines of sight: ``origins`` on the WAI, unit ``directions``, ``valid`` mask."""

    origins: np.ndarray
    directions: np.ndarray
    valid: np.ndarray

    def point_at_height(self, z: float | np.ndarray, normal: np.ndarray | None = None) -> np.ndarray:
        """Points where the rays reach ``normal . X = z`` (NaN where invalid).

        ``normal`` defaults to the rig's zenith, so ``z`` is a height in the rig frame.
        """
        normal = _ZENITH if normal is None else np.asarray(normal, dtype=np.float64)
        lam = (np.asarray(z) - self.origins @ normal) / (self.directions @ normal)
        return self.origins + lam[..., None] * self.directions


@dataclass(frozen=True)
class Projection:
    """Result of :meth:`RefractiveCamera.project`: pixels (..., 2), optional
    Jacobian (..., 2, 3), validity mask and ``in_image`` (valid and inside the
    sensor)."""

    pixels: np.ndarray
    valid: np.ndarray
    in_image: np.ndarray
    jacobian: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class RefractiveCamera(ValueEquality):
    """One camera of the rig, seeing the air through its port and a flat WAI."""

    lens: LensModel
    housing: FlatPortHousing = field(default_factory=FlatPortHousing)
    R_rig_cam: np.ndarray = field(default_factory=lambda: np.eye(3))
    t_rig_cam: np.ndarray = field(default_factory=lambda: np.zeros(3))
    interface: FlatInterface = field(default_factory=lambda: FlatInterface.water_surface(height=0.15))

    def __post_init__(self) -> None:
        rot = rotation_matrix(self.R_rig_cam, name='RefractiveCamera.R_rig_cam').copy()
        rot.setflags(write=False)
        centre = finite_array(self.t_rig_cam, name='RefractiveCamera.t_rig_cam', shape=(3,)).copy()
        centre.setflags(write=False)
        object.__setattr__(self, 'R_rig_cam', rot)
        object.__setattr__(self, 't_rig_cam', centre)
        if abs(self.housing.outer_index - self.interface.mu_near) > 1e-9:
            raise GeometryError(
                'RefractiveCamera: the housing outer index '
                f'({self.housing.outer_index}) must equal the interface near-side index '
                f'({self.interface.mu_near}): both are the medium between port and interface')
        if self.interface.signed_distance(self.t_rig_cam) >= 0.0:
            raise GeometryError('RefractiveCamera.t_rig_cam: the camera centre must be on the near side of the '
                                'interface (below the water surface for a submerged rig; depth > 0), got signed '
                                f'distance {self.interface.signed_distance(self.t_rig_cam):.6g} m')

    @classmethod
    def from_camera_info(
        cls,
        info: object,
        *,
        housing: FlatPortHousing,
        R_rig_cam: np.ndarray,
        t_rig_cam: np.ndarray,
        depth: float,
        mu_air: float = 1.0,
    ) -> RefractiveCamera:
        """A submerged camera from its ``sensor_msgs/CameraInfo``, housing, pose and depth.

        ``depth`` is the distance of the camera centre below the flat WAI
        (``Z_flat`` of eq. 11), e.g. from a pressure sensor; the WAI is the
        horizontal plane of the rig frame that far above the centre.
        """
        centre = finite_array(t_rig_cam, name='RefractiveCamera.t_rig_cam', shape=(3,))
        depth = float(finite_array(depth, name='RefractiveCamera depth'))
        if depth <= 0.0:
            raise GeometryError(f'RefractiveCamera depth must be > 0 m (camera below the surface), got {depth}')
        interface = FlatInterface.water_surface(height=float(centre[2]) + depth,
                                                mu_water=housing.outer_index, mu_air=mu_air)
        return cls(lens=LensModel.from_camera_info(info), housing=housing, R_rig_cam=R_rig_cam,
                   t_rig_cam=centre, interface=interface)

    # -------------------------------------------------------------- helpers
    @property
    def axis_rig(self) -> np.ndarray:
        """The port axis in the rig frame."""
        return self.R_rig_cam @ self.housing.normal

    @property
    def depth(self) -> float:
        """Distance of the camera centre below the interface (``Z_flat``, eq. 11)."""
        return float(-self.interface.signed_distance(self.t_rig_cam))

    def _in_image(self, pixels: np.ndarray, valid: np.ndarray) -> np.ndarray:
        u, v = pixels[..., 0], pixels[..., 1]
        inside = (u >= -0.5) & (v >= -0.5) & (u <= self.lens.width - 0.5) & (v <= self.lens.height - 0.5)
        return valid & inside

    # ------------------------------------------------------------ backward
    def backproject(self, pixels: np.ndarray) -> AirRays:
        """Pixels (..., 2) -> airborne rays in the rig frame (eq. 6-11 + housing)."""
        rays = self.lens.pixel_to_ray(np.asarray(pixels, dtype=np.float64))
        return self.backproject_rays(rays)

    def backproject_rays(self, rays_cam: np.ndarray) -> AirRays:
        """Unit camera-frame rays (..., 3) -> airborne rays in the rig frame."""
        o_rig, d_rig, ok_port = self.water_rays(rays_cam)
        points, far, ok = self.interface.refract_rays(o_rig, d_rig)
        return AirRays(points, far, ok & ok_port)

    def water_rays(self, rays_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit camera-frame rays (..., 3) -> rays leaving the port, in the rig frame:
        ``(origins on the outer port surface, unit directions in water, valid)``.
        What a ray tracer through a wavy (not flat) surface starts from."""
        o_cam, d_cam, ok_port = self.housing.backproject(rays_cam)
        return o_cam @ self.R_rig_cam.T + self.t_rig_cam, d_cam @ self.R_rig_cam.T, ok_port

    def backproject_normalized_with_tangents(
        self, m: np.ndarray,
    ) -> tuple[AirRays, np.ndarray, np.ndarray]:
        """Normalised image points (..., 2) -> airborne rays and their exact
        derivatives ``d origin / dm`` and ``d direction / dm`` (..., 3, 2)."""
        ray, dray = normalized_rays_with_tangents(np.asarray(m, dtype=np.float64))
        o, do, d, dd, ok_port = self.housing.backproject_with_tangents(ray, dray)
        rot = self.R_rig_cam
        o_rig = o @ rot.T + self.t_rig_cam
        d_rig = d @ rot.T
        do_rig = mat_const(rot, do)
        dd_rig = mat_const(rot, dd)
        pts, dpts, far, dfar, ok = self.interface.refract_rays_with_tangents(o_rig, do_rig, d_rig, dd_rig)
        return AirRays(pts, far, ok & ok_port), dpts, dfar

    # ------------------------------------------------------------- forward
    def project_normalized(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Airborne points (..., 3) in the rig frame -> undistorted normalised
        image coordinates (..., 2) and validity (module docstring)."""
        x = np.asarray(points, dtype=np.float64)
        housing, iface = self.housing, self.interface
        rot, n, centre = self.R_rig_cam, iface.normal, self.t_rig_cam
        axis = rot @ housing.normal
        # Per-component arrays in the camera frame: (N, 3) broadcasting is
        # several times slower than flat float arrays on this hot path.
        xc = [sum((x[..., j] - centre[j]) * rot[j, k] for j in range(3)) for k in range(3)]
        n_c, a_c = rot.T @ n, housing.normal
        a_n = float(axis @ n)
        lat_c = a_c - a_n * n_c  # the axis minus its WAI-normal part, camera frame
        return self._project_local(xc, n_c, a_n, lat_c, float(lat_c @ lat_c), iface.offset - float(centre @ n))

    def project_normalized_posed(self, points: np.ndarray, rotations: np.ndarray, centres: np.ndarray,
                                 offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`project_normalized` of each point through this camera placed at its own pose.

        Args:
            points: (N, 3) airborne points.
            rotations: (N, 3, 3) ``R_rig_cam`` per point; centres: (N, 3) ``t_rig_cam`` per point.
            offsets: (N,) the interface's offset per point (its normal stays ``interface.normal``).

        One call for points seen in different frames of a moving rig (a landmark's frames each
        had their own camera pose and water height): the same per-component kernel, with the
        camera-frame normal, axis terms and distance to the WAI as arrays instead of scalars.
        """
        x = np.asarray(points, dtype=np.float64)
        rot = np.asarray(rotations, dtype=np.float64)
        centre = np.asarray(centres, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 3 or rot.shape != (len(x), 3, 3) or centre.shape != (len(x), 3) \
                or np.shape(offsets) != (len(x),):
            raise ValueError(f'project_normalized_posed: points (N, 3), rotations (N, 3, 3), centres (N, 3) and '
                             f'offsets (N,), got {x.shape}, {rot.shape}, {centre.shape}, {np.shape(offsets)}')
        n, a_c = self.interface.normal, self.housing.normal
        d = x - centre
        xc = [np.einsum('nj,nj->n', d, rot[:, :, k]) for k in range(3)]
        n_c = [rot[:, :, k] @ n for k in range(3)]
        a_n = a_c[0] * n_c[0] + a_c[1] * n_c[1] + a_c[2] * n_c[2]
        lat_c = [a_c[k] - a_n * n_c[k] for k in range(3)]
        la2 = lat_c[0] * lat_c[0] + lat_c[1] * lat_c[1] + lat_c[2] * lat_c[2]
        return self._project_local(xc, n_c, a_n, lat_c, la2, np.asarray(offsets, dtype=np.float64) - centre @ n)

    def _project_local(self, xc: list, n_c, a_n, lat_c, la2, h_c) -> tuple[np.ndarray, np.ndarray]:
        """The projection kernel in the camera frame (module docstring): points ``xc`` (3 per-component
        arrays), the WAI normal ``n_c``, ``a_n = A.N``, the axis' lateral part ``lat_c`` and its square
        ``la2``, the centre's distance below the WAI ``h_c`` -- scalars for one pose, arrays per point
        for many."""
        housing, iface = self.housing, self.interface
        a_c = housing.normal
        xc_n = xc[0] * n_c[0] + xc[1] * n_c[1] + xc[2] * n_c[2]
        a1 = xc[0] * xc[0] + xc[1] * xc[1] + xc[2] * xc[2] - xc_n * xc_n
        a2 = xc[0] * lat_c[0] + xc[1] * lat_c[1] + xc[2] * lat_c[2]
        big_h = xc_n - h_c
        mu_k = housing.outer_index
        # V = C + z_c(p) A moves along the axis, so every distance of the Snell
        # path is a scalar function of the invariant p. Solve F(p) = p'(p) - p = 0,
        # p' being the invariant of the path through V(z_c(p)): F(0) >= 0 and
        # F -> -p_max as p -> p_max, so [0, p_max] brackets the root. Secant
        # steps (bisection when they leave the bracket), one Newton step on the
        # water-air path per sweep. Ordinary
        # rays converge in 3-4 sweeps; rays > ~75 deg off a thick port's axis,
        # where the plain fixed point z_c <- z_c(p') diverges, still converge,
        # and whatever does not is caught by the closing check below.
        p_max = housing.max_invariant * (1.0 - 1e-12)
        # a point at or below the WAI has no airborne path (invalid below); it must not hold
        # every other point's sweeps to _MAX_SWEEPS (an optimiser's trial step may land there)
        airborne = big_h >= 0.0
        p = np.zeros_like(xc_n)
        lo, hi = np.zeros_like(p), np.full_like(p, p_max)
        t = p_prev = f_prev = None
        for _ in range(_MAX_SWEEPS):
            z_c = housing.axis_crossing(p)
            h = h_c - z_c * a_n
            rho = np.sqrt(np.maximum(a1 - z_c * (2.0 * a2 - z_c * la2), 0.0))
            l_a, lb_r, one_r2 = iface.newton_terms(h, big_h)
            if t is None:  # paraxial start, polished once: its error would lag p
                t, _ = newton_step(rho / (l_a + lb_r), l_a, lb_r, one_r2, rho)
            t, step = newton_step(t, l_a, lb_r, one_r2, rho)
            s = iface.lateral_offset(t, h)
            cos_w = (h * a_n + s * (a2 - z_c * la2) / np.where(rho > 0.0, rho, 1.0)) / np.sqrt(h * h + s * s)
            f_val = np.minimum(mu_k * np.sqrt(np.maximum(1.0 - cos_w * cos_w, 0.0)), p_max) - p
            above = f_val >= 0.0  # F falls through its root: keep the bracket [lo, hi]
            lo = np.where(above, p, lo)
            hi = np.where(above, hi, p)
            if p_prev is None:
                slope = -1.0
            else:
                dp = p - p_prev
                # F' = dp'/dp - 1 and p' falls as p grows for real ports, so
                # F' <= -1; capping the secant slope at -0.5 stops float noise in
                # f - f_prev near convergence from throwing p out of place.
                slope = np.minimum(np.where(dp != 0.0, (f_val - f_prev) / np.where(dp != 0.0, dp, 1.0), -1.0), -0.5)
            cand = p - f_val / slope
            outside = (cand < lo) | (cand > hi) | (cand >= p_max)  # z_c(p_max) is -inf
            if outside.any():
                cand = np.where(outside, 0.5 * (lo + hi), cand)
            p_prev, f_prev = p, f_val
            moved = float(np.nanmax(np.where(airborne, np.abs(cand - p), 0.0), initial=0.0))
            p = cand
            # the Newton step just taken left an error ~ step^2: 1e-7 leaves ~1e-14
            newton_done = float(np.nanmax(np.where(airborne, np.abs(step), 0.0), initial=0.0)) < 1e-7
            if housing.num_layers == 0 or (newton_done and moved < _INVARIANT_TOL):
                break
        z_c = housing.axis_crossing(p)
        h = h_c - z_c * a_n
        rho = np.sqrt(np.maximum(a1 - z_c * (2.0 * a2 - z_c * la2), 0.0))
        l_a, lb_r, one_r2 = iface.newton_terms(h, big_h)
        t, _ = newton_step(t, l_a, lb_r, one_r2, rho)
        s = iface.lateral_offset(t, h)
        # water direction w = (h N + s e_h) / |.|, e_h the unit lateral direction
        s_rho = s / np.where(rho > 0.0, rho, 1.0)
        inv_w = 1.0 / np.sqrt(h * h + s * s)
        along = h * a_n + s_rho * (a2 - z_c * la2)  # (S - V) . A
        cos_w = along * inv_w
        sin2_w = np.maximum(1.0 - cos_w * cos_w, 0.0)
        p = mu_k * np.sqrt(sin2_w)
        # back into the camera medium: the invariant is kept through parallel
        # layers, so the camera ray is the vector Snell refraction of w at A.
        kappa = mu_k / housing.indices[0]
        beta = np.sqrt(np.maximum(1.0 - kappa * kappa * sin2_w, 0.0)) - kappa * cos_w
        ray = [kappa * inv_w * (h * n_c[k] + s_rho * (xc[k] - xc_n * n_c[k] - z_c * lat_c[k])) + beta * a_c[k]
               for k in range(3)]
        # the light must leave the port outwards, beyond its outer surface, and
        # the final path must close the fixed point: never a silently wrong pixel
        valid = (h > 0.0) & (big_h >= 0.0) & (cos_w > 0.0) & (p < housing.max_invariant)
        valid &= (z_c + along > housing.total_thickness) & (ray[2] > 0.0)
        with np.errstate(invalid='ignore'):
            valid &= np.abs(housing.axis_crossing(np.minimum(p, p_max)) - z_c) <= _UNCONVERGED_M
        inv_z = 1.0 / np.where(valid, ray[2], np.nan)
        return np.stack([ray[0] * inv_z, ray[1] * inv_z], axis=-1), valid

    def project(self, points: np.ndarray, *, jacobian: bool = False,
                difference_step_m: float | None = None) -> Projection:
        """Airborne points (..., 3), rig frame -> pixels ``x_flat(X)`` (..., 2).

        With ``jacobian=True`` also returns ``d x_flat / dX`` (..., 2, 3): exact, by implicit
        differentiation, or with ``difference_step_m`` by forward differences of that step,
        the four point sets projected in one call. A projection costs about the same for 1 or
        1000 points, so that is ~1.9x cheaper; at 1e-6 m its relative error is below 1e-6 (the
        projection converges to ~1e-9 px; tested against the exact Jacobian).
        Points below the surface, behind the camera or whose light cannot reach
        the lens are NaN with ``valid`` False.
        """
        if jacobian and difference_step_m is not None:
            return self._project_differenced(np.asarray(points, dtype=np.float64), float(difference_step_m))
        m, valid = self.project_normalized(points)
        if not jacobian:
            pixels = self.lens.normalized_to_pixel(m)
            return Projection(pixels, valid, self._in_image(pixels, valid))
        pixels, du_dm = self.lens.normalized_to_pixel_jacobian(m)
        dm_dx = self._normalized_jacobian(m, np.asarray(points, dtype=np.float64))
        jac = du_dm @ dm_dx
        return Projection(pixels, valid, self._in_image(pixels, valid), jac)

    def project_posed(self, points: np.ndarray, rotations: np.ndarray, centres: np.ndarray, offsets: np.ndarray,
                      *, difference_step_m: float | None = None) -> Projection:
        """Points (N, 3) -> pixels (N, 2) through this camera placed per point at ``rotations`` (N, 3, 3),
        ``centres`` (N, 3) with the interface at ``offsets`` (N,) (:meth:`project_normalized_posed`).

        With ``difference_step_m`` also the Jacobian (N, 2, 3) by forward differences of that step,
        the four point sets projected in one call (``posed_views.project_views_posed`` of this one view)."""
        from .posed_views import project_views_posed  # it builds on this class
        one = (lambda arr: np.asarray(arr, dtype=np.float64)[:, None])
        out = project_views_posed([self], np.asarray(points, dtype=np.float64), one(rotations), one(centres),
                                  one(offsets), difference_step_m=difference_step_m)
        pixels, valid = out.pixels[:, 0], out.valid[:, 0]
        jac = None if out.jacobian is None else out.jacobian[:, 0]
        return Projection(pixels, valid, self._in_image(pixels, valid), jac)

    def _project_differenced(self, x: np.ndarray, step: float) -> Projection:
        if not (np.isfinite(step) and step > 0.0):
            raise ValueError(f'difference_step_m must be a positive number, got {step!r}')
        flat = x.reshape(-1, 3)
        stacked = np.concatenate([flat, flat + [step, 0.0, 0.0], flat + [0.0, step, 0.0], flat + [0.0, 0.0, step]])
        m, ok = self.project_normalized(stacked)
        px = self.lens.normalized_to_pixel(m).reshape(4, -1, 2)
        ok = ok.reshape(4, -1)
        jac = np.stack([(px[k] - px[0]) / step for k in (1, 2, 3)], axis=-1)  # (N, 2, 3)
        valid = ok[0]
        # a step that leaves the valid region (a point on the edge of visibility) has no derivative
        jac = np.where(ok.all(axis=0)[:, None, None], jac, np.nan)
        pixels, valid = px[0].reshape(x.shape[:-1] + (2,)), valid.reshape(x.shape[:-1])
        return Projection(pixels, valid, self._in_image(pixels, valid), jac.reshape(x.shape[:-1] + (2, 3)))

    def _normalized_jacobian(self, m: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``dm/dX`` (..., 2, 3) by implicit differentiation (module docstring)."""
        rays, do, dd = self.backproject_normalized_with_tangents(m)
        _, df_dm, df_dx = ray_plane_residual(rays.origins, do, rays.directions, dd, x, self.interface.normal)
        return -solve2(df_dm, df_dx)

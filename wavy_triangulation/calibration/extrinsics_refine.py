"""Non-linear refinement of flat-port rig extrinsics: refractive reprojection error in pixels.

Parameters: rotation vector and ``T`` of camera 2 in camera 1 (``X_1 = R X_2 + T``)
and the 3D points in the camera-1 frame. Each point is projected through each
housing with the varifocal forward projection (``varifocal_project``, §4.3:
recurrence start then Newton, exact to ~1e-15 in the invariant) and the lens
(``LensModel.normalized_to_pixel``); ``scipy.optimize.least_squares`` with a
dense Jacobian by central differences in which the x (y, z) coordinates of all
points are stepped at once (each point touches only its own 4 residuals), so a
Jacobian costs 18 projections of all points. Plain least squares runs
Levenberg-Marquardt (MINPACK, ~5 evaluations from the linear start); robust
losses (Huber, Cauchy) by iteratively reweighted LM solves.

Scale. Correspondences alone fix ``|T|`` only through the non-centrality of
the ports (the spread of the virtual centres, ~1 mm for a 13 mm port), which
is weak: at 0.5 px noise the baseline length is poorly determined (see the
tests). A known distance between points (a checkerboard's squares) fixes it:
``known_distances`` adds residuals ``(|X_i - X_j| - d_ij) / sigma``.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..geometry.flat_port import FlatPortHousing
from ..geometry.lens import LensModel
from ..geometry.varifocal import VarifocalTable, varifocal_project
from .extrinsics import (
    MIN_CORRESPONDENCES,
    ExtrinsicsInputError,
    initial_extrinsics,
    triangulate_pose,
    varifocal_rays,
)

_INVALID_PX = 1e3  # residual of a point the housing cannot image (trial steps only)
_STEP = 1e-7  # central-difference step: radians and metres


@dataclass(frozen=True)
class ExtrinsicsResult:
    """Calibrated pose of camera 2 in camera 1 (``X_1 = R X_2 + T``, metres).

    Attributes:
        R: (3, 3); T: (3,).
        rms_px: (2,) rms reprojection error of the inliers in camera 1 and camera 2.
        inliers: (N,) bool mask of the correspondences used.
        points: (N, 3) triangulated points, camera-1 frame (NaN for outliers).
        R_linear, T_linear: the linear (§5) start.
        success: the optimiser's flag; nfev: residual evaluations.
    """

    R: np.ndarray
    T: np.ndarray
    rms_px: np.ndarray
    inliers: np.ndarray
    points: np.ndarray
    R_linear: np.ndarray
    T_linear: np.ndarray
    success: bool
    nfev: int

    @property
    def num_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    @property
    def baseline(self) -> float:
        return float(np.linalg.norm(self.T))


def project_pixels(table: VarifocalTable, lens: LensModel, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points in water (N, 3) -> pixels (N, 2) and validity (N,)."""
    with np.errstate(invalid='ignore', divide='ignore'):  # unreachable trial points come back invalid
        rays, valid, _ = varifocal_project(table, points)
    z = np.where(valid, rays[:, 2], np.nan)
    m = rays[:, :2] / z[:, None]
    return lens.normalized_to_pixel(m), valid & np.isfinite(m).all(axis=1)


def reprojection_residuals(R: np.ndarray, T: np.ndarray, points: np.ndarray, pixels_1: np.ndarray,
                           pixels_2: np.ndarray, lens_1: LensModel, lens_2: LensModel,
                           table_1: VarifocalTable, table_2: VarifocalTable) -> tuple[np.ndarray, np.ndarray]:
    """Pixel residuals (N, 2) in camera 1 and camera 2 (NaN where a point cannot be imaged)."""
    u1, ok1 = project_pixels(table_1, lens_1, points)
    u2, ok2 = project_pixels(table_2, lens_2, (points - T) @ R)
    r1 = np.where(ok1[:, None], u1 - pixels_1, np.nan)
    r2 = np.where(ok2[:, None], u2 - pixels_2, np.nan)
    return r1, r2


def _check_pixels(pixels_1: np.ndarray, pixels_2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(pixels_1, dtype=np.float64)
    b = np.asarray(pixels_2, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != 2 or b.shape[1] != 2 or len(a) != len(b):
        raise ExtrinsicsInputError(f'pixels_1 and pixels_2 must both be (N, 2), got {a.shape} and {b.shape}')
    if len(a) < MIN_CORRESPONDENCES:
        raise ExtrinsicsInputError(f'too few correspondences: {len(a)} < {MIN_CORRESPONDENCES}')
    bad = ~(np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1))
    if bad.any():
        raise ExtrinsicsInputError(
            f'{int(bad.sum())} correspondences are not finite (first index {int(np.argmax(bad))})')
    return a, b


def _check_pose(R0: np.ndarray, T0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R = np.asarray(R0, dtype=np.float64)
    T = np.asarray(T0, dtype=np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all() or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) \
            or np.linalg.det(R) < 0.0:
        raise ExtrinsicsInputError(f'R0 must be a 3x3 proper rotation matrix, got {R.tolist()}')
    if T.shape != (3,) or not np.isfinite(T).all():
        raise ExtrinsicsInputError(f'T0 must be a finite 3-vector, got {T.tolist()}')
    return R, T


def _check_distances(known_distances: Sequence[tuple[int, int, float]], n: int) -> list[tuple[int, int, float]]:
    pairs = []
    for k, item in enumerate(known_distances):
        try:
            i, j, d = int(item[0]), int(item[1]), float(item[2])
        except (TypeError, ValueError, IndexError) as exc:
            raise ExtrinsicsInputError(f'known_distances[{k}] must be (i, j, metres), got {item!r}') from exc
        if not (0 <= i < n and 0 <= j < n) or i == j or not (np.isfinite(d) and d > 0.0):
            raise ExtrinsicsInputError(
                f'known_distances[{k}] = {item!r}: needs two different point indices in [0, {n}) and a distance > 0')
        pairs.append((i, j, d))
    return pairs


def refine_extrinsics(
    pixels_1: np.ndarray,
    pixels_2: np.ndarray,
    lens_1: LensModel,
    lens_2: LensModel,
    housing_1: FlatPortHousing,
    housing_2: FlatPortHousing,
    R0: np.ndarray,
    T0: np.ndarray,
    *,
    points0: np.ndarray | None = None,
    known_distances: Sequence[tuple[int, int, float]] = (),
    distance_sigma_m: float = 1e-4,
    loss: str = 'linear',
    f_scale_px: float = 1.0,
    irls_rounds: int = 8,
    max_nfev: int = 100,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, object]:
    """Minimise the refractive reprojection error (pixels) in both cameras.

    Args:
        pixels_1, pixels_2: (N, 2) corresponding pixels.
        lens_1, lens_2, housing_1, housing_2: the cameras' intrinsics and ports.
        R0 (3, 3), T0 (3,): the start (e.g. :func:`linear_extrinsics_16pt`).
        points0: (N, 3) start points in the camera-1 frame; default: triangulated.
        known_distances: ``(i, j, d)`` point pairs ``|X_i - X_j| = d`` metres (board geometry).
        distance_sigma_m: weight of those residuals (1 px residual per sigma).
        loss, f_scale_px: ``'linear'``, or ``'huber'`` / ``'cauchy'`` on each camera's 2D
            residual norm with scale ``f_scale_px``, by iteratively reweighted least squares
            (at most ``irls_rounds`` LM solves; the distance residuals are not reweighted).
        max_nfev: per LM solve.

    Returns:
        ``(R, T, points (N, 3), scipy OptimizeResult)``.
    """
    u1, u2 = _check_pixels(pixels_1, pixels_2)
    n = len(u1)
    t1, t2 = VarifocalTable(housing_1), VarifocalTable(housing_2)
    R0, T0 = _check_pose(R0, T0)
    if points0 is None:
        vr1 = varifocal_rays(lens_1.pixel_to_ray(u1), housing_1, name='pixels_1')
        vr2 = varifocal_rays(lens_2.pixel_to_ray(u2), housing_2, name='pixels_2')
        points0 = triangulate_pose(vr1, vr2, R0, T0)[0]
    points0 = np.asarray(points0, dtype=np.float64)
    if points0.shape != (n, 3) or not np.isfinite(points0).all():
        raise ExtrinsicsInputError(f'points0 must be finite with shape ({n}, 3), got {points0.shape}')
    if not (np.isfinite(distance_sigma_m) and distance_sigma_m > 0.0):
        raise ExtrinsicsInputError(f'distance_sigma_m must be > 0 metres, got {distance_sigma_m!r}')
    pairs = _check_distances(known_distances, n)
    if loss not in ('linear', 'huber', 'cauchy'):
        raise ExtrinsicsInputError(f"loss must be 'linear', 'huber' or 'cauchy', got {loss!r}")
    if not (np.isfinite(f_scale_px) and f_scale_px > 0.0):
        raise ExtrinsicsInputError(f'f_scale_px must be > 0, got {f_scale_px!r}')
    ii = np.array([p[0] for p in pairs], dtype=int)
    jj = np.array([p[1] for p in pairs], dtype=int)
    dd = np.array([p[2] for p in pairs], dtype=float)

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return Rotation.from_rotvec(x[:3]).as_matrix(), x[3:6], x[6:].reshape(n, 3)

    sqrt_w = np.ones(4 * n)  # IRLS weights of the reprojection residuals (robust losses)

    def raw(x: np.ndarray) -> np.ndarray:
        R, T, X = unpack(x)
        r1, r2 = reprojection_residuals(R, T, X, u1, u2, lens_1, lens_2, t1, t2)
        res = np.concatenate([r1, r2], axis=1)
        return np.where(np.isfinite(res), res, _INVALID_PX).ravel()

    def fun(x: np.ndarray) -> np.ndarray:
        X = x[6:].reshape(n, 3)
        res = sqrt_w * raw(x)
        if len(pairs):
            res = np.concatenate([res, (np.linalg.norm(X[ii] - X[jj], axis=1) - dd) / distance_sigma_m])
        return res

    m = 4 * n + len(pairs)
    rows = np.arange(n)

    def jac(x: np.ndarray) -> np.ndarray:
        """Dense Jacobian: central differences, the 3 point coordinates of all points at once."""
        J = np.zeros((m, x.size))
        for k in range(6):
            e = np.zeros_like(x)
            e[k] = _STEP
            J[:4 * n, k] = (fun(x + e)[:4 * n] - fun(x - e)[:4 * n]) / (2.0 * _STEP)
        for c in range(3):
            e = np.zeros_like(x)
            e[6 + c::3] = _STEP
            d = ((fun(x + e)[:4 * n] - fun(x - e)[:4 * n]) / (2.0 * _STEP)).reshape(n, 4)
            J[4 * rows[:, None] + np.arange(4), 6 + 3 * rows[:, None] + c] = d
        if len(pairs):
            X = x[6:].reshape(n, 3)
            diff = X[ii] - X[jj]
            unit = diff / np.maximum(np.linalg.norm(diff, axis=1), 1e-12)[:, None] / distance_sigma_m
            r = 4 * n + np.arange(len(pairs))
            for c in range(3):
                J[r, 6 + 3 * ii + c] += unit[:, c]
                J[r, 6 + 3 * jj + c] -= unit[:, c]
        return J

    x0 = np.concatenate([Rotation.from_matrix(R0).as_rotvec(), T0, np.asarray(points0, dtype=float).ravel()])
    # MINPACK's LM (own QR, no BLAS threads; scipy's trf stalled on this problem with robust losses and
    # its dense SVDs crawl on a busy machine). Robust losses by iteratively reweighted least squares.
    x = x0
    for rnd in range(irls_rounds if loss != 'linear' else 1):
        if loss != 'linear':
            err = np.linalg.norm(raw(x).reshape(n, 2, 2), axis=2) / f_scale_px  # (n, camera)
            if loss == 'huber':
                w = np.where(err <= 1.0, 1.0, 1.0 / np.maximum(err, 1e-300))
            else:
                w = 1.0 / (1.0 + err * err)
            new_w = np.repeat(np.sqrt(w).ravel(), 2)
            if rnd > 0 and np.allclose(new_w, sqrt_w, atol=1e-4):
                break
            sqrt_w[:] = new_w
        sol = least_squares(fun, x, jac=jac, method='lm', x_scale='jac', max_nfev=max_nfev,
                            xtol=1e-10, ftol=1e-10, gtol=1e-10)
        x = sol.x
    R, T, X = unpack(sol.x)
    return R, T, X, sol


def calibrate_extrinsics(
    pixels_1: np.ndarray,
    pixels_2: np.ndarray,
    lens_1: LensModel,
    lens_2: LensModel,
    housing_1: FlatPortHousing,
    housing_2: FlatPortHousing,
    *,
    known_distances: Sequence[tuple[int, int, float]] = (),
    ransac_iterations: int = 0,
    ransac_sample: int = 24,
    inlier_threshold_px: float = 5.0,
    seed: int = 0,
    **refine_options: object,
) -> ExtrinsicsResult:
    """:func:`initial_extrinsics` start (optionally RANSAC over ``ransac_sample``-point subsets), then
    :func:`refine_extrinsics` on the inliers. Returns an :class:`ExtrinsicsResult`.

    Args:
        pixels_1, pixels_2: (N, 2) corresponding pixels, N >= 16.
        lens_1, lens_2, housing_1, housing_2: per-camera intrinsics and calibrated ports.
        known_distances: ``(i, j, metres)`` between points (board squares); without
            any the baseline length rests on the ports' non-centrality alone, which
            is weak (module docstring): R and the direction of T are still fine.
        ransac_iterations: 0 for none; else subsets of ``ransac_sample`` points.
        inlier_threshold_px: a correspondence is an inlier when the larger of its two
            reprojection errors (midpoint-triangulated point) is below this.
        seed: RANSAC sampling.
        refine_options: passed to :func:`refine_extrinsics` (``loss``, ``f_scale_px``, ...).

    RANSAC scores each linear candidate by the refractive reprojection error of the
    triangulated points (both cameras, max of the two) against ``inlier_threshold_px``;
    after refinement the inliers are re-classified with the refined pose and the
    refinement repeated if they changed (at most 3 passes).

    Raises:
        ExtrinsicsInputError / DegenerateConfigurationError: as :func:`linear_extrinsics_16pt`.
    """
    u1, u2 = _check_pixels(pixels_1, pixels_2)
    rays_1, rays_2 = lens_1.pixel_to_ray(u1), lens_2.pixel_to_ray(u2)
    vr1 = varifocal_rays(rays_1, housing_1, name='pixels_1')
    vr2 = varifocal_rays(rays_2, housing_2, name='pixels_2')
    t1, t2 = VarifocalTable(housing_1), VarifocalTable(housing_2)

    def score(R: np.ndarray, T: np.ndarray) -> np.ndarray:
        X = triangulate_pose(vr1, vr2, R, T)[0]
        r1, r2 = reprojection_residuals(R, T, X, u1, u2, lens_1, lens_2, t1, t2)
        err = np.maximum(np.linalg.norm(r1, axis=1), np.linalg.norm(r2, axis=1))
        return np.where(np.isfinite(err), err, np.inf)

    R_lin, T_lin = initial_extrinsics(rays_1, rays_2, housing_1, housing_2, known_distances=known_distances)
    inliers = score(R_lin, T_lin) <= inlier_threshold_px
    if ransac_iterations > 0:
        rng = np.random.default_rng(seed)
        k = max(MIN_CORRESPONDENCES, min(ransac_sample, len(u1)))
        for _ in range(ransac_iterations):
            idx = rng.choice(len(u1), size=k, replace=False)
            try:
                R, T = initial_extrinsics(rays_1[idx], rays_2[idx], housing_1, housing_2)
            except ExtrinsicsInputError:
                continue
            cand = score(R, T) <= inlier_threshold_px
            if cand.sum() > inliers.sum():
                inliers, R_lin, T_lin = cand, R, T
    if inliers.sum() < MIN_CORRESPONDENCES:
        inliers = np.ones(len(u1), dtype=bool)  # the linear start is poor: refine on everything
    R, T = R_lin, T_lin
    nfev = 0
    for _ in range(3):  # refine on the inliers, re-classify with the refined pose, repeat if they changed
        idx = np.flatnonzero(inliers)
        remap = {int(j): k for k, j in enumerate(idx)}
        dist = [(remap[i], remap[j], d) for i, j, d in known_distances if i in remap and j in remap]
        R, T, X, sol = refine_extrinsics(u1[idx], u2[idx], lens_1, lens_2, housing_1, housing_2, R, T,
                                         known_distances=dist, **refine_options)  # type: ignore[arg-type]
        nfev += int(sol.nfev)
        again = score(R, T) <= inlier_threshold_px
        if np.array_equal(again, inliers) or again.sum() < MIN_CORRESPONDENCES:
            break
        inliers = again
    inliers = np.zeros(len(u1), dtype=bool)
    inliers[idx] = True
    r1, r2 = reprojection_residuals(R, T, X, u1[idx], u2[idx], lens_1, lens_2, t1, t2)
    rms = np.array([np.sqrt(np.nanmean(np.sum(r * r, axis=1))) for r in (r1, r2)])
    points = np.full((len(u1), 3), np.nan)
    points[idx] = X
    return ExtrinsicsResult(R=R, T=T, rms_px=rms, inliers=inliers, points=points, R_linear=R_lin,
                            T_linear=T_lin, success=bool(sol.success), nfev=nfev)

"""Joint refinement of a two-camera refractive rig on checkerboard views (a rig bundle adjustment).

Each camera's own refinement (Agrawal §5, ``refine.refine_housing``) leaves the board distance
and the port's air gap trading off against each other (a 13 mm port seen from ~1 m leaves a
refractive signature below the corner noise). Seen by both cameras at once, a board pose is
one pose: its distance must agree with the stereo geometry, which couples the two ports and
the baseline. Minimised here, in pixels, over both cameras' observations of every view:

* per camera its port axis (2 dof) and free layer thicknesses (log), and optionally the water
  index shared by both;
* camera 1's pose in camera 0, ``X_0 = R X_1 + T`` (rotation vector, T);
* every board pose in camera 0 (rotation about the board centroid, centroid translation);

with a block-sparse forward-difference Jacobian (a board pose moves only its own view's
residuals), Levenberg-Marquardt. Board → camera 1: ``R_1 = R^T R_0``, ``t_1 = R^T (t_0 - T)``.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..geometry import FlatPortHousing, LensModel
from ..geometry.agrawal_afp import WarmAfp
from .errors import CalibrationError
from ..geometry.ray_residual import plane_basis
from .refine import (INVALID_PX, BoardPose, block_sparse_jacobian, project_board, thickness_from_log,
                     thickness_prior)
from .uncertainty import PortUncertainty, parameter_covariance, port_uncertainty

@dataclass(frozen=True)
class StereoRefinement:
    """Refined ports (2,), ``R`` (3, 3) and ``T`` (3,) of camera 1 in camera 0, board poses in
    camera 0, RMS reprojection error (2,) px per camera and ``view_rms_px`` (2, V) per camera
    and view (NaN where that camera did not see the board), the optimiser's flag, and the
    standard errors (``uncertainty``): per port, and of the rig's rotation (deg, ``sqrt`` of
    the trace of its rotation-vector covariance) and translation (3,) (m)."""

    housings: tuple[FlatPortHousing, FlatPortHousing]
    R: np.ndarray
    T: np.ndarray
    poses: tuple[BoardPose, ...]
    rms_px: np.ndarray
    view_rms_px: np.ndarray
    success: bool
    port_uncertainties: tuple[PortUncertainty, PortUncertainty]
    rotation_std_deg: float
    translation_std_m: np.ndarray


def refine_stereo(pixels: Sequence[tuple[np.ndarray | None, np.ndarray | None]], points: np.ndarray, *,
                  lenses: tuple[LensModel, LensModel], housings: tuple[FlatPortHousing, FlatPortHousing],
                  R: np.ndarray, T: np.ndarray, poses: Sequence[BoardPose], fixed_layers: Sequence[int] = (),
                  refine_index: bool = False, max_nfev: int = 200,
                  prior_distances: Sequence[Sequence[float] | None] = (None, None)) -> StereoRefinement:
    """Refine the rig (module docstring) from a start.

    Args:
        pixels: per view ``(corners in camera 0, corners in camera 1)``, each (N, 2) or None.
        points: (N, 3) board points. lenses, housings: both cameras' (start ports).
        R, T: start pose of camera 1 in camera 0. poses: start board poses in camera 0, per view.
        fixed_layers: layer numbers kept as given in both ports. refine_index: refine the
            (shared) outer index too.
        prior_distances: per camera its nominal thicknesses (or None): the weak prior of
            ``refine.refine_housing`` on its free layers.
    """
    if len(pixels) != len(poses) or not pixels:
        raise CalibrationError('refine_stereo needs one start board pose per view')
    pts = np.asarray(points, dtype=np.float64)
    centroid = pts.mean(axis=0)
    frees, bases, d0s = [], [], []
    for h in housings:
        mu = np.asarray(h.indices)
        free = np.abs(mu[:-1] - mu[-1]) > 1e-12
        free[[int(i) for i in fixed_layers]] = False
        frees.append(free)
        bases.append(plane_basis(h.normal).T)
        d0s.append(np.asarray(h.distances))
    n_cam = [2 + int(f.sum()) for f in frees]
    n_glob = sum(n_cam) + int(refine_index) + 6
    n_views = len(poses)
    obs = [[None if p is None else np.asarray(p, np.float64) for p in pair] for pair in pixels]

    def unpack(x: np.ndarray) -> tuple[list[FlatPortHousing], np.ndarray, np.ndarray, list[BoardPose]]:
        hs, k = [], 0
        index = 1.0 + float(np.exp(x[sum(n_cam)])) if refine_index else None
        for h, free, basis, d0, n in zip(housings, frees, bases, d0s, n_cam):
            d = d0.copy()
            d[free] = thickness_from_log(x[k + 2:k + n])
            ind = list(h.indices) if index is None else list(h.indices[:-1]) + [index]
            hs.append(FlatPortHousing(normal=h.normal + x[k:k + 2] @ basis, distances=tuple(d), indices=tuple(ind)))
            k += n
        g = sum(n_cam) + int(refine_index)
        rot = Rotation.from_rotvec(x[g:g + 3]).as_matrix() @ R
        trans = T + x[g + 3:g + 6]
        ps = []
        for j, start in enumerate(poses):
            q = x[n_glob + 6 * j:n_glob + 6 * j + 6]
            r = Rotation.from_rotvec(q[:3]).as_matrix() @ start.rotation
            centre = start.rotation @ centroid + start.translation + q[3:]
            ps.append(BoardPose(r, centre - r @ centroid))
        return hs, rot, trans, ps

    warm = [(WarmAfp(), WarmAfp()) for _ in obs]

    priors = [None if p is None else np.asarray(p, dtype=np.float64)[f] for p, f in zip(prior_distances, frees)]
    starts_at = np.cumsum([0] + n_cam[:-1])

    def residuals(x: np.ndarray) -> np.ndarray:
        hs, rot, trans, ps = unpack(x)
        out = [thickness_prior(x[k + 2:k + n], prior) for k, n, prior in zip(starts_at, n_cam, priors)]
        for pair, pose, afps in zip(obs, ps, warm):
            in1 = BoardPose(rot.T @ pose.rotation, rot.T @ (pose.translation - trans))
            for u, h, lens, p, afp in zip(pair, hs, lenses, (pose, in1), afps):
                if u is None:
                    continue
                proj, valid = project_board(h, lens, p, pts, afp=afp)
                r = proj - u
                r[~valid] = INVALID_PX
                out.append(r.reshape(-1))
        return np.concatenate(out)

    sizes = [sum(2 * len(pts) for u in pair if u is not None) for pair in obs]
    n_prior = sum(0 if p is None else p.size for p in priors)  # the prior rows come first, moved by no pose
    rows_view = np.concatenate([np.zeros(n_prior, dtype=int), np.repeat(np.arange(n_views), sizes)])
    x0 = np.concatenate([np.concatenate([[0.0, 0.0], np.log(d0[f])]) for d0, f in zip(d0s, frees)]
                        + [[np.log(housings[0].indices[-1] - 1.0)] if refine_index else []]
                        + [np.zeros(6 + 6 * n_views)])

    def jacobian(x: np.ndarray) -> np.ndarray:
        return block_sparse_jacobian(residuals, x, n_shared=n_glob, n_views=n_views, view_of_residual=rows_view)

    scale = np.concatenate([np.concatenate([[0.01, 0.01], np.full(n - 2, 0.1)]) for n in n_cam]
                           + [[0.1] if refine_index else []] + [np.full(6 + 6 * n_views, 0.01)])
    res = least_squares(residuals, x0, jac=jacobian, method='lm', x_scale=scale, max_nfev=max_nfev,
                        xtol=1e-10, ftol=1e-10, gtol=1e-10)
    hs, rot, trans, ps = unpack(res.x)
    r = residuals(res.x)[n_prior:].reshape(-1, 2)
    cam_of = np.concatenate([np.repeat([c for c, u in enumerate(pair) if u is not None], len(pts)) for pair in obs])
    rms = np.array([np.sqrt(np.mean(np.sum(r[cam_of == c] ** 2, axis=1))) for c in (0, 1)])
    view_of = np.concatenate([np.full(len(pts) * sum(u is not None for u in pair), j) for j, pair in enumerate(obs)])
    view_rms = np.full((2, n_views), np.nan)
    sq = np.sum(r ** 2, axis=1)
    for c in (0, 1):
        sel = cam_of == c
        counts = np.bincount(view_of[sel], minlength=n_views)
        sums = np.bincount(view_of[sel], weights=sq[sel], minlength=n_views)
        seen = counts > 0
        view_rms[c, seen] = np.sqrt(sums[seen] / counts[seen])
    cov = parameter_covariance(res.jac, res.fun)
    k, uncs = 0, []
    index = hs[0].indices[-1] if refine_index else None
    idx_col = [sum(n_cam)] if refine_index else []
    for h, free, n in zip(hs, frees, n_cam):
        cols = list(range(k, k + n)) + idx_col
        uncs.append(port_uncertainty(cov[np.ix_(cols, cols)], distances=np.asarray(h.distances), free=free,
                                     axis=True, outer_index=index))
        k += n
    g = sum(n_cam) + int(refine_index)
    sd = np.sqrt(np.diag(cov))
    return StereoRefinement((hs[0], hs[1]), rot, trans, tuple(ps), rms, view_rms, bool(res.success),
                            (uncs[0], uncs[1]), float(np.degrees(np.sqrt(np.sum(sd[g:g + 3] ** 2)))),
                            sd[g + 3:g + 6].copy())

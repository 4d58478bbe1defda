"""Non-linear refinement of a flat-port housing and board poses: Agrawal et al. 2012 §5.

Minimises the reprojection error ``J = sqrt(1/K sum_i |p(i) - p^(i)|^2)`` with
``p^(i) = AFP(x_c, R P(i) + t)`` (§5, "Iterative Refinement"): every board point is
projected through the port exactly by the analytical forward projection
(``geometry.agrawal_afp.afp_project``: 4th-degree equation for Cases 1-2, 12th for
Case 3) and then through the lens (``LensModel.normalized_to_pixel``). Parameters:
the axis (2 dof, a tangent step from the start axis), the observable layer
thicknesses (a layer whose index equals the outer index, ``d_0`` in Case 2, leaves
every camera ray unchanged and stays fixed) and one pose (rotation vector applied to
the start rotation about the board centroid, centroid translation) per board view;
all views share the housing. Optionally the outer index ``mu_k`` too (§6.2 leaves it
unknown). Thicknesses are refined as logarithms (positive without bounds), ``mu_k`` as
``log(mu_k - 1)``. The solver is ``scipy.optimize.least_squares`` (Levenberg-Marquardt
by default) with a block-sparse forward-difference Jacobian: a view's pose moves only
that view's residuals, so ``n_housing + 6`` evaluations give it for any number of views.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from ..errors import GeometryError
from ..geometry import FlatPortHousing, LensModel
from ..geometry.agrawal_afp import WarmAfp, afp_case, afp_project
from ..geometry.ray_residual import plane_basis
from .layers import LayerError, checked_array, checked_rotation
from .uncertainty import PortUncertainty, parameter_covariance, port_uncertainty

INVALID_PX = 100.0  # residual of a point the trial housing cannot project (behind the port)
_FD_STEP = 1e-7  # finite-difference step of every parameter (rad, log m, m); AFP is exact to ~1e-13
# weak prior on a thickness with a nominal value: known to a factor e (log sd 1), weighed as a
# residual of 0.03 px per sd. Where the views determine the thickness (sd of a few %) it moves
# the estimate by < 1e-3 sd; where they do not (a thin port seen from far, Agrawal §7) it keeps
# the estimate near the nominal instead of letting it drift along the flat valley towards 0.
PRIOR_LOG_SD = 1.0
PRIOR_PX = 0.03
# a trial step of Levenberg-Marquardt along an undetermined thickness may reach exp(x) = 0 or
# inf: the thickness is held to 1 um .. 10 m (a flat residual beyond), so the port stays valid
LOG_THICKNESS_RANGE = (float(np.log(1e-6)), float(np.log(10.0)))


def thickness_from_log(x: np.ndarray) -> np.ndarray:
    """Thicknesses (m) of log-thickness parameters, held to ``LOG_THICKNESS_RANGE``."""
    return np.exp(np.clip(x, *LOG_THICKNESS_RANGE))


def thickness_prior(log_d: np.ndarray, prior_m: np.ndarray | None) -> np.ndarray:
    """Prior residuals (k,) (px) of log thicknesses against nominal ones (empty without a prior)."""
    if prior_m is None:
        return np.zeros(0)
    return (log_d - np.log(prior_m)) * (PRIOR_PX / PRIOR_LOG_SD)


class RefineError(LayerError):
    """Bad input to the §5 refinement."""


@dataclass(frozen=True)
class BoardPose:
    """Board -> camera: ``X_cam = rotation (3, 3) @ P + translation (3,)``."""

    rotation: np.ndarray
    translation: np.ndarray


@dataclass(frozen=True)
class RefineResult:
    """Result of :func:`refine_housing`.

    Attributes:
        housing: refined housing (indices unchanged unless ``refine_outer_index``).
        poses: refined board poses, one per view.
        rms_px: (V,) RMS reprojection error per view (pixels), valid points only.
        cost: final ``0.5 * sum(residual^2)`` (px^2), as ``least_squares`` reports it.
        n_invalid: points the refined housing cannot project (counted at 100 px each in ``cost``).
        refined_layers: (k,) bool, which thicknesses were free.
        success, message, nfev: from ``least_squares``.
        uncertainty: standard errors of the refined port (``uncertainty.port_uncertainty``),
            the pixel noise taken from the final residual.
    """

    housing: FlatPortHousing
    poses: tuple[BoardPose, ...]
    rms_px: np.ndarray
    cost: float
    n_invalid: int
    refined_layers: np.ndarray
    success: bool
    message: str
    nfev: int
    uncertainty: PortUncertainty


def project_board(housing: FlatPortHousing, lens: LensModel, pose: BoardPose, points: np.ndarray, *,
                  afp: Callable[[FlatPortHousing, np.ndarray], tuple[np.ndarray, np.ndarray]] = afp_project
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (K, 2) and validity (K,) of board points (K, 3) seen through the port (§5 AFP;
    ``afp`` a ``WarmAfp`` of these points inside a refinement)."""
    pts = points @ pose.rotation.T + pose.translation
    rays, valid = afp(housing, pts)
    with np.errstate(invalid='ignore', divide='ignore'):
        m = rays[:, :2] / rays[:, 2:3]
    return lens.normalized_to_pixel(m), valid & (rays[:, 2] > 0)


def block_sparse_jacobian(residuals: Callable[[np.ndarray], np.ndarray], x: np.ndarray, *, n_shared: int,
                          n_views: int, view_of_residual: np.ndarray, step: float = _FD_STEP) -> np.ndarray:
    """Forward-difference Jacobian of ``residuals`` at ``x`` = (``n_shared`` parameters every
    residual depends on, then 6 pose parameters per view moving only that view's residuals).

    Pose column k of every view is stepped at once, so it costs ``n_shared + 6`` evaluations
    for any number of views; ``view_of_residual`` (M,) names each residual's view."""
    f0 = residuals(x)
    jac = np.zeros((len(f0), len(x)))
    rows = np.arange(len(f0))
    for i in range(n_shared + 6):
        cols = [i] if i < n_shared else [n_shared + 6 * j + i - n_shared for j in range(n_views)]
        xs = x.copy()
        xs[cols] += step
        diff = (residuals(xs) - f0) / step
        if i < n_shared:
            jac[:, i] = diff
        else:
            jac[rows, np.asarray(cols)[view_of_residual]] = diff
    return jac


def refine_housing(pixels: np.ndarray | Sequence[np.ndarray], points: np.ndarray | Sequence[np.ndarray], *,
                   lens: LensModel, housing: FlatPortHousing,
                   poses: BoardPose | Sequence[BoardPose], refine_axis: bool = True,
                   refine_outer_index: bool = False, fixed_layers: Sequence[int] = (),
                   method: str = 'lm', loss: str = 'linear', f_scale_px: float = 1.0,
                   max_nfev: int = 400, prior_distances: Sequence[float] | None = None) -> RefineResult:
    """Refine axis, thicknesses and board poses by minimising pixel reprojection error (§5).

    Args:
        pixels: (K, 2) observed pixels of one view, or a sequence of (K_j, 2) per view.
        points: (K, 3) board-frame points matching ``pixels`` (or a sequence).
        lens: intrinsics (and distortion) of the camera.
        housing: start housing (Agrawal Case 1, 2 or 3, e.g. from ``layers.solve_layers``).
        poses: start pose per view (e.g. ``choose_rotation`` + ``solve_layers`` translations).
        refine_axis: also refine the port axis (2 dof).
        refine_outer_index: also refine ``mu_k`` (e.g. after ``solve_index_case1``).
        fixed_layers: layer numbers whose thickness stays as given (e.g. the glass of a port
            whose thickness the maker states: in Case 3 it trades off against the air gap
            and is barely observable, §7).
        method: ``'lm'`` (Levenberg-Marquardt; best in the narrow thickness valley of
            Case 3) or ``'trf'`` (trust region, allows robust losses).
        loss, f_scale_px: robust loss of ``least_squares`` (``'trf'`` only) and its scale in pixels.
        max_nfev: function evaluation budget.
        prior_distances: nominal thicknesses (m, one per layer): a weak prior on the free ones
            (``PRIOR_LOG_SD``, ``PRIOR_PX``), part of the cost and of the standard errors.

    Raises:
        RefineError: malformed input, too few points, a start pose that sees no point,
            or a housing outside Cases 1-3.
    """
    single = isinstance(poses, BoardPose)
    pix_list = [pixels] if single else list(pixels)
    pt_list = [points] if single else list(points)
    pose_list = [poses] if single else list(poses)
    if not pose_list or not (len(pix_list) == len(pt_list) == len(pose_list)):
        raise RefineError('pixels, points and poses must list the same (non-zero) number of views')
    try:
        afp_case(housing)
    except GeometryError as exc:
        raise RefineError(str(exc)) from exc
    obs, pts, starts = [], [], []
    for j, (u, p, pose) in enumerate(zip(pix_list, pt_list, pose_list)):
        u = checked_array(u, (-1, 2), f'pixels[{j}]', RefineError)
        obs.append(u)
        pts.append(checked_array(p, (u.shape[0], 3), f'points[{j}]', RefineError))
        starts.append(BoardPose(checked_rotation(pose.rotation, f'poses[{j}].rotation', RefineError),
                                checked_array(pose.translation, (3,), f'poses[{j}].translation', RefineError)))
        if not project_board(housing, lens, starts[j], pts[j])[1].any():
            raise RefineError(f'view {j}: no board point projects through the start housing '
                              '(board behind the port or wrong pose)')
    mu = np.asarray(housing.indices)
    free = np.abs(mu[:-1] - mu[-1]) > 1e-12
    if any(not 0 <= int(i) < free.size for i in fixed_layers):
        raise RefineError(f'fixed_layers must be layer numbers 0..{free.size - 1}, got {list(fixed_layers)}')
    free[[int(i) for i in fixed_layers]] = False
    if refine_outer_index and abs(mu[-1] - mu[0]) <= 1e-12:
        raise RefineError('refine_outer_index: the outer index equals mu_0 (Case 2) and leaves no trace')
    n_axis = 2 if refine_axis else 0
    n_free = int(free.sum())
    n_h = n_axis + n_free + int(refine_outer_index)
    n_views = len(starts)
    n_res = 2 * sum(u.shape[0] for u in obs)
    n_par = n_h + 6 * n_views
    if n_res <= n_par:
        raise RefineError(f'too few points: {n_res // 2} points for {n_par} parameters')
    axis0 = housing.normal
    basis = plane_basis(axis0).T  # (2, 3): the axis steps
    dist0 = np.asarray(housing.distances)
    centroids = [p.mean(axis=0) for p in pts]

    def unpack(x: np.ndarray) -> tuple[FlatPortHousing, list[BoardPose]]:
        axis = axis0 + (x[:2] @ basis if refine_axis else 0.0)
        dists = dist0.copy()
        dists[free] = thickness_from_log(x[n_axis:n_axis + n_free])  # log thicknesses: positive
        indices = list(housing.indices)
        if refine_outer_index:
            indices[-1] = 1.0 + float(np.exp(x[n_h - 1]))
        h = FlatPortHousing(normal=axis, distances=tuple(dists), indices=tuple(indices))
        ps = []
        for j, (start, c) in enumerate(zip(starts, centroids)):
            # rotation about the board centroid, translation of the centroid: decoupled steps
            rot = Rotation.from_rotvec(x[n_h + 6 * j:n_h + 6 * j + 3]).as_matrix() @ start.rotation
            centre = start.rotation @ c + start.translation + x[n_h + 6 * j + 3:n_h + 6 * j + 6]
            ps.append(BoardPose(rot, centre - rot @ c))
        return h, ps

    warm = [WarmAfp() for _ in obs]

    if prior_distances is not None and len(prior_distances) != free.size:
        raise RefineError(f'prior_distances needs {free.size} thicknesses, got {len(prior_distances)}')
    prior = None if prior_distances is None else np.asarray(prior_distances, dtype=np.float64)[free]

    def residuals(x: np.ndarray) -> np.ndarray:
        h, ps = unpack(x)
        out = []
        for u, p, pose, afp in zip(obs, pts, ps, warm):
            proj, valid = project_board(h, lens, pose, p, afp=afp)
            r = proj - u
            r[~valid] = INVALID_PX
            out.append(r.reshape(-1))
        out.append(thickness_prior(x[n_axis:n_axis + n_free], prior))
        return np.concatenate(out)

    # view of each residual (the prior's rows move with no pose: any view will do)
    rows = np.concatenate([np.repeat(np.arange(n_views), [2 * u.shape[0] for u in obs]),
                           np.zeros(0 if prior is None else n_free, dtype=int)])

    def jacobian(x: np.ndarray) -> np.ndarray:
        return block_sparse_jacobian(residuals, x, n_shared=n_h, n_views=n_views, view_of_residual=rows)

    if refine_outer_index and mu[-1] <= 1.0:
        raise RefineError(f'refine_outer_index needs a start outer index > 1, got {mu[-1]}')
    mu_start = [np.log(mu[-1] - 1.0)] if refine_outer_index else []
    x0 = np.concatenate([np.zeros(n_axis), np.log(dist0[free]), mu_start, np.zeros(6 * n_views)])
    # typical step sizes (rad, log m, m): x_scale='jac' lets a weakly observed axis (Case 2) run away
    scale = np.concatenate([np.full(n_axis, 0.01), np.full(n_free + len(mu_start), 0.1),
                            np.full(6 * n_views, 0.01)])
    if method == 'lm' and loss != 'linear':
        raise RefineError(f"loss {loss!r} needs method='trf' (Levenberg-Marquardt is least squares only)")
    extra = {} if method == 'lm' else {'loss': loss, 'f_scale': f_scale_px}
    res = least_squares(residuals, x0, jac=jacobian, method=method, x_scale=scale, max_nfev=max_nfev,
                        xtol=1e-10, ftol=1e-10, gtol=1e-10, **extra)
    h, ps = unpack(res.x)
    rms, n_bad = [], 0
    for u, p, pose in zip(obs, pts, ps):
        proj, valid = project_board(h, lens, pose, p)
        n_bad += int((~valid).sum())
        err = np.sum((proj[valid] - u[valid]) ** 2, axis=-1)
        rms.append(float(np.sqrt(np.mean(err))) if err.size else np.nan)
    cov = parameter_covariance(res.jac, res.fun)[:n_h, :n_h]
    unc = port_uncertainty(cov, distances=np.asarray(h.distances), free=free, axis=refine_axis,
                           outer_index=h.indices[-1] if refine_outer_index else None)
    return RefineResult(housing=h, poses=tuple(ps), rms_px=np.array(rms), cost=float(res.cost), n_invalid=n_bad,
                        refined_layers=free, success=bool(res.success), message=str(res.message),
                        nfev=int(res.nfev), uncertainty=unc)

"""Standard errors of refined calibration parameters: the Gauss-Newton covariance at the optimum.

For residuals ``r(x)`` (pixels) with independent Gaussian noise of variance ``s^2``, the
covariance of the least-squares estimate is ``s^2 (J^T J)^-1`` (the Cramér-Rao bound,
evaluated at the estimate; Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., §5.2),
with ``s^2 = |r|^2 / (m - n)`` when the noise is not known. Agrawal et al. 2012 §7 shows why
it matters here: a thin port seen from far leaves only a combination of the layer
thicknesses and the board distance observable, so a refined thickness can sit anywhere along
a flat valley while the reprojection error stays at the noise floor. The standard error is
what tells a user that the number is not determined by the views.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import CalibrationError

# relative eigenvalue of the column-normalised J^T J below which a direction counts as unobserved
_RANK_TOL = 1e-13


def parameter_covariance(jac: np.ndarray, residuals: np.ndarray, *, sigma_px: float | None = None) -> np.ndarray:
    """Covariance ``s^2 (J^T J)^-1`` (N, N) of the parameters at a least-squares optimum.

    Args:
        jac: (M, N) Jacobian of the residuals at the optimum.
        residuals: (M,) residuals at the optimum (pixels).
        sigma_px: pixel noise standard deviation; default the residual's own
            ``sqrt(|r|^2 / (M - N))``.

    Returns:
        (N, N) covariance; a parameter on an unobserved direction (``J^T J`` singular to
        working precision) has infinite variance rather than the zero a pseudo-inverse gives.
    """
    j = np.asarray(jac, dtype=np.float64)
    r = np.asarray(residuals, dtype=np.float64).reshape(-1)
    if j.ndim != 2 or j.shape[0] != r.size:
        raise ValueError(f'jac must be (M, N) with M = {r.size} residuals, got {j.shape}')
    m, n = j.shape
    if sigma_px is None:
        if m <= n:
            raise CalibrationError(f'{m} residuals for {n} parameters: the noise level is not estimable')
        sigma_px = float(np.sqrt(r @ r / (m - n)))
    norms = np.linalg.norm(j, axis=0)
    scale = np.where(norms > 0.0, 1.0 / np.where(norms > 0.0, norms, 1.0), 0.0)
    a = (j * scale).T @ (j * scale)  # column-normalised: the eigenvalue test is unit-free
    w, v = np.linalg.eigh(a)
    with np.errstate(divide='ignore'):
        inv_w = np.where(w > _RANK_TOL * max(float(w.max()), 1e-300), 1.0 / w, np.inf)
    cov = (v * inv_w) @ v.T if np.isfinite(inv_w).all() else _with_unobserved(v, inv_w)
    with np.errstate(invalid='ignore'):  # inf * 0 of an idle column: set to inf just below
        cov = cov * np.outer(scale, scale) * sigma_px ** 2
    cov[norms == 0.0, :] = np.inf
    cov[:, norms == 0.0] = np.inf
    return cov


def _with_unobserved(v: np.ndarray, inv_w: np.ndarray) -> np.ndarray:
    """Finite part of the covariance plus infinity on every parameter an unobserved direction touches."""
    finite = np.isfinite(inv_w)
    cov = (v[:, finite] * inv_w[finite]) @ v[:, finite].T
    touched = (np.abs(v[:, ~finite]) > 1e-9).any(axis=1)
    cov[touched, :] = np.inf
    cov[:, touched] = np.inf
    return cov


@dataclass(frozen=True)
class PortUncertainty:
    """1-sigma standard errors of one refined port.

    Attributes:
        axis_deg: angular standard error of the port normal (deg), ``sqrt`` of the trace of
            its 2x2 tangent covariance; NaN if the axis was held.
        distances_m: (k,) standard error of each layer thickness (m); NaN for a layer held
            fixed or one that leaves no trace (index equal to the outer one).
        distances_rel: (k,) the same relative to the thickness.
        outer_index: standard error of the outer (water) index; NaN if it was not refined.
    """

    axis_deg: float
    distances_m: np.ndarray
    distances_rel: np.ndarray
    outer_index: float

    def undetermined_layers(self, limit_rel: float = 0.1) -> list[int]:
        """Layers whose thickness the views leave uncertain by more than ``limit_rel``."""
        return [int(i) for i in np.flatnonzero(np.nan_to_num(self.distances_rel, nan=0.0) > limit_rel)]


def port_uncertainty(cov: np.ndarray, *, distances: np.ndarray, free: np.ndarray, axis: bool,
                     outer_index: float | None) -> PortUncertainty:
    """One port's standard errors from its block of the covariance.

    ``cov`` is ordered as the refinements pack a port: 2 axis tangent steps (rad, if
    ``axis``), the logarithms of the ``free`` (k,) thicknesses, then ``log(mu - 1)`` of the
    outer index (if ``outer_index`` is its refined value)."""
    sd = np.sqrt(np.diag(np.asarray(cov, dtype=np.float64)))
    n_axis = 2 if axis else 0
    axis_deg = float(np.degrees(np.sqrt(sd[0] ** 2 + sd[1] ** 2))) if axis else float('nan')
    d = np.asarray(distances, dtype=np.float64)
    rel = np.full(d.shape, np.nan)
    n_free = int(np.sum(free))
    rel[np.asarray(free, bool)] = sd[n_axis:n_axis + n_free]  # d(log d) = dd / d
    index_sd = float('nan') if outer_index is None else float((outer_index - 1.0) * sd[n_axis + n_free])
    return PortUncertainty(axis_deg=axis_deg, distances_m=rel * d, distances_rel=rel, outer_index=index_sd)


__all__ = ['PortUncertainty', 'parameter_covariance', 'port_uncertainty']

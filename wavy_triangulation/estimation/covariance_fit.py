"""Empirical distortion statistics from static points tracked under waves.

Alterman et al. 2017 §3.1 (eq. 12-13): "Object points known to be static, can
be observed for a short while ... providing samples of
``x ~ N(x_flat, Sigma_x)``. A Gaussian can be fitted to the tracked
projections, over several frames, thus empirically estimating Sigma_x" and
"The mean of the points estimates x_flat". §5 reports a lag-1 temporal
correlation of about 0.6 and cross-view correlations of 0.12-0.16; §7 uses
the long-tail mixture of eq. 40 around the fitted ``Sigma_x``.

Method of :func:`fit_distortion` (one view, ``tracks`` (P, F, 2)):

1. *Robust start.* ``x_flat`` of every point is started at its per-axis median
   over frames; ``Sigma_0`` comes from the pooled median residuals: per-axis
   scale ``1.4826 MAD`` and the Gnanadesikan-Kettenring correlation
   ``(s(u+v)^2 - s(u-v)^2) / (s(u+v)^2 + s(u-v)^2)`` of the standardised
   residuals ``u, v`` (``s`` = MAD scale).
2. *Iterated hard-rejection (trimmed) covariance.* Repeat until the inlier set
   is unchanged: ``x_flat_i`` = mean of point ``i``'s inliers; residual
   ``r = x - x_flat_i``; inliers are the samples whose standardised squared
   Mahalanobis distance is inside the chi-square(2) quantile
   ``c = -2 log(1 - inlier_probability)`` (9.21 for 99 %);
   ``Sigma = k(c) S / D`` with ``S`` the scatter of the inlier residuals.
   ``k(c) = P(chi2_2 <= c) / P(chi2_4 <= c) = (1 - e^{-c/2}) / (1 - e^{-c/2}(1 + c/2))``
   (1.049 at 99 %) is the consistency correction for truncating a Gaussian
   at ``c``, and ``D`` the expected residual variance in units of ``Sigma``,
   summed over the inliers: each ``x_flat_i`` is estimated from the same
   samples, so a residual of a sample in the mean has variance
   ``(1 - 1/m_i) Sigma`` (``D = sum_i (m_i - 1)``, the ``(F-1)/F``
   correction) and one outside it ``(1 + 1/m_i) Sigma``; the distances are
   standardised by those factors so the rejection rate on clean data is the
   nominal ``1 - inlier_probability`` even for few frames.
3. With ``temporal='ar1'`` the frames are modelled as AR(1) per axis
   (``corr(d_t, d_{t+k}) = rho^k``): the variance factors above become
   ``1 - 2 (R a)_t + a^T R a`` (``a`` the mean's weights, ``R_tu = rho^|t-u|``),
   which removes the extra shrinkage that mean removal causes for correlated
   frames (``Var(mean)`` is ``(1+rho)/(1-rho)`` times larger than ``Sigma/m``),
   and ``rho`` itself is de-biased by solving for the ``rho`` whose expected
   mean-removed lag-1 sample correlation equals the observed one. The default
   ``'independent'`` reports the mean-removed lag-1 sample correlation, which
   is low by O(1/F) (-1/(F-1) for independent frames, about -1.8/F at
   rho = 0.6: -0.03 at F = 60), and, for correlated frames, a ``Sigma`` that
   is low by about ``2 rho / ((1 - rho) F)`` (-5 % at rho = 0.6, F = 60).
4. The lag-1 correlation uses the consecutive residual pairs ``(r_t, r_{t+1})``
   trimmed jointly by their own 4-D Mahalanobis ellipsoid (started from the
   pairs of inliers): elliptical truncation of a Gaussian scales every entry
   of its covariance alike, so unlike per-sample trimming it does not bias
   the correlation. :func:`cross_view_correlation` does the same with the
   stacked residuals of the two views.

Accuracy on Gaussian data (Monte Carlo, 99 % cut-off): after the corrections
the variances are low by about 0.1/F from the coupling of trimming and mean
removal (-1 % at F = 8, -2.5 % at F = 3, < 0.5 % at F >= 60; it vanishes as
``inlier_probability -> 1``), against -1/F (-12.5 % at F = 8) uncorrected;
the 'ar1' lag-1 estimate and the cross-view correlation are unbiased to
about 0.005.

All arrays are pixels; NaN in either coordinate marks a missing frame.
numpy only, vectorised over points and frames.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import InputError
from ..geometry.checks import ValueEquality
from .distortion_model import DistortionKind, DistortionModel

Temporal = Literal['independent', 'ar1']

_MAD_TO_SIGMA = 1.482602218505602


# --------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class FitResult(ValueEquality):
    """Result of :func:`fit_distortion` for one view.

    Attributes:
        model: the fitted :class:`DistortionModel` (``Sigma_x`` (2, 2) px^2 and
            the requested kind / alpha / tail_scale).
        n_samples: finite samples of the usable points (points with >= 2
            finite frames) that entered the fit.
        n_points: usable points.
        outlier_fraction: share of those samples rejected by the chi-square
            cut-off (about ``1 - inlier_probability`` on clean Gaussian data).
        flat: (P, 2) estimated flat pixels ``x_flat`` (mean of each point's
            inliers; the single sample for a point seen once; NaN if never).
        lag1_autocorrelation: (2,) per-axis lag-1 temporal correlation of the
            residuals over consecutive frame pairs, trimmed jointly (module
            docstring, step 4; NaN when fewer than 5 pairs). The mean-removed
            sample value for ``temporal='independent'`` (low by O(1/F), see
            the module docstring), the de-biased AR(1) estimate for
            ``temporal='ar1'``.
        inliers: (P, F) bool, the samples kept by the final cut-off.
        temporal: the temporal model used (``'independent'`` or ``'ar1'``).
    """

    model: DistortionModel
    n_samples: int
    n_points: int
    outlier_fraction: float
    flat: np.ndarray
    lag1_autocorrelation: np.ndarray
    inliers: np.ndarray
    temporal: str = 'independent'

    @property
    def covariance(self) -> np.ndarray:
        """``Sigma_x`` (2, 2) in px^2."""
        return self.model.covariance

    @property
    def sigma(self) -> np.ndarray:
        """Per-axis standard deviations (2,) in px."""
        return self.model.sigma


# --------------------------------------------------------------------------- validation
def as_tracks(value: object, *, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(P, F, 2) float copy with a frame NaN in both coordinates if in either; and the (P, F) valid mask."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be a numeric (P, F, 2) array, got {type(value).__name__}') from exc
    if arr.ndim != 3 or arr.shape[2] != 2:
        raise ValueError(f'{name} must have shape (P, F, 2) (points, frames, pixel xy), got {arr.shape}')
    if arr.shape[0] < 1 or arr.shape[1] < 2:
        raise InputError(f'{name} needs at least 1 point and 2 frames, got shape {arr.shape}')
    if np.isinf(arr).any():
        raise ValueError(f'{name} must be finite or NaN (missing frame), got +-inf')
    valid = ~np.isnan(arr).any(axis=2)
    if not valid.any():
        raise InputError(f'{name} contains no finite samples (all NaN)')
    arr[~valid] = np.nan
    return arr, valid


def _check_options(kind: object, alpha: float, tail_scale: float, min_samples: int,
                   inlier_probability: float, temporal: str, max_iter: int) -> float:
    """Validate the shared options; return the chi-square(2) cut-off."""
    DistortionModel(np.eye(2), kind=kind, alpha=alpha, tail_scale=tail_scale)  # type: ignore[arg-type]
    if int(min_samples) != min_samples or min_samples < 3:
        raise ValueError(f'min_samples must be an integer >= 3, got {min_samples!r}')
    if not 0.5 < float(inlier_probability) < 1.0:
        raise ValueError(f'inlier_probability must be in (0.5, 1), got {inlier_probability!r}')
    if temporal not in ('independent', 'ar1'):
        raise ValueError(f"temporal must be 'independent' or 'ar1', got {temporal!r}")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f'max_iter must be a positive integer, got {max_iter!r}')
    return -2.0 * float(np.log1p(-float(inlier_probability)))


def trim_consistency_factor(cutoff: float) -> float:
    """``k(c) = P(chi2_2 <= c) / P(chi2_4 <= c)``: rescales the covariance of a
    2-D Gaussian sample trimmed at squared Mahalanobis distance ``c`` back to
    the untrimmed covariance."""
    e = np.exp(-0.5 * cutoff)
    return float((1.0 - e) / (1.0 - e * (1.0 + 0.5 * cutoff)))


# --------------------------------------------------------------------------- helpers
def _mad_scale(z: np.ndarray) -> float:
    return _MAD_TO_SIGMA * float(np.median(np.abs(z - np.median(z))))


def _robust_start(res: np.ndarray, *, name: str) -> np.ndarray:
    """Robust (2, 2) covariance of pooled residuals (n, 2): MAD scales + Gnanadesikan-Kettenring correlation."""
    scales = np.array([_mad_scale(res[:, 0]), _mad_scale(res[:, 1])])
    plain = res.std(axis=0)
    scales = np.where(scales > 0.0, scales, plain)  # e.g. integer-pixel tracks with tiny distortion
    if np.any(scales <= 0.0):
        axis = 'xy'[int(np.argmin(scales))]
        raise InputError(f'{name}: the tracks do not move along {axis}; the distortion covariance is singular')
    u = res[:, 0] / scales[0]
    v = res[:, 1] / scales[1]
    sp, sm = _mad_scale(u + v) ** 2, _mad_scale(u - v) ** 2
    corr = 0.0 if sp + sm <= 0.0 else float(np.clip((sp - sm) / (sp + sm), -0.95, 0.95))
    off = corr * scales[0] * scales[1]
    return np.array([[scales[0] ** 2, off], [off, scales[1] ** 2]])


def _quad(r: np.ndarray, prec: np.ndarray) -> np.ndarray:
    return prec[0, 0] * r[..., 0] ** 2 + 2.0 * prec[0, 1] * r[..., 0] * r[..., 1] + prec[1, 1] * r[..., 1] ** 2


def _mean_operator(mask: np.ndarray, rho: np.ndarray, lag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For the mean over each point's ``mask`` frames (weights ``a`` (P, F)) and AR(1) correlation
    ``rho`` (2,) per axis: ``R a`` (P, F, 2) and ``a^T R a`` (P, 2)."""
    m = mask.sum(axis=1)
    a = mask / np.maximum(m, 1)[:, None]
    if not np.any(rho):
        ra = np.repeat(a[..., None], 2, axis=2)
    else:
        corr = rho[:, None, None] ** lag[None]  # (2, F, F)
        ra = np.moveaxis(np.matmul(a[None], corr), 0, -1)  # (P, F, 2)
    q = np.einsum('pf,pfj->pj', a, ra)
    return ra, q


def _chi2_even_cdf(x: float, dof: int) -> float:
    """CDF of chi-square with an even number of degrees of freedom (closed form)."""
    h = 0.5 * x
    term, total = 1.0, 1.0
    for k in range(1, dof // 2):
        term *= h / k
        total += term
    return float(1.0 - np.exp(-h) * total)


def _chi2_even_quantile(q: float, dof: int) -> float:
    lo, hi = 0.0, 1.0
    while _chi2_even_cdf(hi, dof) < q:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _chi2_even_cdf(mid, dof) < q else (lo, mid)
    return 0.5 * (lo + hi)


def joint_trimmed_covariance(z: np.ndarray, valid: np.ndarray, mask: np.ndarray, inlier_probability: float,
                              max_iter: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Trimmed second-moment matrix (D, D) of stacked zero-mean residuals ``z`` (P, F, D)
    (two views, or two consecutive frames), and the (P, F) mask of the samples kept.

    Rejection uses the joint ellipsoid (chi-square(4) quantile) and is iterated
    from ``mask``; truncating by a Mahalanobis ellipsoid of the joint Gaussian
    shrinks all its entries by the same factor, so correlations computed from
    it are not biased by the trimming (per-view trimming would bias them low
    by about 3 % at 99 %).
    """
    dim = z.shape[-1]
    cutoff = _chi2_even_quantile(inlier_probability, dim)
    kc = _chi2_even_cdf(cutoff, dim) / _chi2_even_cdf(cutoff, dim + 2)
    for _ in range(max_iter):
        zm = z[mask]
        cov = kc * zm.T @ zm / max(len(zm), 1)
        prec = np.linalg.pinv(cov)  # pinv: perfectly correlated blocks are singular
        new = valid & (np.einsum('pfi,ij,pfj->pf', z, prec, z) <= cutoff)
        if np.array_equal(new, mask):
            break
        mask = new
    zm = z[mask]
    return zm.T @ zm / max(len(zm), 1), mask


def _lag1_correlation(r: np.ndarray, valid: np.ndarray, mask: np.ndarray,
                      inlier_probability: float) -> tuple[np.ndarray, np.ndarray]:
    """Pooled lag-1 correlation (2,) of residuals ``r`` (P, F, 2) over consecutive frame pairs, and the
    (P, F-1) mask of the pairs used.

    The pairs ``(r_t, r_{t+1})`` are trimmed jointly (4-D ellipsoid, see
    :func:`joint_trimmed_covariance`, started from the pairs of inliers), so
    the trimming does not bias the correlation; mean removal still does.
    """
    pair_valid = valid[:, :-1] & valid[:, 1:]
    pair = mask[:, :-1] & mask[:, 1:]
    if pair.sum() < 5:
        return np.full(2, np.nan), pair
    z = np.concatenate([r[:, :-1], r[:, 1:]], axis=2)
    z = np.where(pair_valid[..., None], z, 0.0)
    cov, pair = joint_trimmed_covariance(z, pair_valid, pair, inlier_probability)
    sd = np.sqrt(np.diag(cov))
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.array([cov[0, 2] / (sd[0] * sd[2]), cov[1, 3] / (sd[1] * sd[3])]), pair


def _expected_lag1(rho: np.ndarray, mask: np.ndarray, pair: np.ndarray, lag: np.ndarray) -> np.ndarray:
    """Expected mean-removed lag-1 sample correlation (2,) under AR(1) with ``rho`` (2,)."""
    ra, q = _mean_operator(mask, rho, lag)
    var = 1.0 - 2.0 * ra + q[:, None, :]  # (P, F, 2)
    cross = rho[None, None, :] - ra[:, :-1] - ra[:, 1:] + q[:, None, :]
    pw = pair[..., None]
    num = (cross * pw).sum(axis=(0, 1))
    den = np.sqrt((var[:, :-1] * pw).sum(axis=(0, 1)) * (var[:, 1:] * pw).sum(axis=(0, 1)))
    return num / np.maximum(den, 1e-300)


def _debias_rho(raw: np.ndarray, mask: np.ndarray, pair: np.ndarray, lag: np.ndarray) -> np.ndarray:
    """Solve ``expected_lag1(rho) = raw`` per axis by bisection on [-0.99, 0.99]."""
    lo, hi = np.full(2, -0.99), np.full(2, 0.99)
    target = np.where(np.isfinite(raw), raw, 0.0)
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        above = _expected_lag1(mid, mask, pair, lag) > target
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    return np.where(np.isfinite(raw), 0.5 * (lo + hi), np.nan)


def _stats(x: np.ndarray, mask: np.ndarray, mu_prev: np.ndarray, rho: np.ndarray, lag: np.ndarray,
           kc: float, *, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One step: inlier means (P, 2), residuals (P, F, 2), variance factors (P, F, 2), Sigma (2, 2)."""
    m = mask.sum(axis=1)
    xz = np.where(mask[..., None], x, 0.0)
    mu = np.where((m > 0)[:, None], xz.sum(axis=1) / np.maximum(m, 1)[:, None], mu_prev)
    r = x - mu[:, None, :]
    ra, q = _mean_operator(mask, rho, lag)
    var = np.maximum(1.0 - 2.0 * ra + q[:, None, :], 1e-12)  # Var(r) / Sigma, per sample and axis
    rz = np.where(mask[..., None], r, 0.0)
    scatter = np.einsum('pfi,pfj->ij', rz, rz)
    dof = np.where(mask[..., None], 1.0 - 2.0 * ra + q[:, None, :], 0.0).sum(axis=(0, 1))
    if np.any(dof <= 0.5):
        raise InputError(f'{name}: too few inlier samples per point to estimate the covariance')
    cov = kc * scatter / np.sqrt(np.outer(dof, dof))
    cov = 0.5 * (cov + cov.T)
    if np.linalg.eigvalsh(cov)[0] <= 1e-12 * max(float(np.trace(cov)), 1e-300):
        raise InputError(f'{name}: the residual covariance is singular (no distortion, or along one '
                         f'direction only): {cov.tolist()}')
    return mu, r, var, cov


# --------------------------------------------------------------------------- single view
def fit_distortion(
    tracks: np.ndarray,
    *,
    kind: str | DistortionKind = 'gaussian',
    alpha: float = 0.98,
    tail_scale: float = 7.0,
    min_samples: int = 10,
    inlier_probability: float = 0.99,
    temporal: Temporal = 'independent',
    max_iter: int = 50,
    _name: str = 'tracks',
) -> FitResult:
    """Fit ``Sigma_x`` of one view to static points tracked over frames (module docstring).

    Args:
        tracks: (P, F, 2) pixels of P static points over F frames in one view;
            NaN (in either coordinate) marks a missing frame.
        kind, alpha, tail_scale: passed to the returned :class:`DistortionModel`
            (the fit itself is the robust core Gaussian; for ``'mixture'`` the
            rejected samples are what the eq. 40 tail models).
        min_samples: minimum number of finite samples of points seen in >= 2 frames.
        inlier_probability: chi-square(2) quantile of the rejection cut-off.
        temporal: ``'independent'`` frames (the paper's eq. 19 assumption) or
            ``'ar1'`` (de-bias Sigma and the lag-1 correlation for mean removal
            under AR(1) frame-to-frame correlation).
        max_iter: cap on the reweighting iterations (per ``rho`` update).

    Returns:
        :class:`FitResult`.

    Raises:
        ValueError: naming the bad input (shape, inf, all NaN, too few samples,
            singular covariance, bad option).
    """
    name = _name
    cutoff = _check_options(kind, alpha, tail_scale, min_samples, inlier_probability, temporal, max_iter)
    x, valid = as_tracks(tracks, name=name)
    n_frames = x.shape[1]
    counts = valid.sum(axis=1)
    usable = counts >= 2
    valid_u = valid & usable[:, None]
    n_samples = int(valid_u.sum())
    if n_samples < min_samples:
        raise InputError(f'{name} has {n_samples} usable samples (finite frames of points tracked in >= 2 '
                         f'frames), fewer than min_samples={min_samples}')
    kc = trim_consistency_factor(cutoff)
    lag = np.abs(np.arange(n_frames)[:, None] - np.arange(n_frames)[None, :])

    # robust start: per-point median, MAD / GK covariance of the pooled residuals
    mu = np.full((x.shape[0], 2), np.nan)
    mu[usable] = np.nanmedian(x[usable], axis=1)
    r0 = x - mu[:, None, :]
    cov = _robust_start(r0[valid_u], name=name)
    mask = valid_u & (_quad(np.where(valid_u[..., None], r0, 0.0), np.linalg.inv(cov)) <= cutoff)

    rho = np.zeros(2)
    n_outer = 1 if temporal == 'independent' else 8
    for _outer in range(n_outer):
        for _ in range(max_iter):
            mu, r, var, cov = _stats(x, mask, mu, rho, lag, kc, name=name)
            rt = np.where(valid_u[..., None], r / np.sqrt(var), 0.0)
            new = valid_u & (_quad(rt, np.linalg.inv(cov)) <= cutoff)
            if np.array_equal(new, mask):
                break
            mask = new
        if temporal == 'ar1':
            raw, pair = _lag1_correlation(x - mu[:, None, :], valid_u, mask, inlier_probability)
            new_rho = np.clip(np.nan_to_num(_debias_rho(raw, mask, pair, lag)), -0.99, 0.99)
            done = bool(np.max(np.abs(new_rho - rho)) < 1e-3)
            rho = new_rho
            if done:
                break
    mu, r, _var, cov = _stats(x, mask, mu, rho, lag, kc, name=name)  # consistent with the final mask
    raw, pair = _lag1_correlation(r, valid_u, mask, inlier_probability)
    lag1 = raw if temporal == 'independent' else _debias_rho(raw, mask, pair, lag)

    flat = np.full((x.shape[0], 2), np.nan)
    flat[usable] = mu[usable]
    single = counts == 1
    if single.any():
        flat[single] = np.nanmax(np.where(valid[single][..., None], x[single], -np.inf), axis=1)
    inliers = mask.copy()
    inliers.setflags(write=False)
    flat.setflags(write=False)
    lag1 = np.asarray(lag1, dtype=np.float64)
    lag1.setflags(write=False)
    model = DistortionModel(covariance=cov, kind=kind, alpha=alpha, tail_scale=tail_scale)  # type: ignore[arg-type]
    return FitResult(model=model, n_samples=n_samples, n_points=int(usable.sum()),
                     outlier_fraction=float(1.0 - mask.sum() / n_samples), flat=flat,
                     lag1_autocorrelation=lag1, inliers=inliers, temporal=temporal)


# --------------------------------------------------------------------------- coarse grid

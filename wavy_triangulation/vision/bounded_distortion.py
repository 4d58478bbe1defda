"""Local geometric consistency of matches, in the spirit of bounded distortion (Lipman et al. 2014, ref. [19]).

Alterman et al. 2017 §2.3 filter SIFT matches with [19], which keeps a maximal
set of matches whose left-to-right map has bounded local distortion. Here the
same idea is reduced to a cheap local test on a Delaunay graph of the left
pixels. Match ``m`` has the displacement ``D_m = x_m^R - x_m^L``. For two
neighbours ``m, n`` on one smooth surface,

    D_m - D_n = [g(x_m) - g(x_n)] + (d_m^R - d_n^R) - (d_m^L - d_n^L),

where ``g`` is the flat-water stereo map (disparity, smooth with depth) and
``d`` the random refractive distortions (eq. 12). Two bounds follow:

* the distortion term: left and right distortions are independent (§3.3),
  but within one view ``d`` is a smooth random field (the WAI slope has a
  correlation length, §3.3): with correlation ``rho(l) = exp(-(l / l_c)^2)``
  between pixels ``l`` apart, ``e ~ N(0, C)``,
  ``C = 2 (Sigma_L + Sigma_R) (1 - rho(l)) + 4 s^2 I`` (``s``: keypoint
  localisation noise), and the Mahalanobis length ``e^T C^-1 e`` stays below
  the 2-dof chi-square ``quantile``. ``l_c = None`` takes ``rho = 0`` (four
  independent distortions, the loosest bound). ``l_c`` in px is about
  ``f * L / Z_flat`` for a slope correlation length ``L`` on the surface
  ``Z_flat`` above the camera (pool rig, f = 500 px, 15 cm deep: neighbour
  differences of correct matches grow ~0.07 px per px, i.e. ``l_c`` ~ 75 px);
* the geometric term: its length is at most ``gradient_limit * |x_m - x_n|``,
  the disparity-gradient limit of stereo (PMF; slanted or separated surfaces
  change disparity at most that fast per pixel of image distance).

An edge *violates* when ``D_m - D_n``, shortened by the geometric slack along
its own direction, is still beyond the distortion bound. A gross mismatch
violates most of its edges, a correct neighbour only the one to it. Each round
removes every match that is a local maximum of the violation score (violations,
then violated fraction) among its violating neighbours, re-triangulates and
repeats until no edge violates; what remains is a maximal consistent set in
this greedy sense.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, QhullError

from ..estimation.chi_square import chi2_quantile


@dataclass(frozen=True)
class BoundedDistortionParams:
    """Settings of :func:`bounded_distortion_filter`.

    Attributes:
        quantile: 2-dof chi-square quantile of the distortion bound, in (0, 1).
        gradient_limit: geometric slack, px of displacement change per px of edge length (>= 0).
        correlation_length_px: ``l_c`` of the distortion field (px), or None (uncorrelated).
        localization_px: keypoint localisation noise ``s`` (px, >= 0).
        max_rounds: at most this many removal rounds.
    """

    quantile: float = 0.999
    gradient_limit: float = 0.2
    correlation_length_px: float | None = None
    localization_px: float = 0.5
    max_rounds: int = 200

    def __post_init__(self) -> None:
        if not 0.0 < float(self.quantile) < 1.0:
            raise ValueError(f'BoundedDistortionParams.quantile must be in (0, 1), got {self.quantile!r}')
        if not (np.isfinite(self.gradient_limit) and float(self.gradient_limit) >= 0.0):
            raise ValueError(f'BoundedDistortionParams.gradient_limit must be >= 0, got {self.gradient_limit!r}')
        lc = self.correlation_length_px
        if lc is not None and not (np.isfinite(lc) and float(lc) > 0.0):
            raise ValueError(f'BoundedDistortionParams.correlation_length_px must be > 0 or None, got {lc!r}')
        if not (np.isfinite(self.localization_px) and float(self.localization_px) >= 0.0):
            raise ValueError(f'BoundedDistortionParams.localization_px must be >= 0, got {self.localization_px!r}')
        if int(self.max_rounds) < 1:
            raise ValueError(f'BoundedDistortionParams.max_rounds must be >= 1, got {self.max_rounds!r}')


def delaunay_edges(points: np.ndarray) -> np.ndarray:
    """Unique undirected edges (E, 2) (i < j) of the Delaunay triangulation of ``points`` (N, 2);
    none when fewer than 3 points or all collinear."""
    if len(points) < 3:
        return np.zeros((0, 2), dtype=np.intp)
    try:
        tri = Delaunay(points)
    except (QhullError, ValueError):
        return np.zeros((0, 2), dtype=np.intp)
    s = tri.simplices
    e = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


def edge_violations(left: np.ndarray, right: np.ndarray, edges: np.ndarray, covariances: np.ndarray,
                    params: BoundedDistortionParams) -> np.ndarray:
    """Which edges (E,) violate the bound (module docstring); ``covariances`` (2, 2, 2)."""
    disp = right - left
    dd = disp[edges[:, 0]] - disp[edges[:, 1]]
    length = np.linalg.norm(left[edges[:, 0]] - left[edges[:, 1]], axis=1)
    norm = np.linalg.norm(dd, axis=1)
    shrink = np.maximum(0.0, 1.0 - float(params.gradient_limit) * length / np.maximum(norm, 1e-12))
    e = dd * shrink[:, None]
    lc = params.correlation_length_px
    decorrelated = np.ones_like(length) if lc is None else -np.expm1(-(length / float(lc)) ** 2)
    c = 2.0 * (covariances[0] + covariances[1]) * decorrelated[:, None, None] \
        + 4.0 * float(params.localization_px) ** 2 * np.eye(2)
    det = c[:, 0, 0] * c[:, 1, 1] - c[:, 0, 1] * c[:, 1, 0]
    # e^T C^-1 e with the closed-form 2x2 inverse
    m2 = (c[:, 1, 1] * e[:, 0] ** 2 - 2.0 * c[:, 0, 1] * e[:, 0] * e[:, 1] + c[:, 0, 0] * e[:, 1] ** 2) \
        / np.maximum(det, 1e-300)
    return m2 > float(chi2_quantile(params.quantile, 2))


def bounded_distortion_filter(left: np.ndarray, right: np.ndarray, covariances: np.ndarray,
                              params: BoundedDistortionParams = BoundedDistortionParams()) -> np.ndarray:
    """Keep mask (M,) of a locally consistent subset of matches.

    Args:
        left, right: (M, 2) matched pixels.
        covariances: (2, 2, 2) ``Sigma_x`` of the left and right view (px^2).
        params: bound settings.

    Returns:
        Boolean (M,). Non-finite matches are dropped; with fewer than 3 finite
        (or collinear) matches there is no graph to test and all finite ones are kept.
    """
    left = np.asarray(left, dtype=np.float64).reshape(-1, 2)
    right = np.asarray(right, dtype=np.float64).reshape(-1, 2)
    cov = np.asarray(covariances, dtype=np.float64)
    if left.shape != right.shape or cov.shape != (2, 2, 2):
        raise ValueError(f'bounded_distortion_filter: left/right must be (M, 2) alike and covariances (2, 2, 2), '
                         f'got {left.shape}, {right.shape}, {cov.shape}')
    keep = np.isfinite(left).all(axis=1) & np.isfinite(right).all(axis=1)
    for _ in range(int(params.max_rounds)):
        idx = np.nonzero(keep)[0]
        edges = delaunay_edges(left[idx])
        if not len(edges):
            break
        bad = edge_violations(left[idx], right[idx], edges, cov, params)
        if not bad.any():
            break
        n = len(idx)
        degree = np.bincount(edges.ravel(), minlength=n)
        viol = np.bincount(edges[bad].ravel(), minlength=n)
        score = viol + 0.5 * viol / np.maximum(degree, 1)  # count first, violated fraction breaks ties
        vb = edges[bad]
        # a match survives a round if some violating neighbour scores strictly higher
        beaten = np.zeros(n, dtype=bool)
        np.logical_or.at(beaten, vb[:, 0], score[vb[:, 1]] > score[vb[:, 0]])
        np.logical_or.at(beaten, vb[:, 1], score[vb[:, 0]] > score[vb[:, 1]])
        remove = (viol > 0) & ~beaten
        keep[idx[remove]] = False
    return keep

"""The Cramér–Rao bound of the benchmarks, from a simulated bag's own true distortions.

Per point, ``C = VIF(N) / N * (sum_v J_v^T Sigma_v^-1 J_v)^-1`` at the true point (``J_v`` the
Jacobian of the flat projection ``x_flat`` of view v, Alterman eq. 6-11), with ``Sigma_v`` and
the autocorrelation (through the variance inflation factor ``VIF`` of
``estimation.autocorrelation``) measured from the sidecar's exact distorted minus flat pixels;
the error it predicts is the median of ``|e|``, ``e ~ N(0, C)``.
"""
from __future__ import annotations

import warnings

import numpy as np

from wavy_triangulation.estimation.autocorrelation import variance_inflation


def measured_statistics(truth: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per-view Sigma (V, 2, 2) and the autocorrelation (K,) of the bag's true distortions, of the sample
    points inside the image (a point far outside the view, as a moving rig leaves it, has no meaningful
    distorted pixel)."""
    flat = np.array(truth['flat_pixels'], dtype=float)  # (F, V, P, 2)
    d = np.array(truth['distorted_pixels'], dtype=float) - flat
    size = np.array([c['size'] for c in truth['cameras']], dtype=float)[None, :, None]  # (1, V, 1, 2)
    d = np.where(((flat >= 0.0) & (flat <= size - 1.0)).all(axis=-1, keepdims=True), d, np.nan)
    with warnings.catch_warnings():  # a point never in the image has no mean: NaN, as it should
        warnings.simplefilter('ignore', RuntimeWarning)
        d = d - np.nanmean(d, axis=0, keepdims=True)  # (F, V, P, 2)
    sigma = np.stack([np.cov(d[:, v].reshape(-1, 2)[np.isfinite(d[:, v].reshape(-1, 2)).all(1)].T)
                      for v in range(d.shape[1])])
    var = np.nanmean(d * d)
    rho = np.array([1.0] + [np.nanmean(d[k:] * d[:-k]) / var for k in range(1, d.shape[0] // 2)])
    return sigma, rho


def crlb_median_error(sc, points: np.ndarray, sigma: np.ndarray, rho: np.ndarray,  # type: ignore[no-untyped-def]
                      n: int | np.ndarray) -> np.ndarray:
    """Per point (P,), the median of |e| with e ~ N(0, C_CRLB(n)) (module docstring); ``n`` one
    frame count for all, or one per point (P,)."""
    info = np.zeros((len(points), 3, 3))
    for v, cam in enumerate(sc.cameras):
        j = cam.project(points, jacobian=True).jacobian
        info += np.einsum('pji,jk,pkl->pil', j, np.linalg.inv(sigma[v]), j)
    frames = np.asarray(n, dtype=np.float64)
    cov = np.linalg.inv(info) * np.reshape(variance_inflation(rho, frames) / frames, (-1, 1, 1))
    rng = np.random.default_rng(0)
    z = rng.standard_normal((len(points), 2000, 3))
    e = np.einsum('pij,psj->psi', np.linalg.cholesky(cov), z)
    return np.median(np.linalg.norm(e, axis=-1), axis=1)

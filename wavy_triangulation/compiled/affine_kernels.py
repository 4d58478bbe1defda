"""The robust affine field of a frame's residuals in one C loop (``estimation.shared_distortion``).

:func:`fit_affine` is the kernel of ``shared_distortion.fit_affine_numpy`` (its reference): the same
iteratively reweighted least squares with Tukey's biweight, the same medians; the normal equations
(at most 3x3) are solved by Gaussian elimination with partial pivoting instead of LAPACK, so the two
agree to rounding.
"""
from __future__ import annotations

import numpy as np

from . import extension


def fit_affine(anchors: np.ndarray, residuals: np.ndarray, base: np.ndarray, affine: bool, ridge_px2: float,
               iterations: int, tukey_c: float, min_anchors: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """The robust field of ``residuals`` (N, 2) at ``anchors`` (N, 2) with prior weights ``base`` (N,),
    N >= 1: centre (2,), coefficients (3, 2) (rows 1-2 zero for a shift-only fit), biweights (N,),
    leverages (N,) and the MAD sigma of what the field leaves."""
    a = np.ascontiguousarray(anchors, dtype=np.float64).reshape(-1, 2)
    r = np.ascontiguousarray(residuals, dtype=np.float64).reshape(-1, 2)
    n = len(a)
    if n < 1 or r.shape != (n, 2) or np.shape(base) != (n,):
        raise ValueError(f'fit_affine: anchors {a.shape}, residuals {r.shape} and weights {np.shape(base)}')
    centre, coef, w, leverage = np.empty(2), np.empty((3, 2)), np.empty(n), np.empty(n)
    sigma = extension().fit_affine(a, r, np.ascontiguousarray(base, dtype=np.float64), n, bool(affine),
                                   float(ridge_px2), int(iterations), float(tukey_c), int(min_anchors),
                                   centre, coef, w, leverage)
    return centre, coef, w, leverage, sigma

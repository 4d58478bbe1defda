"""The robust affine field of a frame's residuals in one compiled loop (``estimation.shared_distortion``).

:func:`fit_affine` is the kernel of ``shared_distortion.fit_affine_numpy`` (its reference): the same
iteratively reweighted least squares with Tukey's biweight, the same medians; the normal equations
(at most 3x3) are solved by Gaussian elimination with partial pivoting instead of LAPACK, so the two
agree to rounding.
"""
from __future__ import annotations

import math

import numpy as np

from . import kernel, warms


@kernel
def _median(x: np.ndarray) -> float:
    """The median of ``x`` (n,), n >= 1 (``np.median``: the mean of the two middle values for even n)."""
    s = np.sort(x)
    n = s.shape[0]
    h = n // 2
    return s[h] if n % 2 else 0.5 * (s[h - 1] + s[h])


@kernel
def _design(anchors: np.ndarray, centre: np.ndarray, affine: bool) -> np.ndarray:
    n = anchors.shape[0]
    d = np.ones((n, 3 if affine else 1))
    if affine:
        for i in range(n):
            d[i, 1] = anchors[i, 0] - centre[0]
            d[i, 2] = anchors[i, 1] - centre[1]
    return d


@kernel
def _normal(design: np.ndarray, w: np.ndarray, ridge: np.ndarray) -> np.ndarray:
    """``D^T W D + diag(ridge) sum(w) / n``."""
    n, p = design.shape
    a = np.zeros((p, p))
    for i in range(n):
        for j in range(p):
            wj = design[i, j] * w[i]
            for k in range(p):
                a[j, k] += wj * design[i, k]
    scale = w.sum() / n
    for j in range(p):
        a[j, j] += ridge[j] * scale
    return a


@kernel
def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` for small square ``a`` (p, p) and ``b`` (p, q), Gaussian elimination with partial pivoting."""
    p = a.shape[0]
    m = a.copy()
    x = b.copy()
    for c in range(p):
        piv = c
        for r in range(c + 1, p):
            if abs(m[r, c]) > abs(m[piv, c]):
                piv = r
        if piv != c:
            for k in range(p):
                m[c, k], m[piv, k] = m[piv, k], m[c, k]
            for k in range(x.shape[1]):
                x[c, k], x[piv, k] = x[piv, k], x[c, k]
        for r in range(c + 1, p):
            f = m[r, c] / m[c, c]
            for k in range(c, p):
                m[r, k] -= f * m[c, k]
            for k in range(x.shape[1]):
                x[r, k] -= f * x[c, k]
    for c in range(p - 1, -1, -1):
        for k in range(x.shape[1]):
            s = x[c, k]
            for j in range(c + 1, p):
                s -= m[c, j] * x[j, k]
            x[c, k] = s / m[c, c]
    return x


@kernel
def _fit(design: np.ndarray, w: np.ndarray, ridge: np.ndarray, residuals: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray]:
    """Weighted ridge least squares: the coefficients (p, 2) and the normal matrix (p, p)."""
    n, p = design.shape
    normal = _normal(design, w, ridge)
    rhs = np.zeros((p, 2))
    for i in range(n):
        for j in range(p):
            wj = design[i, j] * w[i]
            rhs[j, 0] += wj * residuals[i, 0]
            rhs[j, 1] += wj * residuals[i, 1]
    return _solve(normal, rhs), normal


@kernel
def _errors(design: np.ndarray, coef: np.ndarray, residuals: np.ndarray) -> np.ndarray:
    """``residuals - design @ coef`` (n, 2)."""
    n, p = design.shape
    rest = residuals.copy()
    for i in range(n):
        for j in range(p):
            rest[i, 0] -= design[i, j] * coef[j, 0]
            rest[i, 1] -= design[i, j] * coef[j, 1]
    return rest


@kernel
def fit_affine(anchors: np.ndarray, residuals: np.ndarray, base: np.ndarray, affine: bool, ridge_px2: float,
               iterations: int, tukey_c: float, min_anchors: int
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """The robust field of ``residuals`` (N, 2) at ``anchors`` (N, 2) with prior weights ``base`` (N,):
    centre (2,), coefficients (3, 2) (rows 1-2 zero for a shift-only fit), biweights (N,), leverages (N,)
    and the MAD sigma of what the field leaves (``shared_distortion.fit_affine_numpy``)."""
    n = anchors.shape[0]
    centre = np.zeros(2)
    for i in range(n):
        centre[0] += anchors[i, 0]
        centre[1] += anchors[i, 1]
    centre /= n
    design = _design(anchors, centre, affine)
    p = design.shape[1]
    ridge = np.zeros(p)
    ridge[1:] = ridge_px2
    w = base.copy()
    root = math.sqrt(2.0 * math.log(2.0))
    for _ in range(iterations + 1):
        coef, _normal_m = _fit(design, w, ridge, residuals)
        rest = _errors(design, coef, residuals)
        err = np.sqrt(rest[:, 0] ** 2 + rest[:, 1] ** 2)
        scale = _median(err) / root
        cut = max(tukey_c * scale, 1e-9)
        nonzero = 0
        for i in range(n):
            u = err[i] / cut
            w[i] = base[i] * ((1.0 - u * u) ** 2 if u < 1.0 else 0.0)
            if w[i] != 0.0:
                nonzero += 1
        if nonzero < min_anchors:
            w = base.copy()
            break
    coef, normal = _fit(design, w, ridge, residuals)
    inv = _solve(normal, np.identity(p))
    leverage = np.zeros(n)
    for i in range(n):
        s = 0.0
        for j in range(p):
            for k in range(p):
                s += design[i, j] * w[i] * inv[j, k] * design[i, k]
        leverage[i] = s
    full = np.zeros((3, 2))
    full[:p] = coef
    rest = _errors(design, coef, residuals)
    m0, m1 = _median(rest[:, 0].copy()), _median(rest[:, 1].copy())
    dev = np.empty(2 * n)
    for i in range(n):
        dev[2 * i] = abs(rest[i, 0] - m0)
        dev[2 * i + 1] = abs(rest[i, 1] - m1)
    sigma = 1.4826 * _median(dev)
    return centre, full, w, leverage, sigma


@warms
def _warm() -> None:
    anchors = np.arange(12.0).reshape(6, 2) ** 1.5
    fit_affine(anchors, np.zeros((6, 2)), np.ones(6), True, 100.0, 1, 4.685, 5)

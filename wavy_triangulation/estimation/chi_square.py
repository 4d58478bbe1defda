"""Chi-square quantiles without ``scipy.stats``, whose import alone took ~1.5 s of every process's start
here (``python -X importtime``: 1.56 of the 2.24 s a ``replay-batch`` worker spent importing the
pipeline).

``chi2.ppf(p, k) = 2 P^-1(k / 2, p)`` with ``P`` the regularised lower incomplete gamma function: the
expression ``scipy.stats.chi2`` evaluates (``chi2_gen._ppf``), so the thresholds are the same numbers
bit for bit (``test/estimation/test_chi_square.py``).
"""
from __future__ import annotations

import numpy as np
from scipy.special import gammaincinv


def chi2_quantile(p: float | np.ndarray, dof: float | np.ndarray) -> float | np.ndarray:
    """The ``p`` quantile (0 < p < 1) of the chi-square distribution with ``dof`` degrees of freedom
    (broadcast; a float for scalar input)."""
    out = 2.0 * gammaincinv(np.asarray(dof, dtype=np.float64) / 2.0, p)
    return float(out) if np.ndim(out) == 0 else out

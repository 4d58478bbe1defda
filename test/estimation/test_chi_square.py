"""``chi2_quantile`` against ``scipy.stats.chi2.ppf`` (the reference it replaces): the same numbers, bit for
bit, over the gates' quantiles and degrees of freedom and beyond; and the closed form for 2 dof."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.stats import chi2

from wavy_triangulation.estimation.chi_square import chi2_quantile


@pytest.mark.parametrize('dof', [1, 2, 3, 4, 5, 6, 8, 12, 0.5, 7.5])
def test_equals_scipy_stats_bit_for_bit(dof: float) -> None:
    p = np.array([1e-6, 0.01, 0.5, 0.9, 0.95, 0.99, 0.997, 0.999, 0.9999, 1 - 1e-9])
    got = chi2_quantile(p, dof)
    assert np.array_equal(got, chi2.ppf(p, dof))
    assert isinstance(chi2_quantile(0.99, dof), float) and chi2_quantile(0.99, dof) == chi2.ppf(0.99, dof)


def test_two_degrees_of_freedom_is_the_exponential_closed_form() -> None:
    p = np.linspace(0.01, 0.999, 50)
    assert np.allclose(chi2_quantile(p, 2), -2.0 * np.log1p(-p), rtol=1e-12)


def test_the_pipeline_no_longer_imports_scipy_stats() -> None:
    code = 'import sys, wavy_triangulation.pipeline; print("scipy.stats" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == 'False'

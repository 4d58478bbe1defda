"""Distortion PDF: costs against closed forms, IRLS weights, validation."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.errors import ParameterError
from scipy.stats import multivariate_normal

from wavy_triangulation.estimation import DistortionModel, uncertainty_threshold


def test_gaussian_cost_is_mahalanobis_squared() -> None:
    cov = np.array([[30.0, 6.0], [6.0, 12.0]])
    model = DistortionModel(covariance=cov)
    r = np.random.default_rng(0).normal(size=(50, 2)) * 5
    expect = np.einsum('ni,ij,nj->n', r, np.linalg.inv(cov), r)
    np.testing.assert_allclose(model.cost(r), expect, rtol=1e-12)


def test_mixture_cost_is_twice_the_relative_negative_log_density() -> None:
    model = DistortionModel.isotropic(4.0, kind='mixture', alpha=0.98, tail_scale=7.0)
    core = multivariate_normal(np.zeros(2), np.eye(2) * 16.0)
    tail = multivariate_normal(np.zeros(2), np.eye(2) * 16.0 * 49.0)
    r = np.array([[0.0, 0.0], [3.0, -2.0], [15.0, 4.0], [80.0, 0.0]])
    dens = 0.98 * core.pdf(r) + 0.02 * tail.pdf(r)
    expect = -2.0 * np.log(dens / dens[0])
    np.testing.assert_allclose(model.cost(r), expect, rtol=1e-9, atol=1e-12)
    # the tail caps the cost of gross outliers far below the Gaussian's
    assert model.cost(r)[3] < 0.1 * DistortionModel.isotropic(4.0).cost(r)[3]


def test_irls_precision_blends_core_and_tail() -> None:
    model = DistortionModel.isotropic(4.0, kind='mixture')
    w = model.irls_precision(np.array([[0.0, 0.0], [200.0, 0.0]]))
    np.testing.assert_allclose(w[0], np.eye(2) / 16.0, rtol=1e-3)
    np.testing.assert_allclose(w[1], np.eye(2) / (16.0 * 49.0), rtol=1e-6)
    g = DistortionModel.isotropic(4.0).irls_precision(np.zeros((3, 2)))
    np.testing.assert_array_equal(g, np.broadcast_to(np.eye(2) / 16.0, (3, 2, 2)))


def test_core_responsibility_is_the_posterior_of_the_core_component() -> None:
    cov = np.array([[9.0, 2.0], [2.0, 5.0]])
    model = DistortionModel(covariance=cov, kind='mixture', alpha=0.95, tail_scale=6.0)
    core = multivariate_normal(np.zeros(2), cov)
    tail = multivariate_normal(np.zeros(2), np.diag(np.diag(cov)) * 36.0)
    r = np.random.default_rng(3).normal(size=(200, 2)) * np.array([10.0, 25.0])
    r[0] = [1e4, -1e4]  # far in the tail: g underflows to 0 without overflow
    with np.errstate(invalid='ignore'):  # 0/0 for the far residual: both densities underflow
        expect = 0.95 * core.pdf(r) / (0.95 * core.pdf(r) + 0.05 * tail.pdf(r))
    np.testing.assert_allclose(model.core_responsibility(r), np.nan_to_num(expect), rtol=1e-9, atol=1e-300)
    np.testing.assert_array_equal(DistortionModel(covariance=cov).core_responsibility(r), np.ones(len(r)))


def test_threshold_matches_eq_33() -> None:
    assert uncertainty_threshold(0.01) == pytest.approx(np.log(0.01 ** -2))
    with pytest.raises(ValueError, match='tau'):
        uncertainty_threshold(1.5)


@pytest.mark.parametrize('kwargs, named', [
    ({'covariance': [[1.0, 2.0], [2.0, 1.0]]}, 'covariance'),
    ({'covariance': [[1.0, 0.0], [0.0, np.nan]]}, 'covariance'),
    ({'kind': 'cauchy'}, 'kind'),
    ({'alpha': 0.0}, 'alpha'),
    ({'tail_scale': 1.0}, 'tail_scale'),
])
def test_invalid_parameters_are_named(kwargs: dict, named: str) -> None:
    with pytest.raises(ParameterError, match=named):  # a setting, named
        DistortionModel(**kwargs)

"""compiled.affine_kernels.fit_affine against its reference estimation.shared_distortion.fit_affine_numpy (to
~1e-10: Gaussian elimination in the kernel, LAPACK in the reference), directly and through the ``fit_affine``
dispatcher; and against fields known exactly (affine and shift-only residuals with gross outliers)."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation import compiled
from wavy_triangulation.compiled import affine_kernels
from wavy_triangulation.estimation import shared_distortion
from wavy_triangulation.estimation.shared_distortion import (MIN_SHIFT_ANCHORS, AffineField, SharedDistortionParams,
                                                             fit_affine, fit_affine_numpy)

kernels = pytest.mark.skipif(not compiled.enabled(),
                             reason='compiled kernels off (extension not built or WAVY_TRIANGULATION_KERNELS=numpy)')
A = np.array([3.0, -2.0])                          # the shift (px)
B = np.array([[0.01, -0.005], [0.004, 0.02]])      # the affine part (px per px from the centre)


def _kernel(anchors: np.ndarray, residuals: np.ndarray, params: SharedDistortionParams,
            prior: np.ndarray | None = None) -> AffineField:
    """``affine_kernels.fit_affine`` called directly, with the arguments the dispatcher derives."""
    n = len(anchors)
    base = np.ones(n) if prior is None else np.ascontiguousarray(prior, dtype=np.float64)
    centre, coef, w, leverage, sigma = affine_kernels.fit_affine(
        np.ascontiguousarray(anchors, dtype=np.float64), np.ascontiguousarray(residuals, dtype=np.float64), base,
        bool(n >= params.min_anchors), shared_distortion._RIDGE_PX ** 2, int(params.iterations),
        float(params.tukey_c), MIN_SHIFT_ANCHORS)
    return AffineField(coef, centre, n, leverage, w, float(sigma))


def _assert_same_field(got: AffineField, ref: AffineField, label: str) -> None:
    """Every output of the fit within 1e-10 (relative to its scale: px for the shift, px/px for B)."""
    assert got.anchors == ref.anchors, label
    np.testing.assert_allclose(got.centre, ref.centre, rtol=1e-12, atol=0, err_msg=label)
    np.testing.assert_allclose(got.coef[0], ref.coef[0], rtol=0, atol=1e-10, err_msg=label)
    np.testing.assert_allclose(got.coef[1:], ref.coef[1:], rtol=0, atol=1e-12, err_msg=label)
    np.testing.assert_allclose(got.weights, ref.weights, rtol=0, atol=1e-10, err_msg=label)
    np.testing.assert_array_equal(got.weights == 0, ref.weights == 0, err_msg=label)
    np.testing.assert_allclose(got.leverage, ref.leverage, rtol=0, atol=1e-10, err_msg=label)
    np.testing.assert_allclose(got.sigma, ref.sigma, rtol=1e-10, atol=1e-12, err_msg=label)


def _cases():
    """(label, anchors, residuals, params, prior): a frame's anchors over a 640 x 480 view with an affine
    field, per-axis noise of 0.5-2 px and 0-15 % gross outliers; shift-only sizes (5-11 anchors); prior
    weights; few iterations or many; a tight and a loose cut-off; one so tight that the biweights collapse
    to the prior (the fallback); clustered, collinear and coincident anchors (the ridge)."""
    rng = np.random.default_rng(7)
    default = SharedDistortionParams()
    for n in (5, 8, 11, 12, 13, 40, 300):
        for outliers in (0.0, 0.15):
            anchors = np.c_[rng.uniform(0, 640, n), rng.uniform(0, 480, n)]
            res = A + (anchors - [320.0, 240.0]) @ B + rng.normal(0, rng.uniform(0.5, 2.0), (n, 2))
            bad = rng.random(n) < outliers
            res[bad] += rng.uniform(-60, 60, (bad.sum(), 2))
            yield f'n={n} outliers={outliers}', anchors, res, default, None
            yield f'n={n} outliers={outliers} prior', anchors, res, default, rng.integers(1, 30, n).astype(float)
    anchors = np.c_[rng.uniform(0, 640, 60), rng.uniform(0, 480, 60)]
    res = A + (anchors - [320.0, 240.0]) @ B + rng.normal(0, 1.0, (60, 2))
    res[:6] += 40.0
    for params in (SharedDistortionParams(iterations=1), SharedDistortionParams(iterations=12),
                   SharedDistortionParams(tukey_c=2.0), SharedDistortionParams(tukey_c=20.0),
                   SharedDistortionParams(tukey_c=1e-3), SharedDistortionParams(min_anchors=5),
                   SharedDistortionParams(min_anchors=100)):
        yield f'{params}', anchors, res, params, None
    yield 'clustered', rng.normal([100.0, 400.0], 2.0, (30, 2)), rng.normal(1.0, 0.5, (30, 2)), default, None
    line = np.c_[np.linspace(10, 630, 25), np.full(25, 240.0)]
    yield 'collinear', line, A + (line - 320.0) @ B + rng.normal(0, 0.3, (25, 2)), default, None
    yield 'coincident', np.full((20, 2), 123.0), rng.normal(2.0, 1.0, (20, 2)), default, None
    yield 'zero residuals', anchors, np.zeros_like(anchors), default, None


@kernels
def test_the_kernel_equals_the_reference() -> None:
    """``affine_kernels.fit_affine`` and the ``fit_affine`` dispatcher against ``fit_affine_numpy`` on every
    one of :func:`_cases`: centre, coefficients, biweights (zero at the same anchors), leverages and sigma."""
    collapsed = 0
    for label, anchors, res, params, prior in _cases():
        ref = fit_affine_numpy(anchors, res, params, prior)
        assert ref is not None
        collapsed += bool(params.tukey_c < 0.01 and np.array_equal(ref.weights, np.ones(len(anchors))))
        _assert_same_field(_kernel(anchors, res, params, prior), ref, 'kernel ' + label)
        _assert_same_field(fit_affine(anchors, res, params, prior), ref, 'dispatcher ' + label)
    assert collapsed == 1  # the biweight fallback was exercised


def test_too_few_anchors_give_no_field() -> None:
    """Fewer than ``MIN_SHIFT_ANCHORS`` anchors (0 included): None from the dispatcher and the reference."""
    rng = np.random.default_rng(8)
    for n in range(MIN_SHIFT_ANCHORS):
        anchors, res = rng.uniform(0, 480, (n, 2)), rng.normal(0, 1, (n, 2))
        assert fit_affine(anchors, res, SharedDistortionParams()) is None
        assert fit_affine_numpy(anchors, res, SharedDistortionParams()) is None


def _fitters() -> list:
    """The dispatcher, and the kernel where it runs."""
    return [fit_affine] + ([_kernel] if compiled.enabled() else [])


def test_an_exact_affine_field_is_recovered_through_gross_outliers() -> None:
    """Residuals exactly ``A + (x - centre) B`` at 56 anchors over the view plus 4 anchors 40-100 px off: the
    coefficients come back (to 1e-4 px and 1e-5 px/px: the weak ridge on B shrinks it by ~1e-3 of the
    anchors' spread, which the biweights then follow), the outliers get weight exactly 0, the others a
    positive one; the leverages add up to the 3 parameters less the ridge's share; sigma is ~0."""
    rng = np.random.default_rng(9)
    anchors = np.c_[rng.uniform(0, 640, 60), rng.uniform(0, 480, 60)]
    res = A + (anchors - anchors.mean(axis=0)) @ B
    res[:4] += [[50.0, -40.0], [-80.0, 10.0], [30.0, 90.0], [-60.0, -70.0]]
    for fit in _fitters():
        f = fit(anchors, res, SharedDistortionParams())
        np.testing.assert_allclose(f.centre, anchors.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(f.coef[0], A, rtol=0, atol=1e-4)
        np.testing.assert_allclose(f.coef[1:], B, rtol=0, atol=1e-5)
        np.testing.assert_array_equal(f.weights[:4], 0.0)
        assert (f.weights[4:] > 0).all() and f.weights.max() <= 1.0
        assert 2.99 < f.leverage.sum() < 3.0
        assert f.sigma < 1e-3


def test_an_exact_shift_is_recovered_through_a_gross_outlier() -> None:
    """Shift-only (8 anchors, fewer than ``min_anchors``): residuals exactly ``A`` at 7 anchors and one 50 px off
    give ``A`` (the ridge does not touch the shift) to 1e-12, zero B rows, weight 0 for the outlier and ~1 for
    the others, leverages adding up to 1 (the one parameter) and sigma 0."""
    rng = np.random.default_rng(10)
    anchors = np.c_[rng.uniform(0, 640, 8), rng.uniform(0, 480, 8)]
    res = np.tile(A, (8, 1))
    res[5] += [30.0, -40.0]
    for fit in _fitters():
        f = fit(anchors, res, SharedDistortionParams())
        np.testing.assert_allclose(f.coef[0], A, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(f.coef[1:], 0.0)
        assert f.weights[5] == 0.0
        np.testing.assert_allclose(np.delete(f.weights, 5), 1.0, rtol=0, atol=1e-9)
        np.testing.assert_allclose(f.leverage.sum(), 1.0, rtol=0, atol=1e-12)
        assert f.sigma < 1e-12

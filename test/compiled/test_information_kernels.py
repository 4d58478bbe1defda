"""compiled.information_kernels.shift_steps against its reference, the numpy path of
``TrackAccumulator._shift_steps`` (kernels turned off), to rounding; and, called directly, against
``np.linalg.solve`` of the same normal equations and against shifts that are exactly a move of the point."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation import compiled
from wavy_triangulation.compiled import information_kernels
from wavy_triangulation.estimation import DistortionModel
from wavy_triangulation.estimation.distortion_shape import DistortionShape
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points
from wavy_triangulation.estimation.track_accumulator import AccumulatorConfig, TrackAccumulator

kernels = pytest.mark.skipif(not compiled.enabled(),
                             reason='compiled kernels off (extension not built or WAVY_TRIANGULATION_KERNELS=numpy)')
CAMS = pool_rig()
GAUSS = [DistortionModel.isotropic(5.0)] * 2


def _shifted_accumulator(seed: int, one_view: int = 0) -> tuple[TrackAccumulator, np.ndarray]:
    """A Gaussian accumulator of 60 landmarks over 10 frames with per-frame shifts (about 20 % of the views
    unmeasured, 10 % of the shifts NaN); the first ``one_view`` landmarks have shifts in view 0 only.
    Returns it and the landmarks' rows."""
    rng = np.random.default_rng(seed)
    pts = random_points(np.random.default_rng(seed), CAMS, 60)
    tracks = make_tracks(np.random.default_rng(seed), CAMS, pts, 10, GAUSS)
    px = tracks.pixels.copy()
    px[:3, :, 1] = np.nan  # never triangulated: no step
    acc = TrackAccumulator(CAMS, GAUSS, AccumulatorConfig(correct_correlation=False))
    ids = np.arange(60)
    for f in range(10):
        shifts = rng.normal(0, 2, (60, 2, 2))
        shifts[rng.random((60, 2)) < 0.1] = np.nan
        measured = rng.random((60, 2)) > 0.2
        measured[3:3 + one_view, 1] = False
        acc.add_shifts(ids, shifts, measured)
        acc.update(ids, px[:, f])
    return acc, acc._rows_of(ids, create=False)


def _steps_both_ways(acc: TrackAccumulator, rows: np.ndarray, monkeypatch: pytest.MonkeyPatch
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``_shift_steps`` by the kernel, then by the numpy reference (``compiled.enabled`` patched to False)."""
    kernel = acc._shift_steps(rows)
    with monkeypatch.context() as m:
        m.setattr(compiled, 'enabled', lambda: False)
        reference = acc._shift_steps(rows)
    return kernel, reference


# the accumulator's mean shift of a view without measured frames is 0/0 (masked out afterwards)
@pytest.mark.filterwarnings('ignore:invalid value encountered in divide:RuntimeWarning')
@kernels
def test_the_kernel_equals_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    """``TrackAccumulator._shift_steps`` by its kernel against its numpy path, with the views' shape weights and
    a reference field and without: equal to 1e-12 m (the steps are ~1e-2 m), zero at the same landmarks
    (those never triangulated), non-zero for the others."""
    acc, rows = _shifted_accumulator(0)
    kernel, reference = _steps_both_ways(acc, rows, monkeypatch)
    assert (reference[:3] == 0).all() and (np.abs(reference[3:]).max(axis=1) > 0).all()
    np.testing.assert_allclose(kernel, reference, rtol=1e-9, atol=1e-12)
    rng = np.random.default_rng(1)
    acc.set_shift_reference(rng.normal(0, [[1.0, 1.0], [1e-3, 1e-3], [1e-3, 1e-3]], (2, 3, 2)))
    acc.set_models(GAUSS, DistortionShape(rng.uniform(0.5, 2.0, (2, 3, 4)), np.array([[640.0, 480.0]] * 2)))
    kernel, reference = _steps_both_ways(acc, rows, monkeypatch)
    assert (reference[:3] == 0).all() and (np.abs(reference[3:]).max(axis=1) > 0).all()
    np.testing.assert_allclose(kernel, reference, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(kernel == 0, reference == 0)


def _random_problem(seed: int, m: int = 300, views: int = 3) -> tuple[np.ndarray, ...]:
    """Direct kernel inputs: Jacobians (M, V, 2, 3) of pool-rig size (~1000 px/m), SPD precisions (V, 2, 2),
    weights (M, V) in [0.5, 2], every view seen, mean shifts (M, V, 2) of a few px."""
    rng = np.random.default_rng(seed)
    jac = rng.normal(0, 800.0, (m, views, 2, 3))
    root = rng.normal(0, 0.2, (views, 2, 2)) + 0.3 * np.eye(2)
    precision = np.einsum('vij,vkj->vik', root, root)
    weights = rng.uniform(0.5, 2.0, (m, views))
    return jac, precision, weights, np.ones((m, views), np.bool_), rng.normal(0, 3.0, (m, views, 2))


def _solve(jac, precision, weights, seen, mean) -> np.ndarray:
    """``G^-1 sum_v J_v^T W_v d_v`` by ``np.linalg.solve`` (float64), ``W_v = precision_v weights``."""
    w = np.where(seen, np.nan_to_num(weights), 0.0)[..., None, None] * precision[None]
    g = np.einsum('mvai,mvab,mvbj->mij', jac, w, jac)
    r = np.einsum('mvai,mvab,mvb->mi', jac, w, np.where(seen[..., None], mean, 0.0))
    return np.linalg.solve(g, r[..., None])[..., 0]


@kernels
def test_the_step_solves_the_normal_equations() -> None:
    """The kernel's step against ``np.linalg.solve`` of ``G s = sum_v J_v^T W_v d_v`` (to 1e-9 relative),
    over 3 views all seen and with one of the three unseen or of NaN weight (= weight 0)."""
    jac, precision, weights, seen, mean = _random_problem(2)
    np.testing.assert_allclose(information_kernels.shift_steps(jac, precision, weights, seen, mean),
                               _solve(jac, precision, weights, seen, mean), rtol=1e-9, atol=1e-12)
    rng = np.random.default_rng(3)
    drop = rng.integers(0, 3, len(seen))
    seen[np.arange(len(seen)), drop] = False
    np.testing.assert_allclose(information_kernels.shift_steps(jac, precision, weights, seen, mean),
                               _solve(jac, precision, weights, seen, mean), rtol=1e-9, atol=1e-12)
    nan_weight = weights.copy()
    nan_weight[np.arange(len(seen)), drop] = np.nan
    np.testing.assert_allclose(information_kernels.shift_steps(jac, precision, nan_weight, np.ones_like(seen), mean),
                               _solve(jac, precision, weights, seen, mean), rtol=1e-9, atol=1e-12)


@kernels
def test_shifts_that_are_a_move_of_the_point_give_that_move() -> None:
    """``d_v = J_v delta`` in every seen view (the pixels moved as the point would by ``delta``): the step is
    ``delta`` (to 1e-9 relative), whatever the weights; an unseen view's Jacobian, weight and shift (even NaN)
    change nothing (the same bits)."""
    jac, precision, weights, seen, _ = _random_problem(4)
    rng = np.random.default_rng(5)
    delta = rng.normal(0, 0.02, (len(jac), 3))
    mean = np.einsum('mvij,mj->mvi', jac, delta)
    np.testing.assert_allclose(information_kernels.shift_steps(jac, precision, weights, seen, mean), delta,
                               rtol=1e-9, atol=1e-12)
    seen[:, 2] = False
    got = information_kernels.shift_steps(jac, precision, weights, seen, mean)
    np.testing.assert_allclose(got, delta, rtol=1e-9, atol=1e-12)
    jac2, weights2, mean2 = jac.copy(), weights.copy(), mean.copy()
    jac2[:, 2], weights2[:, 2], mean2[:, 2] = np.nan, np.inf, np.nan
    np.testing.assert_array_equal(information_kernels.shift_steps(jac2, precision, weights2, seen, mean2), got)


@kernels
def test_a_landmark_without_information_or_with_a_non_finite_step_gets_zero() -> None:
    """No view seen (``G = 0``), every weight 0, or an infinite shift in a seen view: a zero step; N = 0: (0, 3)."""
    jac, precision, weights, seen, mean = _random_problem(6, m=4)
    seen[0] = False
    weights[1] = 0.0
    mean[2, 0, 0] = np.inf
    out = information_kernels.shift_steps(jac, precision, weights, seen, mean)
    np.testing.assert_array_equal(out[:3], 0.0)
    assert (out[3] != 0).all()
    empty = information_kernels.shift_steps(jac[:0], precision, weights[:0], seen[:0], mean[:0])
    assert empty.shape == (0, 3)


@kernels
def test_a_landmark_with_shifts_in_one_view_only_is_moved_by_every_view_s_information(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Shifts in view 0 only, the point seen by both: ``G`` is both views' information (the view without a
    shift has ``d = 0`` and still constrains the point; over the shifted view alone ``G`` would be singular, a
    2 x 3 ``J``, and the step rounding noise), so the step is ``np.linalg.solve(G, J_0^T W_0 d_0)``, the kernel's
    (``visible``) and the accumulator's reference path alike."""
    jac, precision, weights, seen, mean = _random_problem(7, m=50, views=2)
    visible = np.ones_like(seen)
    seen[:, 1] = False
    w = precision[None] * weights[..., None, None]  # (M, V, 2, 2)
    g = np.einsum('mvai,mvab,mvbj->mij', jac, w, jac)
    rhs = np.einsum('mai,mab,mb->mi', jac[:, 0], w[:, 0], mean[:, 0])
    expected = np.linalg.solve(g, rhs[..., None])[..., 0]
    got = information_kernels.shift_steps(jac, precision, weights, seen, mean, visible=visible)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    assert np.abs(got).max() > 0
    # the accumulator: landmarks measured in view 1 without a shift there get finite, agreeing steps
    with np.errstate(invalid='ignore'):
        acc, rows = _shifted_accumulator(3, one_view=20)
    kernel, reference = _steps_both_ways(acc, rows, monkeypatch)
    np.testing.assert_allclose(kernel, reference, rtol=1e-9, atol=1e-12)
    assert np.isfinite(kernel).all() and (np.abs(kernel[3:23]) < 1.0).all()

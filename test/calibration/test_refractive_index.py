"""§6.2 unknown refractive index for a single refraction (Case 1) on simulated boards."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.calibration.refractive_index import RefractiveIndexError, index_polynomial, solve_index_case1
from wavy_triangulation.errors import InputError

from .test_layers import AXIS, LENS, VIEW_POSE, housing_of, simulate_view, split


def _por(view, t_perp):
    pc = view.points @ view.rotation.T + t_perp
    c = view.rays @ AXIS
    radial = view.rays - c[:, None] * AXIS
    s = np.linalg.norm(radial, axis=1)
    return s, c, np.einsum('ij,ij->i', radial / s[:, None], pc), pc @ AXIS


def test_sixth_degree_polynomial_has_the_true_root():
    h = housing_of(1)
    view = simulate_view(h, *VIEW_POSE, seed=4)
    t_perp, _ = split(view.translation, AXIS)
    s, c, ux, uy = _por(view, t_perp)
    idx = [0, 10, 20]
    coef, _, _ = index_polynomial(s[idx], c[idx], ux[idx], uy[idx])
    assert coef.size == 7 and coef[6] != 0.0
    roots = np.roots(coef[::-1])
    assert np.min(np.abs(roots - h.distances[0])) < 1e-6


def test_exact_data_recovers_the_index():
    h = housing_of(1)
    view = simulate_view(h, *VIEW_POSE, seed=5)
    t_perp, alpha = split(view.translation, AXIS)
    sol = solve_index_case1(view.rays, view.points, axis=AXIS, rotation=view.rotation, t_perp=t_perp)
    assert abs(sol.initial[2] - 1.333) < 1e-6  # the closed-form triplet root alone
    assert abs(sol.index - 1.333) < 1e-9
    assert abs(sol.d0 - h.distances[0]) < 1e-9
    assert abs(sol.alpha - alpha) < 1e-9
    assert sol.rms_residual < 1e-10


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_noisy_pixels_give_the_index_within_a_few_percent(seed):
    from wavy_triangulation.geometry import FlatPortHousing
    h = FlatPortHousing.single_interface(d0=0.05, normal=AXIS)
    view = simulate_view(h, *VIEW_POSE, n=200, seed=seed)
    rng = np.random.default_rng(100 + seed)
    rays = LENS.pixel_to_ray(view.pixels + rng.normal(0.0, 0.3, view.pixels.shape))
    t_perp, alpha = split(view.translation, AXIS)
    sol = solve_index_case1(rays, view.points, axis=AXIS, rotation=view.rotation, t_perp=t_perp)
    assert abs(sol.index - 1.333) / 1.333 < 0.01  # measured: <= 0.05 % at 0.3 px
    assert abs(sol.alpha - alpha) < 0.02


def test_guards():
    h = housing_of(1)
    view = simulate_view(h, *VIEW_POSE, n=10)
    t_perp, _ = split(view.translation, AXIS)
    kw = dict(axis=AXIS, rotation=view.rotation, t_perp=t_perp)
    with pytest.raises(RefractiveIndexError, match='too few points'):
        solve_index_case1(view.rays[:3], view.points[:3], **kw)
    bad = view.points.copy()
    bad[0, 1] = np.nan
    with pytest.raises(RefractiveIndexError, match='NaN'):
        solve_index_case1(view.rays, bad, **kw)
    with pytest.raises(RefractiveIndexError, match='no physical root'):
        # the mirrored-board rotation candidate (R_A(pi) R, -t_perp) has no physical solution
        from scipy.spatial.transform import Rotation
        flip = Rotation.from_rotvec(np.pi * AXIS).as_matrix()
        solve_index_case1(view.rays, view.points, axis=AXIS, rotation=flip @ view.rotation, t_perp=-t_perp)
    assert issubclass(RefractiveIndexError, InputError)

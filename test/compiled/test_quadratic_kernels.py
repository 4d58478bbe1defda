"""compiled.quadratic_kernels against their references: ``mixture_stats`` against
``TrackAccumulator._mixture_stats_numpy`` and ``slot_terms`` against ``WorldTrackAccumulator._slot_terms_numpy``
(to rounding), directly and through the dispatchers ``_mixture_stats`` / ``_slot_terms``; and both, called
directly, against the forms written out frame by frame from their definitions."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wavy_triangulation import compiled
from wavy_triangulation.compiled import quadratic_kernels
from wavy_triangulation.estimation import DistortionModel
from wavy_triangulation.estimation.distortion_shape import DistortionShape
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points
from wavy_triangulation.estimation.track_accumulator import AccumulatorConfig, TrackAccumulator
from wavy_triangulation.estimation.world_accumulator import WorldTrackAccumulator
from wavy_triangulation.geometry.rotations import rotation_from_rpy

kernels = pytest.mark.skipif(not compiled.enabled(),
                             reason='compiled kernels off (extension not built or WAVY_TRIANGULATION_KERNELS=numpy)')
CAMS = pool_rig()
GAUSS = DistortionModel.isotropic(5.0)
MIXTURE = DistortionModel.isotropic(5.0, kind='mixture')
CONFIG = AccumulatorConfig(correct_correlation=False, window=8)
SIZES = np.array([[640.0, 480.0]] * 2)
N = 50


def _assert_close(got: np.ndarray, want: np.ndarray, label: str) -> None:
    """Equal to 1e-12 of the largest magnitude (sums of up to a window of products, in another order)."""
    assert got.shape == want.shape, label
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(np.abs(want).max(), 1.0), err_msg=label)


# --- mixture_stats ------------------------------------------------------------------------------------

def _mixture_accumulator(models: list) -> tuple[TrackAccumulator, np.ndarray]:
    """An accumulator of ``models`` after 12 frames of 50 landmarks with 10 % outliers and 5 % NaN pixels."""
    rng = np.random.default_rng(0)
    pts = random_points(np.random.default_rng(0), CAMS, N)
    px = make_tracks(np.random.default_rng(0), CAMS, pts, 12, [GAUSS] * 2, outlier_fraction=0.1).pixels.copy()
    px[rng.random(px.shape[:3]) < 0.05] = np.nan
    acc = TrackAccumulator(CAMS, models, CONFIG)
    for f in range(12):
        acc.update(np.arange(N), px[:, f])
    return acc, acc._rows_of(np.arange(N), create=False)


@kernels
@pytest.mark.parametrize('models', [[MIXTURE, MIXTURE], [MIXTURE, GAUSS]], ids=['mixture', 'mixture+gaussian'])
def test_mixture_stats_kernel_equals_the_reference(models: list) -> None:
    """``quadratic_kernels.mixture_stats`` (with the dispatcher's arguments) and ``_mixture_stats`` against
    ``_mixture_stats_numpy`` on the window's frames (NaN pixels among them) and on one frame, without and
    with shape weights: ``A``, ``b``, ``c`` to rounding, ``n`` exactly."""
    acc, rows = _mixture_accumulator(models)
    ring = acc._state.ring[rows]
    weights = np.random.default_rng(1).uniform(0.5, 2.0, (N, 2))
    for pixels in (ring, ring[:, :1]):
        for w in (None, weights):
            ref = acc._mixture_stats_numpy(rows, pixels, w)
            assert 0 < np.count_nonzero(ref.n) and ref.n.max() <= pixels.shape[1]
            direct = quadratic_kernels.mixture_stats(
                np.ascontiguousarray(pixels), acc._predicted_flat(rows), np.ones((N, 2)) if w is None else w,
                acc._precision, acc._tail, acc._gap, acc._log_odds, acc._mixture_views)
            via = acc._mixture_stats(rows, pixels, w)
            for label, (a, b, c, n) in (('kernel', direct), ('dispatcher', (via.A, via.b, via.c, via.n))):
                for name, got, want in (('A', a, ref.A), ('b', b, ref.b), ('c', c, ref.c)):
                    _assert_close(got, want, f'{label} {name} F={pixels.shape[1]} weights={w is not None}')
                np.testing.assert_array_equal(n, ref.n)


def _mixture_brute(pixels, flat, weights, core, tail, gap, log_odds, mixture):
    """The form by its definition, one frame at a time: ``g`` the logistic core responsibility of
    ``r = sqrt(w) (flat - x)``, ``W = (g C + (1 - g) P) w``, ``A = sum W``, ``b = sum W x``, ``c = sum x^T W x``."""
    m_count, f_count, v_count, _ = pixels.shape
    a, b = np.zeros((m_count, v_count, 2, 2)), np.zeros((m_count, v_count, 2))
    c, n = np.zeros((m_count, v_count)), np.zeros((m_count, v_count))
    for m in range(m_count):
        for v in range(v_count):
            for f in range(f_count):
                x = pixels[m, f, v]
                if not np.isfinite(x).all():
                    continue
                g = 1.0
                if mixture[v]:
                    r = np.sqrt(weights[m, v]) * (flat[m, v] - x)
                    g = 1.0 / (1.0 + np.exp(min(0.5 * r @ gap[v] @ r + log_odds[v], 700.0)))
                w = (g * core[v] + (1.0 - g) * tail[v]) * weights[m, v]
                a[m, v] += w
                b[m, v] += w @ x
                c[m, v] += x @ w @ x
                n[m, v] += 1
    return a, b, c, n


@kernels
def test_mixture_stats_is_the_form_of_its_definition() -> None:
    """The kernel on 6 landmarks x 5 frames x 2 views (one a mixture view, one not), pixels near and far from
    the flat pixel (core and tail responsibilities) and NaN (in one coordinate or both: missing), against
    :func:`_mixture_brute` (to 1e-12 of the magnitude); a far pixel's frame weighs as the tail, a Gaussian
    view's as the core."""
    rng = np.random.default_rng(2)
    flat = rng.uniform(100, 500, (6, 2, 2))
    pixels = flat[:, None] + rng.normal(0, 4.0, (6, 5, 2, 2))
    pixels[:, 0] += 300.0                                # a gross outlier frame in every landmark
    pixels[rng.random((6, 5, 2)) < 0.15] = np.nan
    pixels[1, 2, 0, 1] = pixels[2, 3, 1, 0] = np.nan   # one coordinate only: missing too
    weights = rng.uniform(0.5, 2.0, (6, 2))
    core, tail = np.stack([MIXTURE.precision] * 2), np.stack([MIXTURE.tail_precision] * 2)
    gap_, odds = MIXTURE.responsibility_terms()
    gap, log_odds, mixture = np.stack([gap_] * 2), np.array([odds, odds]), np.array([True, False])
    got = quadratic_kernels.mixture_stats(pixels, flat, weights, core, tail, gap, log_odds, mixture)
    for name, g, want in zip('Abcn', got, _mixture_brute(pixels, flat, weights, core, tail, gap, log_odds, mixture)):
        _assert_close(g, want, name)
    only_outlier = pixels.copy()
    only_outlier[:, 1:] = np.nan
    only_outlier[:, 0] = flat + 300.0
    a = quadratic_kernels.mixture_stats(only_outlier, flat, weights, core, tail, gap, log_odds, mixture)[0]
    np.testing.assert_allclose(a[:, 0], tail[0] * weights[:, 0, None, None], rtol=1e-9)   # the tail's
    np.testing.assert_allclose(a[:, 1], core[1] * weights[:, 1, None, None], rtol=1e-12)  # a Gaussian view: the core's
    assert not np.allclose(core[0], tail[0])


# --- slot_terms ---------------------------------------------------------------------------------------

def _buoy(t: float) -> list:
    """The rig's cameras at time t on a moored buoy (heave 3 cm, roll 4 deg, pitch 3 deg)."""
    rot = rotation_from_rpy(np.radians([4.0 * np.sin(2.07 * t), 3.0 * np.sin(1.70 * t), 0.0]))
    shift = np.array([0.0, 0.0, 0.03 * np.sin(2.83 * t)])
    return [dataclasses.replace(c, R_rig_cam=rot @ c.R_rig_cam, t_rig_cam=shift + rot @ c.t_rig_cam) for c in CAMS]


SLOT_COLUMNS = ('slot_HP', 'slot_bP', 'slot_HT', 'slot_bT')


@kernels
def test_slot_terms_kernel_equals_the_reference() -> None:
    """``WorldTrackAccumulator._slot_terms`` (its kernel) against ``_slot_terms_numpy`` on every (landmark,
    window slot) pair of a moving rig's accumulator after 12 frames (10 % of the views missing), without and
    with a distortion shape: each writes every requested pair (the columns are NaN before), the same to
    rounding, nothing else."""
    rng = np.random.default_rng(3)
    pts = random_points(np.random.default_rng(3), CAMS, N)
    world = WorldTrackAccumulator(CAMS, [MIXTURE] * 2, CONFIG)
    for f in range(12):
        cams = _buoy(f / 30.0)
        px = np.stack([c.project(pts).pixels for c in cams], axis=1) + rng.normal(0.0, 5.0, (N, 2, 2))
        px[rng.random((N, 2)) < 0.1] = np.nan
        world.set_cameras(cams)
        world.update(np.arange(N), px, starts=pts + rng.normal(0, 0.05, pts.shape) if f == 0 else None)
    st = world._state
    rows, slots = (a.ravel() for a in np.meshgrid(world._rows_of(np.arange(N), create=False),
                                                  np.arange(CONFIG.window), indexing='ij'))
    rows, slots = rows[:-7], slots[:-7]  # not every pair: the rest must stay untouched
    for shape in (None, DistortionShape(rng.uniform(0.5, 2.0, (2, 3, 4)), SIZES)):
        world._shape = shape
        results = []
        for run in (world._slot_terms, world._slot_terms_numpy):
            for name in SLOT_COLUMNS:
                getattr(st, name)[:] = np.nan
            run(rows, slots)
            results.append([getattr(st, name).copy() for name in SLOT_COLUMNS])
        for name, got, want in zip(SLOT_COLUMNS, *results):
            written = np.isfinite(want).all(axis=tuple(range(2, want.ndim)))
            assert written[rows, slots].all() and written.sum() == len(rows), name
            np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=name)
            _assert_close(np.nan_to_num(got), np.nan_to_num(want), f'{name} shape={shape is not None}')
            assert np.abs(want[rows, slots]).max() > 0


@kernels
def test_slot_terms_are_the_weighted_normal_equations() -> None:
    """The kernel on a small window against ``H = J'^T W J'``, ``b = J'^T W z'`` per pair and view written with
    ``@`` (``z = x - f + J x0``; ``J' = J / root``, ``z' = z / root``), for the core and the tail precision;
    zero for a view not visible or with a NaN pixel; a non-finite ``x0`` coordinate counts as 0."""
    rng = np.random.default_rng(4)
    r_count, k_count, v_count = 3, 4, 2
    ring = rng.uniform(50, 600, (r_count, k_count, v_count, 2))
    ring[0, 1, 0, 1] = np.nan
    visible = rng.random((r_count, k_count, v_count)) > 0.2
    jac = rng.normal(0, 800.0, (r_count, k_count, v_count, 2, 3))
    flat = rng.uniform(50, 600, (r_count, k_count, v_count, 2))
    x = rng.normal([0.0, 0.0, 1.5], 0.3, (r_count, k_count, 3))
    x[2, 3] = np.nan
    x[1, 2, 0] = x[0, 3, 2] = np.nan
    rows, slots = np.repeat(np.arange(r_count), k_count), np.tile(np.arange(k_count), r_count)
    root = rng.uniform(0.7, 1.4, (len(rows), v_count))
    core = np.stack([MIXTURE.precision, 2.0 * MIXTURE.precision])
    tail = np.stack([MIXTURE.tail_precision, 3.0 * MIXTURE.tail_precision])
    out = [np.full((r_count, k_count, v_count, 3, 3), np.nan), np.full((r_count, k_count, v_count, 3), np.nan),
           np.full((r_count, k_count, v_count, 3, 3), np.nan), np.full((r_count, k_count, v_count, 3), np.nan)]
    quadratic_kernels.slot_terms(rows, slots, ring, visible, jac, flat, x, root, core, tail, *out)
    for k, (r, s) in enumerate(zip(rows, slots)):
        for v in range(v_count):
            use = visible[r, s, v] and np.isfinite(ring[r, s, v]).all()
            j = jac[r, s, v] / root[k, v] if use else np.zeros((2, 3))
            z = (ring[r, s, v] - flat[r, s, v] + jac[r, s, v] @ np.nan_to_num(x[r, s])) / root[k, v] if use \
                else np.zeros(2)
            for (h_out, b_out), w in (((out[0], out[1]), core[v]), ((out[2], out[3]), tail[v])):
                _assert_close(h_out[r, s, v], j.T @ w @ j, f'H {r} {s} {v}')
                _assert_close(b_out[r, s, v], j.T @ w @ z, f'b {r} {s} {v}')
    assert not visible.all() and (out[0][~visible] == 0).all()

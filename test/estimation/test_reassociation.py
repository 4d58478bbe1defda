"""Re-association of new tracks with known landmarks, against synthetic truth: landmarks projected
through the pool rig's refractive cameras (config/pool_rig.yaml), new pixels = flat + Gaussian
distortion of known Sigma (Alterman et al. 2017 eq. 13). The gate's acceptance rate is the
chi-square quantile it is set to; a look-alike neighbour is ambiguous; a different look is refused;
the assignment is one-to-one."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from wavy_triangulation.estimation.reassociation import ReassociationParams, innovation_d2, reassociate
from wavy_triangulation.geometry import LensModel
from wavy_triangulation.settings.settings import load_settings

REPO = Path(__file__).resolve().parents[2]
LENS = LensModel.pinhole(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)
RIG = load_settings(REPO / 'config' / 'pool_rig.yaml').rig
CAMS = list(RIG.build_cameras({'left': LENS, 'right': LENS}, surface_height=0.15).values())
SIGMA = np.array([[[25.0, 6.0], [6.0, 16.0]], [[16.0, -4.0], [-4.0, 30.0]]])  # (V, 2, 2) px^2, anisotropic
PATCH = 11


def _project(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat pixels (P, V, 2) and Jacobians (P, V, 2, 3) of rig points (P, 3)."""
    res = [cam.project(points, jacobian=True) for cam in CAMS]
    assert all(r.in_image.all() for r in res)
    return np.stack([r.pixels for r in res], axis=1), np.stack([r.jacobian for r in res], axis=1)


def _grid_points(rows: int = 4, cols: int = 5) -> np.ndarray:
    """Points 1.3-1.9 m up seen by both cameras, far apart in the images (> 80 px: one candidate each)."""
    x, y = np.meshgrid(np.linspace(-0.6, 0.6, cols), np.linspace(-0.4, 0.4, rows))
    z = 1.3 + 0.6 * (np.arange(rows * cols) % 3) / 2
    return np.stack([x.ravel() * z / 1.6, y.ravel() * z / 1.6, z], axis=1)


def _textures(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random smooth-ish patches (n, V, s, s): each landmark its own look, the same in every view."""
    base = rng.uniform(0, 255, (n, PATCH + 2, PATCH + 2)).astype(np.float32)
    smooth = (base[:, :-2, :-2] + base[:, 1:-1, 1:-1] + base[:, 2:, 2:]) / 3
    return np.repeat(smooth[:, None], len(CAMS), axis=1)


def _information(jac: np.ndarray) -> np.ndarray:
    """Fisher information (P, 3, 3) of one frame: sum_v J_v^T Sigma_v^-1 J_v."""
    return np.einsum('pvji,vjk,pvkl->pil', jac, np.linalg.inv(SIGMA), jac)


def _scene(rng: np.random.Generator, frames: int, rounds: int | None = None) -> dict:
    """Landmarks with estimates A_hat ~ N(A, C), C the CRLB of ``frames`` frames (0: exact estimates);
    ``rounds``: that many independent draws, every array with a leading (rounds,) axis (one projection)."""
    truth = _grid_points()
    flat_true, jac_true = _project(truth)
    r = 1 if rounds is None else rounds
    if frames:
        cov = np.linalg.inv(_information(jac_true)) / frames
        err = np.einsum('pij,rpj->rpi', np.linalg.cholesky(cov), rng.standard_normal((r,) + truth.shape))
    else:
        cov, err = np.zeros((len(truth), 3, 3)), np.zeros((r,) + truth.shape)
    flat_hat, jac_hat = _project((truth + err).reshape(-1, 3))
    flat_hat, jac_hat = flat_hat.reshape((r, len(truth)) + flat_hat.shape[1:]), jac_hat.reshape(
        (r, len(truth)) + jac_hat.shape[1:])
    innovation = SIGMA + np.einsum('rpvij,pjk,rpvlk->rpvil', jac_hat, cov, jac_hat)
    out = dict(truth=np.broadcast_to(truth, (r,) + truth.shape), flat_true=np.broadcast_to(flat_true, flat_hat.shape),
               flat=flat_hat, cov=innovation, templates=_textures(rng, r * len(truth)).reshape(
                   (r, len(truth)) + (len(CAMS), PATCH, PATCH)))
    return out if rounds is not None else {k: v[0] for k, v in out.items()}


def _distort(rng: np.random.Generator, flat: np.ndarray) -> np.ndarray:
    """flat (P, V, 2) + d_v, d_v ~ N(0, Sigma_v)."""
    chol = np.linalg.cholesky(SIGMA)
    return flat + np.einsum('vij,pvj->pvi', chol, rng.standard_normal(flat.shape))


def _look(rng: np.random.Generator, templates: np.ndarray, noise: float = 3.0) -> np.ndarray:
    return templates + rng.normal(0, noise, templates.shape).astype(np.float32)


def test_innovation_d2_is_the_mahalanobis_distance() -> None:
    rng = np.random.default_rng(0)
    sc = _scene(rng, 5)
    pixels = _distort(rng, sc['flat_true'][:6])
    d2 = innovation_d2(pixels, sc['flat'], sc['cov'])
    for b in range(6):
        for li in range(len(sc['flat'])):
            want = sum(np.linalg.solve(sc['cov'][li, v], pixels[b, v] - sc['flat'][li, v])
                       @ (pixels[b, v] - sc['flat'][li, v]) for v in range(len(CAMS)))
            assert d2[b, li] == pytest.approx(want, rel=1e-9)
    pixels[0, 1] = np.nan
    assert np.isinf(d2[0]).sum() == 0 and np.isinf(innovation_d2(pixels, sc['flat'], sc['cov'])[0]).all()


@pytest.mark.parametrize(('gate', 'frames'), [(0.9, 0), (0.99, 0), (0.9, 3), (0.97, 20)])
def test_the_true_landmark_is_chosen_at_the_gates_rate(gate: float, frames: int) -> None:
    # d_v ~ N(0, Sigma_v) and A_hat ~ N(A, C): r_v = x_v - x_flat_v(A_hat) has covariance Sigma_v + J_v C J_v^T
    # (to first order), so d2 ~ chi2(2V) and the gate at quantile q passes a fraction q. (The views share
    # the estimate's error, which the per-view sum neglects; with C from >= 3 frames that moves the
    # rate by well under the tolerance.) Every other landmark is > 80 px away: never a candidate.
    rng = np.random.default_rng(int(gate * 1000) + frames)
    params = ReassociationParams(gate=gate)
    chosen = wrong = trials = 0
    many = _scene(rng, frames, rounds=250)
    for r in range(250):
        sc = {k: v[r] for k, v in many.items()}
        pixels = _distort(rng, sc['flat_true'])
        bi, li = reassociate(pixels, _look(rng, sc['templates']), sc['flat'], sc['cov'], sc['templates'], params)
        chosen += int((bi == li).sum())
        wrong += int((bi != li).sum())
        trials += len(pixels)
    rate = chosen / trials
    tolerance = 4 * np.sqrt(gate * (1 - gate) / trials) + 0.004
    assert wrong == 0
    assert abs(rate - gate) < tolerance, (rate, gate, tolerance, trials)


def test_without_the_estimates_spread_the_gate_refuses_too_often() -> None:
    # the landmark's own uncertainty J C J^T matters: one-frame estimates tested against Sigma alone
    # are refused far more often than the gate's 10 %
    rng = np.random.default_rng(5)
    params = ReassociationParams(gate=0.9)
    refused_with = refused_without = trials = 0
    many = _scene(rng, 1, rounds=150)
    for r in range(150):
        sc = {k: v[r] for k, v in many.items()}
        pixels = _distort(rng, sc['flat_true'])
        look = _look(rng, sc['templates'])
        with_c, _ = reassociate(pixels, look, sc['flat'], sc['cov'], sc['templates'], params)
        only_sigma = np.broadcast_to(SIGMA, sc['cov'].shape)
        without_c, _ = reassociate(pixels, look, sc['flat'], only_sigma, sc['templates'], params)
        refused_with += len(pixels) - len(with_c)
        refused_without += len(pixels) - len(without_c)
        trials += len(pixels)
    assert abs(refused_with / trials - 0.1) < 0.03 and refused_without / trials > 0.2, (
        refused_with / trials, refused_without / trials)


def _neighbour(point: np.ndarray, shift_px: float) -> np.ndarray:
    """A point beside ``point`` whose flat pixels are ``shift_px`` away (along image x) in the left view."""
    _, jac = _project(point[None])
    step = np.linalg.lstsq(jac[0, 0], np.array([shift_px, 0.0]), rcond=None)[0]
    return point + step


def test_a_look_alike_neighbour_two_pixels_away_is_ambiguous() -> None:
    rng = np.random.default_rng(7)
    truth = _grid_points(1, 1)
    pair = np.concatenate([truth, [_neighbour(truth[0], 2.0)]])
    flat, _ = _project(pair)
    apart = np.linalg.norm(flat[1] - flat[0], axis=-1)  # (V,)
    assert 1.5 < apart.min() and apart.max() < 3
    cov = np.broadcast_to(SIGMA, (2,) + SIGMA.shape)
    tpl = np.repeat(_textures(rng, 1), 2, axis=0)  # the same appearance: one texture, two points on it
    exact = reassociate(flat[:1], tpl[:1], flat, cov, tpl)
    assert not len(exact[0])  # exactly at one of them, and still too close to tell
    # with the distortion, it stays left alone nearly always (the cost difference exceeds the margin
    # only for a distortion of > 2 sigma along the line between them)
    left_alone = 0
    for _ in range(400):
        bi, _ = reassociate(_distort(rng, flat[:1]), _look(rng, tpl[:1]), flat, cov, tpl)
        left_alone += not len(bi)
    assert left_alone / 400 > 0.93, left_alone / 400
    # alone, the same landmark is taken at once
    bi, li = reassociate(flat[:1], tpl[:1], flat[:1], cov[:1], tpl[:1])
    assert list(bi) == [0] and list(li) == [0]
    # a neighbour of a different look is no rival: appearance decides
    other = np.concatenate([tpl[:1], _textures(rng, 1)])
    bi, li = reassociate(flat[:1], tpl[:1], flat, cov, other)
    assert list(bi) == [0] and list(li) == [0]


def test_a_different_appearance_is_refused() -> None:
    rng = np.random.default_rng(8)
    sc = _scene(rng, 0)
    pixels = sc['flat_true']  # at the prediction: the gate alone would take every one
    params = ReassociationParams()
    bi, _ = reassociate(pixels, _look(rng, sc['templates']), sc['flat'], sc['cov'], sc['templates'], params)
    assert len(bi) == len(pixels)
    unrelated = _textures(rng, len(pixels))
    bi, _ = reassociate(pixels, unrelated, sc['flat'], sc['cov'], sc['templates'], params)
    assert not len(bi)
    # one view's look is wrong: refused too (min_ncc in every view)
    half = sc['templates'].copy()
    half[:, 1] = unrelated[:, 1]
    bi, _ = reassociate(pixels, half, sc['flat'], sc['cov'], sc['templates'], params)
    assert not len(bi)
    # a blend of known NCC either side of min_ncc: zero-mean unit patches a, b (uncorrelated), c = k a + b
    a = sc['templates'] - sc['templates'].mean(axis=(-1, -2), keepdims=True)
    b = unrelated - unrelated.mean(axis=(-1, -2), keepdims=True)
    b = b - (a * b).sum(axis=(-1, -2), keepdims=True) / (a * a).sum(axis=(-1, -2), keepdims=True) * a
    b = b * np.sqrt((a * a).sum(axis=(-1, -2), keepdims=True) / (b * b).sum(axis=(-1, -2), keepdims=True))
    for target, taken in ((params.min_ncc - 0.05, False), (params.min_ncc + 0.05, True)):
        k = target / np.sqrt(1 - target ** 2)  # ncc(k a + b, a) = k / sqrt(k^2 + 1)
        bi, _ = reassociate(pixels, (k * a + b).astype(np.float32), sc['flat'], sc['cov'], sc['templates'], params)
        assert len(bi) == (len(pixels) if taken else 0), target


def test_the_assignment_is_one_to_one() -> None:
    rng = np.random.default_rng(9)
    sc = _scene(rng, 0)
    # two births on each landmark's point, one nearer its prediction than the other
    near = sc['flat_true'] + 1.0
    far = sc['flat_true'] + 4.0
    pixels = np.concatenate([far, near])
    looks = np.concatenate([_look(rng, sc['templates']), _look(rng, sc['templates'])])
    bi, li = reassociate(pixels, looks, sc['flat'], sc['cov'], sc['templates'])
    n = len(sc['flat'])
    assert len(np.unique(bi)) == len(bi) and len(np.unique(li)) == len(li)
    assert sorted(li.tolist()) == list(range(n))
    np.testing.assert_array_equal(bi[np.argsort(li)], np.arange(n) + n)  # each to the nearer birth
    # many births against many landmarks at random: never a birth or a landmark twice
    many = _scene(rng, 3, rounds=20)
    for r in range(20):
        sc = {k: v[r] for k, v in many.items()}
        k = rng.integers(0, len(sc['flat']), 40)
        pixels = _distort(rng, sc['flat_true'][k])
        bi, li = reassociate(pixels, _look(rng, sc['templates'][k]), sc['flat'], sc['cov'], sc['templates'])
        assert len(np.unique(bi)) == len(bi) and len(np.unique(li)) == len(li)
        assert (k[bi] == li).all()


def test_nothing_to_match_gives_empty_pairs() -> None:
    sc = _scene(np.random.default_rng(10), 0)
    for pixels, flat in ((sc['flat'][:0], sc['flat']), (sc['flat'], sc['flat'][:0])):
        bi, li = reassociate(pixels, sc['templates'][:len(pixels)], flat, sc['cov'][:len(flat)],
                             sc['templates'][:len(flat)])
        assert bi.dtype == li.dtype == np.int64 and not len(bi) and not len(li)


@pytest.mark.parametrize(('kwargs', 'field'), [({'gate': 1.0}, 'gate'), ({'gate': 0.0}, 'gate'),
                                               ({'min_ncc': 1.5}, 'min_ncc'), ({'margin': -1.0}, 'margin'),
                                               ({'ncc_weight': float('nan')}, 'ncc_weight')])
def test_params_are_validated(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f'ReassociationParams.{field}'):
        ReassociationParams(**kwargs)


def test_the_gate_is_the_chi_square_quantile_of_two_dof_per_view() -> None:
    # a pixel offset chosen to put d2 just inside / just outside chi2_4(gate), the other view exact
    sc = _scene(np.random.default_rng(11), 0)
    q = chi2.ppf(ReassociationParams().gate, 2 * len(CAMS))
    tpl = sc['templates'][:1]
    for scale, taken in ((0.999, True), (1.001, False)):
        r = np.linalg.cholesky(sc['cov'][0, 0]) @ np.array([np.sqrt(q * scale), 0.0])
        pixels = sc['flat'][:1].copy()
        pixels[0, 0] += r
        bi, _ = reassociate(pixels, tpl, sc['flat'][:1], sc['cov'][:1], tpl)
        assert len(bi) == int(taken), scale

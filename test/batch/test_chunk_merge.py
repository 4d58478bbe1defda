"""``batch.chunk_merge``: a bag's chunks in order, the landmarks a chunk finds again at its boundary continued
under the previous chunk's ids, their estimates joined to their predecessors' after carrying them over the
measured gap of the two tracks; every other landmark under a new id with the chunk's own estimate.

Truth by construction:
- ``match_tracks``: pixel arrays whose true correspondence is known.
- ``agree``: estimate pairs whose chi-square distance ``r^T (C_a + C_b + S)^-1 r`` is set exactly
  (``r = sqrt(d2) L u``, ``L L^T = C_a + C_b + S``, ``|u| = 1``).
- ``track_gaps``: overlap frames of known step operators and pixel gaps; the mean, the count, the sample
  covariance and the pooled lag-1 autocorrelation of the frames' steps computed by plain loops here.
- ``fuse``: independent Gaussian frame measurements ``y_t ~ N(p, H_t^-1)`` of a point: chunk a's estimate from
  its frames, chunk b's from the overlap's and later frames moved by a constant ``delta`` (it followed another
  point); the join must be the estimate from every frame once, ``(sum H)^-1 sum H y``, its covariance
  ``(sum H)^-1`` (plus the sandwich of ``S`` by b's later frames' information).
- ``continuation``: overlap frames whose steps and gaps are powers of two with ``sum_v K_v g_v = delta``
  exactly in every frame (so ``S = 0`` exactly), estimates set at chosen chi-square distances.
- ``merged_frames``: chunk folders written as ``chunk_task`` writes them, ids, estimates, gaps and masks
  chosen so the bag's ids and rows are known before the merge reads them (the continued rows by the module
  docstring's join with ``S = 0``, written out here).
"""
from __future__ import annotations

import pickle
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.batch.chunk_merge import (AGREE_P, MATCH_PX, MIN_GAP_FRAMES, Continuation, IdMap, MergeStats,
                                                  agree, continuation, fuse, match_tracks, merged_frames, track_gaps)
from wavy_triangulation.batch.chunk_task import FRAMES_FILE, HANDOVER_FILE, Handover, OverlapFrame
from wavy_triangulation.estimation.track_accumulator import BATCH_COLUMNS, TrackBatch
from wavy_triangulation.estimation.track_estimate import EstimateStatus
from wavy_triangulation.pipeline import FrameEstimates

CHI2_3_999 = 16.26623619623813  # chi-square quantile, 3 degrees of freedom, 0.999 (scipy.stats.chi2.ppf)
OK, NOT_CONVERGED = int(EstimateStatus.OK), int(EstimateStatus.NOT_CONVERGED)
UNIT = 2.0 ** -8  # m: the exact gaps' deltas are small integers of this
PATTERN = np.zeros((2, 3, 2))  # view 0's pixel moves x and y, view 1's x moves z
PATTERN[0, 0, 0] = PATTERN[0, 1, 1] = PATTERN[1, 2, 0] = 1.0
NAN_STEPS = np.full((2, 3, 2), np.nan, np.float32)


# ---------------------------------------------------------------- helpers

def grid_pixels(rng: np.random.Generator, n: int, views: int = 2) -> np.ndarray:
    """(n, views, 2) pixels at least ~14 px apart in every view (a jittered grid), multiples of 1/64 px."""
    cells = np.array([(x, y) for x in range(20, 640, 20) for y in range(20, 480, 20)], np.float64)
    out = np.empty((n, views, 2))
    for v in range(views):
        out[:, v] = cells[rng.choice(len(cells), n, replace=False)] + rng.uniform(-3, 3, (n, 2))
    return np.round(out * 64) / 64


def direction(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def spd_cov(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    """(n, 3, 3) random covariances (standard deviations 5 cm * sqrt(scale) at most)."""
    m = rng.normal(size=(n, 3, 3))
    return scale * np.linalg.inv(2000.0 * (m @ m.transpose(0, 2, 1) + 0.2 * np.eye(3)))


def at_distance(point: np.ndarray, cov_sum: np.ndarray, d2: float, rng: np.random.Generator) -> np.ndarray:
    """``point + sqrt(d2) L u`` (``L L^T = cov_sum``, ``|u| = 1``): at ``d2`` from ``point`` by ``cov_sum``."""
    u = rng.normal(size=3)
    return point + np.sqrt(d2) * np.linalg.cholesky(cov_sum) @ (u / np.linalg.norm(u))


def make_batch(ids: list[int], points: np.ndarray, cov: np.ndarray, rng: np.random.Generator, *,
               n_frames: list[int] | None = None, status: list[int] | None = None) -> TrackBatch:
    """A TrackBatch with an asymmetric random box about each point."""
    m = len(ids)
    points, cov = np.asarray(points, np.float64).reshape(m, 3), np.asarray(cov, np.float64).reshape(m, 3, 3)
    halves = rng.uniform(0.01, 0.2, (m, 2, 3))
    return TrackBatch(ids=np.array(ids, np.int64), points=points, box_min=points - halves[:, 0],
                      box_max=points + halves[:, 1], covariance=cov,
                      n_frames=np.array(n_frames if n_frames is not None else rng.integers(1, 30, m), np.int64),
                      status=np.array(status if status is not None else [OK] * m, np.int64))


def frame(stamp: int, batch: TrackBatch, track_ids: list[int], pixels: np.ndarray,
          published: list[bool] | None = None) -> FrameEstimates:
    return FrameEstimates(stamp, batch, published=None if published is None else np.array(published, bool),
                          track_ids=np.array(track_ids, np.int64),
                          track_pixels=np.asarray(pixels, np.float64).reshape(len(track_ids), 2, 2))


def exact_gap(delta: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
    """Step operators (V, 3, 2) float32 and pixel gap (V, 2) of overlap frame ``t``, powers of two varying
    with t, with ``sum_v K_v g_v = delta`` exactly (``delta`` integers of UNIT, |.| <= 2: |g_v| < MATCH_PX)."""
    c = UNIT * 2.0 ** (t % 2)
    return (c * PATTERN).astype(np.float32), np.array([[delta[0] / c, delta[1] / c], [delta[2] / c, 0.5]])


def some_delta(rng: np.random.Generator) -> np.ndarray:
    return rng.choice([-2.0, -1.0, 1.0, 2.0], 3) * UNIT


def overlap_of(stamps: list[int], a_ids: list[int], a_pix: np.ndarray, pairs: dict[int, tuple[int, np.ndarray]],
               own: dict[int, np.ndarray], missing: dict[int, set[int]] | None = None
               ) -> tuple[dict, list[OverlapFrame], dict[int, np.ndarray]]:
    """Chunk a's recent frames (stamp -> (ids, pixels), the tracks ``a_ids`` unmoved at ``a_pix``) and b's
    overlap frames at ``stamps``: ``pairs`` b-id -> (a-id, delta) at a's pixels plus the exact gap of delta,
    ``own`` b-id -> pixels (no step operators); ``missing`` b-id -> frame indices without it. Also b's pixels
    at the boundary frame (the last) of every pair."""
    row = {a: k for k, a in enumerate(a_ids)}
    frames_a = {s: (np.array(a_ids, np.int64), a_pix.copy()) for s in stamps}
    overlap, at_f = [], {}
    for t, s in enumerate(stamps):
        ids, pix, steps = [], [], []
        for b, (a, d) in pairs.items():
            k, g = exact_gap(d, t)
            at_f[b] = a_pix[row[a]] + g
            if t not in (missing or {}).get(b, set()):
                ids.append(b), pix.append(a_pix[row[a]] + g), steps.append(k)
        for b, p in own.items():
            ids.append(b), pix.append(p), steps.append(NAN_STEPS)
        overlap.append(OverlapFrame(s, np.array(ids, np.int64), np.array(pix).reshape(-1, 2, 2),
                                    np.array(steps, np.float32).reshape(-1, 2, 3, 2)))
    return frames_a, overlap, at_f


def close(got: np.ndarray, want: np.ndarray, rel: float = 1e-9) -> None:
    assert np.abs(np.asarray(got) - want).max() <= rel * np.abs(want).max()


inv = np.linalg.inv


# ---------------------------------------------------------------- match_tracks

@pytest.mark.parametrize('views,seed', [(2, 0), (2, 1), (3, 2), (4, 3)])
def test_match_tracks_finds_the_true_pairs(views: int, seed: int) -> None:
    """b holds a permutation of 20 of a's 30 tracks, each moved by less than MATCH_PX in every view (those
    match, whatever the permutation), 5 of a's tracks moved by more than MATCH_PX in one view only, 3 of a's
    with a NaN view, 2 rows all NaN and 4 tracks of its own far from any of a's: exactly the 20 true pairs
    come back (a NaN on either side never matches)."""
    rng = np.random.default_rng(seed)
    a = grid_pixels(rng, 30, views)
    a[27:29, 1] = np.nan  # two of a's tracks lost a view: never matched either
    src = rng.permutation(27)
    good, far_one, nan_view = src[:20], src[20:25], src[25:27]
    good_b = a[good] + 0.95 * MATCH_PX * rng.uniform(0, 1, (20, views, 1)) * direction(rng, 20 * views).reshape(20, views, 2)
    bad_b = a[far_one].copy()
    bad_b[:, rng.integers(views)] += 1.05 * MATCH_PX * direction(rng, 5)  # one view only, just over
    nan_b = a[nan_view].copy()
    nan_b[:, 0, 0] = np.nan
    own = grid_pixels(rng, 4, views) + 7.0  # between a's grid cells: > MATCH_PX from any of a's
    rows = np.concatenate([good_b, bad_b, nan_b, np.full((2, views, 2), np.nan), own])
    order = rng.permutation(len(rows))  # b's rows in any order
    where = np.argsort(order)  # row of b holding rows[i]
    ra, rb = match_tracks(a, rows[order])
    assert ra.dtype == rb.dtype == np.int64
    assert sorted(zip(ra.tolist(), rb.tolist())) == sorted(zip(good.tolist(), where[:20].tolist()))


def test_match_tracks_uses_the_largest_per_view_distance() -> None:
    """Moved 0.8 MATCH_PX in each of two views (1.13 MATCH_PX over both together): a match; exactly MATCH_PX
    in one view: a match (inclusive); 1.01 MATCH_PX in one view: none; all three within twice MATCH_PX."""
    a = np.array([[[100.0, 100.0], [50.0, 60.0]], [[300.0, 300.0], [200.0, 210.0]], [[500.0, 400.0], [400.0, 10.0]]])
    b = a.copy()
    b[0, 0, 0] += 0.8 * MATCH_PX
    b[0, 1, 1] -= 0.8 * MATCH_PX
    b[1, 1, 0] += MATCH_PX
    b[2, 0, 1] += 1.01 * MATCH_PX
    ra, rb = match_tracks(a, b)
    assert ra.tolist() == [0, 1] and rb.tolist() == [0, 1]
    ra, rb = match_tracks(a, b, tol_px=2.0 * MATCH_PX)
    assert ra.tolist() == [0, 1, 2] and rb.tolist() == [0, 1, 2]


def test_match_tracks_is_mutual_nearest() -> None:
    """Two of b's tracks within tolerance of one of a's: only the nearer is its match; one of a's whose
    nearest b is nearer to another of a's: not matched (one-to-one)."""
    a = np.array([[[100.0, 100.0]] * 2, [[300.0, 100.0]] * 2, [[300.9, 100.0]] * 2])
    b = np.array([[[100.6, 100.0]] * 2, [[100.3, 100.0]] * 2, [[300.8, 100.0]] * 2])
    ra, rb = match_tracks(a, b)
    assert list(zip(ra.tolist(), rb.tolist())) == [(0, 1), (2, 2)]


def test_match_tracks_and_agree_of_nothing_are_empty() -> None:
    some = np.ones((3, 2, 2))
    for a, b in ((np.zeros((0, 2, 2)), some), (some, np.zeros((0, 2, 2))), (np.zeros((0, 2, 2)),) * 2):
        ra, rb = match_tracks(a, b)
        assert ra.shape == rb.shape == (0,)
    rng = np.random.default_rng(3)
    a = make_batch([0], rng.normal(size=(1, 3)), spd_cov(rng, 1), rng)
    got = agree(a, np.zeros(0, np.int64), a, np.zeros(0, np.int64))
    assert got.shape == (0,) and got.dtype == bool


# ---------------------------------------------------------------- agree

def test_agree_is_the_chi_square_test_of_the_difference_at_agree_p() -> None:
    """Pairs at d^2 = r^T (C_a + C_b)^-1 r of 0, 0.98 and 1.02 times chi2_3(0.999) (the literal quantile):
    the first two agree, the third not. Rows are taken as given (a's [2, 0, 1] against b's [0, 1, 2])."""
    assert AGREE_P == 0.999
    rng = np.random.default_rng(1)
    cov_a, cov_b = spd_cov(rng, 3), spd_cov(rng, 3)
    points_a = rng.normal(size=(3, 3))
    rows_a = np.array([2, 0, 1])
    points_b = np.stack([at_distance(points_a[ra], cov_a[ra] + cov_b[j], d2, rng)
                         for j, (ra, d2) in enumerate(zip(rows_a, (0.0, 0.98 * CHI2_3_999, 1.02 * CHI2_3_999)))])
    a, b = make_batch([0, 1, 2], points_a, cov_a, rng), make_batch([0, 1, 2], points_b, cov_b, rng)
    got = agree(a, rows_a, b, np.arange(3))
    assert got.dtype == bool and got.tolist() == [True, True, False]
    assert not agree(a, np.array([0, 1, 2]), b, np.arange(3)).any()  # other pairs, far apart


def test_agree_weighs_the_difference_by_both_covariances() -> None:
    """C_a = C_b = C and r^T (2C)^-1 r = 0.9 chi2_3(0.999): agree, though by C alone they would not."""
    rng = np.random.default_rng(2)
    cov = spd_cov(rng, 1)
    point_a = rng.normal(size=(1, 3))
    point_b = at_distance(point_a[0], 2 * cov[0], 0.9 * CHI2_3_999, rng)[None]
    r = point_a[0] - point_b[0]
    assert r @ np.linalg.solve(cov[0], r) > CHI2_3_999
    a, b = make_batch([0], point_a, cov, rng), make_batch([0], point_b, cov, rng)
    assert agree(a, np.array([0]), b, np.array([0])).tolist() == [True]


def test_agree_carries_b_by_the_shift_and_adds_its_covariance() -> None:
    """r = x_a - x_b + shift set at d^2 = r^T (C_a + C_b + S)^-1 r of 0.98 and 1.02 chi2_3(0.999), S = 2 (C_a +
    C_b): agree, not. Without S the first is at 3 * 0.98 chi2 (not); without the shift (10 sigma) neither."""
    rng = np.random.default_rng(4)
    cov_a, cov_b = spd_cov(rng, 2), spd_cov(rng, 2)
    s = 2.0 * (cov_a + cov_b)
    shift = 10.0 * np.sqrt(np.diagonal(s, axis1=1, axis2=2)) * rng.choice([-1.0, 1.0], (2, 3))
    points_a = rng.normal(size=(2, 3))
    points_b = np.stack([at_distance(points_a[k] + shift[k], cov_a[k] + cov_b[k] + s[k], f * CHI2_3_999, rng)
                         for k, f in enumerate((0.98, 1.02))])
    a, b = make_batch([0, 1], points_a, cov_a, rng), make_batch([0, 1], points_b, cov_b, rng)
    rows = np.arange(2)
    assert agree(a, rows, b, rows, shift=shift, shift_cov=s).tolist() == [True, False]
    assert agree(a, rows, b, rows, shift=shift).tolist() == [False, False]
    assert agree(a, rows, b, rows, shift_cov=s).tolist() == [False, False]


# ---------------------------------------------------------------- track_gaps

@pytest.mark.parametrize('phi,seed', [(-0.7, 5), (0.8, 6)])
def test_track_gaps_is_the_mean_step_over_the_frames_both_tracks_were_seen(phi: float, seed: int) -> None:
    """Four pairs (a-ids 40..43, b-ids 7, 3, 9, 1), 14 overlap frames, per pair constant random steps K and
    gaps g + AR(1) noise (coefficient ``phi``), rows shuffled, an unrelated track on each side. Stamp 5 missing
    from a's frames; pair 1 missing on a's side in frame 2, on b's in frame 8; pair 2's steps NaN in frame 11;
    pair 3 in b's frame 3 only. delta, frames and cov as the loops here: the mean of sum_v K_v g_v(t), the
    count, the sample covariance / n * (1 + rho) / (1 - rho), rho the pooled lag-1 autocorrelation of the
    deviations over adjacent overlap frames, clipped to [0, 0.9] (negative noise: factor 1); pair 3: NaN."""
    rng = np.random.default_rng(seed)
    n_t, ids_a, ids_b = 14, np.array([40, 41, 42, 43]), np.array([7, 3, 9, 1])
    steps = rng.normal(0, 1e-3, (4, 2, 3, 2)).astype(np.float32)
    g, e = rng.uniform(-1, 1, (4, 2, 2)), np.zeros((4, 2, 2))
    frames_a, overlap = {}, []
    for t in range(n_t):
        e = phi * e + np.sqrt(1 - phi ** 2) * rng.normal(0, 0.05, e.shape)
        pa = rng.uniform(0, 640, (4, 2, 2))
        k_t = steps.copy()
        k_t[2, 1, 0, 1] = np.nan if t == 11 else k_t[2, 1, 0, 1]
        ra = rng.permutation([k for k in range(4) if (k, t) != (1, 2)])
        rb = rng.permutation([k for k in range(4) if (k, t) != (1, 8) and (k != 3 or t == 3)])
        if t != 5:
            frames_a[1000 + t] = (np.r_[ids_a[ra], 99], np.concatenate([pa[ra], rng.uniform(0, 640, (1, 2, 2))]))
        overlap.append(OverlapFrame(1000 + t, np.r_[ids_b[rb], 98], np.concatenate([(pa + g + e)[rb], pa[:1]]),
                                    np.concatenate([k_t[rb], steps[:1]])))
    got = track_gaps(ids_a, ids_b, frames_a, overlap)
    values: list[dict[int, np.ndarray]] = [{} for _ in range(4)]
    for t, o in enumerate(overlap):
        if o.stamp_ns not in frames_a:
            continue
        a_ids, a_pix = frames_a[o.stamp_ns]
        for k in [k for k in range(4) if ids_a[k] in a_ids and ids_b[k] in o.ids]:
            ia, ib = list(a_ids).index(ids_a[k]), list(o.ids).index(ids_b[k])
            v = sum(o.steps[ib, w].astype(np.float64) @ (o.pixels[ib, w] - a_pix[ia, w]) for w in range(2))
            if np.isfinite(v).all():
                values[k][t] = v
    assert got.frames.tolist() == [len(v) for v in values] == [13, 11, 12, 1]
    means = [sum(v.values()) / len(v) for v in values]
    lag = sum((v[t + 1] - m) @ (v[t] - m) for v, m in zip(values, means) for t in v if t + 1 in v)
    total = sum((x - m) @ (x - m) for v, m in zip(values, means) for x in v.values())
    assert (lag < 0) if phi < 0 else (0.2 < lag / total < 0.9)
    rho = min(max(lag / total, 0.0), 0.9)
    for k in range(3):
        n = len(values[k])
        sample = sum(np.outer(x - means[k], x - means[k]) for x in values[k].values()) / (n - 1)
        np.testing.assert_allclose(got.delta[k], means[k], rtol=1e-12)
        np.testing.assert_allclose(got.cov[k], sample / n * (1 + rho) / (1 - rho), rtol=1e-10, atol=1e-30)
    assert np.isnan(got.delta[3]).all() and np.isnan(got.cov[3]).all()


def test_track_gaps_of_a_pair_never_seen_leave_the_others_alone() -> None:
    """A second pair whose b track has no step operators in any frame (a young track without an estimate):
    NaN for it, and the first pair's delta and covariance exactly those it has alone."""
    rng = np.random.default_rng(12)
    steps = rng.normal(0, 1e-3, (2, 2, 3, 2)).astype(np.float32)
    steps[1] = np.nan
    frames_a, overlap = {}, []
    for t in range(12):
        pa = rng.uniform(0, 640, (2, 2, 2))
        frames_a[t] = (np.array([40, 41]), pa)
        overlap.append(OverlapFrame(t, np.array([7, 3]), pa + 0.5 + rng.normal(0, 0.05, pa.shape), steps.copy()))
    both = track_gaps(np.array([40, 41]), np.array([7, 3]), frames_a, overlap)
    alone = track_gaps(np.array([40]), np.array([7]), frames_a, overlap)
    assert both.frames.tolist() == [12, 0] and np.isnan(both.delta[1]).all() and np.isnan(both.cov[1]).all()
    assert np.isfinite(alone.cov).all()
    np.testing.assert_array_equal(both.delta[0], alone.delta[0])
    np.testing.assert_array_equal(both.cov[0], alone.cov[0])


# ---------------------------------------------------------------- fuse

def gaussian(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n independent frames' information H_t (SPD) and measurements y_t ~ N(p, H_t^-1) of one point p."""
    m = rng.normal(size=(n, 3, 3))
    h = 400.0 * (m @ m.transpose(0, 2, 1) + 0.3 * np.eye(3))
    p = rng.normal(size=3) + [0, 0, 2]
    return h, p + np.stack([np.linalg.cholesky(inv(x)) @ rng.normal(size=3) for x in h])


def gls(h: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The estimate from frames (h, y) and its covariance."""
    info = h.sum(axis=0)
    return np.linalg.solve(info, np.einsum('tij,tj->i', h, y)), inv(info)


def split(h: np.ndarray, y: np.ndarray, delta: np.ndarray, n_a: int, n_o: int, j: int) -> dict:
    """Chunk a over frames [0, n_a), b over its overlap O (a's last n_o) and j later frames L, its y moved by
    delta; the truth over a and L."""
    o, ol = slice(n_a - n_o, n_a), np.r_[n_a - n_o:n_a + j]
    return dict(a=gls(h[:n_a], y[:n_a]), o=gls(h[o], y[o] + delta), b=gls(h[ol], y[ol] + delta),
                true=gls(h[:n_a + j], y[:n_a + j]), later=h[n_a:n_a + j].sum(axis=0))


def fuse_problem(seed: int, n_a: int = 12, n_o: int = 5, n_l: int = 6):
    """Three continued landmarks (b-ids 4, 1, 6 of a-ids 20, 21, 22) with their frames and deltas, their
    Continuation built directly (I = C^-1 as ``continuation`` builds it) with S = 0."""
    rng = np.random.default_rng(seed)
    frames = [gaussian(rng, n_a + n_l) for _ in range(3)]
    deltas = rng.normal(0, 0.05, (3, 3))
    base = [split(h, y, d, n_a, n_o, 0) for (h, y), d in zip(frames, deltas)]
    order = [1, 0, 2]  # base_ids sorted: 1, 4, 6
    info_a = np.stack([inv(base[k]['a'][1]) for k in order])
    info_o = np.stack([inv(base[k]['o'][1]) for k in order])
    cont = Continuation({4: 20, 1: 21, 6: 22}, np.array([1, 4, 6]), info_a,
                        np.einsum('kij,kj->ki', info_a, [base[k]['a'][0] for k in order]), np.full(3, n_a),
                        info_o, np.einsum('kij,kj->ki', info_o, [base[k]['o'][0] - deltas[k] for k in order]),
                        np.full(3, n_o), deltas[order], np.zeros((3, 3, 3)))
    return rng, frames, deltas, cont


def b_frame(rng: np.random.Generator, parts: list[dict], n_o: int, j: int) -> TrackBatch:
    """b's frame j of L: its continued rows 4, 1, 6 (``parts``' estimates of b) after an own landmark 9."""
    own = make_batch([9], rng.normal(size=(1, 3)), spd_cov(rng, 1), rng)
    ours = make_batch([4, 1, 6], [p['b'][0] for p in parts], [p['b'][1] for p in parts], rng, n_frames=[n_o + j] * 3)
    return TrackBatch(**{c.name: np.concatenate([getattr(own, c.name), getattr(ours, c.name)]) for c in BATCH_COLUMNS})


def test_fuse_is_the_estimate_from_every_frame_once_in_b_box_shape() -> None:
    """For each of b's later frames (1..6 after F): each continued row's point is (sum_{a u L} H)^-1 sum H y
    and its covariance (sum_{a u L} H)^-1 (to 1e-9); n_frames n_a + j; with S nonzero the covariance gains
    T^-1 G S G T^-1 (T the total, G L's information), the point unchanged; the box b's asymmetric one about
    the point, each axis scaled by sqrt(C_ii / C_b,ii); b's own row byte for byte."""
    rng, frames, deltas, cont = fuse_problem(8)
    s = spd_cov(rng, 3, 0.5)
    for j in range(1, 7):
        parts = [split(h, y, d, 12, 5, j) for (h, y), d in zip(frames, deltas)]
        batch = b_frame(rng, parts, 5, j)
        for with_s in (False, True):
            c = replace(cont, delta_cov=s) if with_s else cont
            out = fuse(batch, c)
            for row, k in zip((1, 2, 3), (0, 1, 2)):
                x, t_cov = parts[k]['true']
                g = parts[k]['later']
                close(out.points[row], x)
                c_t = t_cov + (t_cov @ g @ s[[1, 0, 2][k]] @ g @ t_cov if with_s else 0.0)
                close(out.covariance[row], c_t)
                ratio = np.sqrt(np.diag(c_t) / np.diag(batch.covariance[row]))
                assert with_s or (ratio < 1).all()
                close(out.box_min[row], x - (batch.points[row] - batch.box_min[row]) * ratio)
                close(out.box_max[row], x + (batch.box_max[row] - batch.points[row]) * ratio)
            assert out.n_frames.tolist() == [batch.n_frames[0]] + [12 + j] * 3
            assert out.ids.tobytes() == batch.ids.tobytes() and out.status.tobytes() == batch.status.tobytes()
            for col in BATCH_COLUMNS:
                assert getattr(out, col.name)[0].tobytes() == getattr(batch, col.name)[0].tobytes()


def test_fuse_carries_b_alone_where_its_information_shrank() -> None:
    """b's covariance at t = C_b(F) + 4 u u^T for landmark 4 (information smaller than at F along u): its row
    is x_b - delta, C_b + S, b's own n_frames, its box scaled by sqrt((C_b + S)_ii / C_b,ii); the other two,
    b's information grown, joined as before."""
    rng, frames, deltas, cont = fuse_problem(10)
    s = spd_cov(rng, 3, 0.5)
    cont = replace(cont, delta_cov=s)
    parts = [split(h, y, d, 12, 5, 2) for (h, y), d in zip(frames, deltas)]
    batch = b_frame(rng, parts, 5, 2)
    u = rng.normal(size=3)
    batch.covariance[1] = split(*frames[0], deltas[0], 12, 5, 0)['o'][1] + 4.0 * np.outer(u, u) / (u @ u) * 1e-4
    out = fuse(batch, cont)
    cov = batch.covariance[1] + s[1]
    close(out.points[1], batch.points[1] - deltas[0], 1e-14)
    close(out.covariance[1], cov, 1e-14)
    assert out.n_frames.tolist()[1:] == [5 + 2, 12 + 2, 12 + 2]
    ratio = np.sqrt(np.diag(cov) / np.diag(batch.covariance[1]))
    close(out.box_min[1], batch.points[1] - deltas[0] - (batch.points[1] - batch.box_min[1]) * ratio)
    close(out.box_max[1], batch.points[1] - deltas[0] + (batch.box_max[1] - batch.points[1]) * ratio)
    for row, k in ((2, 1), (3, 2)):
        close(out.points[row], parts[k]['true'][0])


# ---------------------------------------------------------------- continuation

def test_continuation_then_fuse_is_the_estimate_from_every_frame_once() -> None:
    """a (frames 0..13, its last 10 the overlap, MIN_GAP_FRAMES) and b (the overlap's and 4 later frames, y
    moved by delta) of one landmark, b's tracks at the exact gap of delta: continued, delta exact, S = 0; b's
    later rows fused are (sum_{a u L} H)^-1 sum H y with (sum_{a u L} H)^-1 and n_a + j frames."""
    assert MIN_GAP_FRAMES == 10
    rng = np.random.default_rng(12)
    h, y = gaussian(rng, 18)
    delta, pix = some_delta(rng), grid_pixels(rng, 2)
    stamps = list(range(40, 140, 10))
    frames_a, overlap, at_f = overlap_of(stamps, [3, 8], pix, {5: (3, delta)}, {})
    p0 = split(h, y, delta, 14, 10, 0)
    last_a = frame(130, make_batch([3], p0['a'][0], p0['a'][1], rng, n_frames=[14]), [3, 8], pix)
    hf = frame(130, make_batch([5], p0['o'][0], p0['o'][1], rng, n_frames=[10]), [5], at_f[5])
    cont = continuation(last_a, Handover(hf, overlap), frames_a)
    assert cont.ids == {5: 3} and cont.base_ids.tolist() == [5]
    assert cont.delta.tolist() == [delta.tolist()] and (cont.delta_cov == 0).all()
    for j in range(1, 5):
        p = split(h, y, delta, 14, 10, j)
        out = fuse(make_batch([5], p['b'][0], p['b'][1], rng, n_frames=[10 + j]), cont)
        close(out.points[0], p['true'][0])
        close(out.covariance[0], p['true'][1])
        assert out.n_frames.tolist() == [14 + j]


def test_continuation_keeps_measured_usable_agreeing_pairs() -> None:
    """Seven of b's landmarks (16, 10, 11, .., 14 at a's tracks 0, 5, 1, .., 4; exact gaps, 11 overlap frames):
    10 (10 gap frames, agreeing once carried, 10 sigma from a's point uncarried) and 16 continued; 11 (9 gap
    frames), 12 (10 sigma once carried), 13 (a NOT_CONVERGED), 14 (a's covariance NaN) not; 15 b's own. The
    base: I_a = C_a^-1, I_a x_a, n_a, I_o = C_o^-1, I_o (x_o - delta), n_o, delta exact, S = 0, by b-id."""
    rng = np.random.default_rng(13)
    a_ids, pix = [0, 1, 2, 3, 4, 5], grid_pixels(rng, 6)
    pairs = {16: (0, some_delta(rng)), 10: (5, some_delta(rng)), 11: (1, some_delta(rng)),
             12: (2, some_delta(rng)), 13: (3, some_delta(rng)), 14: (4, some_delta(rng))}
    stamps = list(range(10, 120, 10))
    frames_a, overlap, at_f = overlap_of(stamps, a_ids, pix, pairs, {15: np.full((2, 2), 900.0)},
                                         missing={10: {4}, 11: {2, 7}})
    cov_a, cov_o = spd_cov(rng, 6, 0.001), spd_cov(rng, 7, 0.001)
    x_a = rng.normal(size=(6, 3)) + [0, 0, 2]
    b_ids = list(pairs) + [15]
    x_o = np.stack([at_distance(x_a[a] + d, cov_a[a] + cov_o[j], 100.0 if b == 12 else 0.5, rng)
                    for j, (b, (a, d)) in enumerate(pairs.items())] + [rng.normal(size=3)])
    r = x_a[5] - x_o[1]
    assert r @ np.linalg.solve(cov_a[5] + cov_o[1], r) > CHI2_3_999  # 10 agrees only carried
    status = [OK, OK, OK, NOT_CONVERGED, OK, OK]
    cov_a[4, 1, 1] = np.nan
    last_a = frame(110, make_batch(a_ids, x_a, cov_a, rng, status=status), a_ids, pix)
    hf = frame(110, make_batch(b_ids, x_o, cov_o, rng), b_ids, [at_f[b] for b in pairs] + [np.full((2, 2), 900.0)])
    cont = continuation(last_a, Handover(hf, overlap), frames_a)
    assert cont.ids == {10: 5, 16: 0} and cont.base_ids.tolist() == [10, 16]  # matched as 16, .., 10
    for k, (b, j) in enumerate(((10, 1), (16, 0))):
        a, d = pairs[b]
        assert cont.delta[k].tolist() == d.tolist() and (cont.delta_cov[k] == 0).all()
        close(cont.info_a[k], inv(cov_a[a]))
        close(cont.vec_a[k], inv(cov_a[a]) @ x_a[a])
        close(cont.info_o[k], inv(cov_o[j]))
        close(cont.vec_o[k], inv(cov_o[j]) @ (x_o[j] - d))
        assert cont.n_a[k] == last_a.batch.n_frames[a] and cont.n_o[k] == hf.batch.n_frames[j]


# ---------------------------------------------------------------- IdMap

def test_id_map_keeps_chunk_zero_and_continued_ids_and_numbers_the_rest_fresh() -> None:
    """None: ids as they are. A dict: its b-ids mapped as it says, every other id new from one past the largest
    seen, in order of first appearance, the same when it recurs; an empty dict: every id new."""
    ids = IdMap()
    ids.start_chunk(None)
    assert ids(np.array([3, 0, 7])).tolist() == [3, 0, 7] and ids(np.array([7, 1])).tolist() == [7, 1]
    ids.start_chunk({4: 3, 9: 0})
    got = ids(np.array([0, 4, 5, 9, 0]))
    assert got.dtype == np.int64 and got.tolist() == [8, 3, 9, 0, 8]
    assert ids(np.array([5, 2])).tolist() == [9, 10]
    ids.start_chunk({})
    assert ids(np.array([4, 0])).tolist() == [11, 12] and ids(np.array([], np.int64)).tolist() == []


# ---------------------------------------------------------------- merged_frames

def write_chunk(folder: Path, frames: list[FrameEstimates], handover: Handover | None = None) -> Path:
    folder.mkdir(parents=True)
    with (folder / FRAMES_FILE).open('wb') as fh:
        for est in frames:
            pickle.dump(est, fh, protocol=pickle.HIGHEST_PROTOCOL)
    if handover is not None:
        with (folder / HANDOVER_FILE).open('wb') as fh:
            pickle.dump(handover, fh, protocol=pickle.HIGHEST_PROTOCOL)
    return folder


def join(a: tuple, o: tuple, b: tuple, delta: np.ndarray) -> tuple:
    """The module docstring's join with S = 0 of a at F, b at F (o) and b at t, each (x, C, n)."""
    ia, io, ib = inv(a[1]), inv(o[1]), inv(b[1])
    c = inv(ia + ib - io)
    return c @ (ia @ a[0] + ib @ (b[0] - delta) - io @ (o[0] - delta)), c, a[2] + b[2] - o[2]


def row(est: FrameEstimates, i: int) -> tuple:
    k = int(np.flatnonzero(est.batch.ids == i)[0])
    return est.batch.points[k], est.batch.covariance[k], int(est.batch.n_frames[k])


def next_chunk(rng: np.random.Generator, prev: FrameEstimates, a_side: dict, pairs: dict, d2: dict, own: list[int],
               bare: tuple[int, int], stamps: list[int], batch_ids: list[int], masks: list,
               missing: dict | None = None) -> tuple[Handover, list[FrameEstimates], dict]:
    """The handover (at ``prev``'s stamp, overlap its last 10 frames' stamps) and frames of a chunk after
    ``prev`` (its raw last frame): ``pairs`` b-id -> (prev's id, delta), b's estimate at ``d2`` from a's
    (``a_side``: prev's id -> (x, C, n), as merged) carried; ``own`` far; ``bare`` (b-id, prev's track id)
    0.125 px away, no estimates. Later frames: pairs' information grown by 10 % a frame, points 1 mm away."""
    p_ids = prev.track_ids.tolist()
    ov_stamps = list(range(prev.stamp_ns - 90, prev.stamp_ns + 1, 10))
    _, overlap, at_f = overlap_of(ov_stamps, p_ids, prev.track_pixels, pairs,
                                  {b: np.full((2, 2), 1000.0 + 30 * j) for j, b in enumerate(own)}, missing)
    ho_ids = list(pairs) + own
    cov_o = spd_cov(rng, len(ho_ids), 0.01)
    x_o = np.stack([at_distance(a_side[a][0] + d, a_side[a][1] + cov_o[j], d2[b], rng)
                    for j, (b, (a, d)) in enumerate(pairs.items())] + [rng.normal(size=3) for _ in own])
    o_side = {b: (x_o[j], cov_o[j], 5 + j) for j, b in enumerate(ho_ids)}
    pixels = [at_f[b] for b in pairs] + [np.full((2, 2), 1000.0 + 30 * j) for j in range(len(own))]
    pixels.append(prev.track_pixels[p_ids.index(bare[1])] + 0.125)
    hf = frame(prev.stamp_ns, make_batch(ho_ids, x_o, cov_o, rng, n_frames=[5 + j for j in range(len(ho_ids))]),
               ho_ids + [bare[0]], np.array(pixels))
    tracks, pix = batch_ids + [bare[0]], grid_pixels(rng, len(batch_ids) + 1)
    frames = []
    for j, (s, mask) in enumerate(zip(stamps, masks)):
        x, c = rng.normal(size=(len(batch_ids), 3)) + [0, 0, 2], spd_cov(rng, len(batch_ids), 0.01)
        n = rng.integers(1, 30, len(batch_ids))
        for k, b in enumerate(batch_ids):
            if b in pairs:
                x[k] = o_side[b][0] + rng.normal(0, 1e-3, 3)
                c[k], n[k] = o_side[b][1] / (1 + 0.1 * (j + 1)), o_side[b][2] + j + 1
        frames.append(frame(s, make_batch(batch_ids, x, c, rng, n_frames=n.tolist()), tracks, pix, mask))
    return Handover(hf, overlap), frames, o_side


@pytest.fixture
def bag(tmp_path: Path) -> dict:
    """Three chunks as run_chunk writes them; the bag's ids and continued rows by construction.

    Chunk 0: frames 10..140 ns, landmarks 0, 2, 5, 7, track 9 without estimate (next id 10).
    Chunk 1 (frames 150..280): its 0 continues a's 5, its 3 a's 2; its 5 at a's 0 is 10 sigma away once
    carried, its 6 at a's 7 has 9 gap frames, its 4 at a's track 9 no estimates: fresh, as its own 1, 2.
    Batch ids 3, 0, 1, 5, 6, 2, track 4 -> 2, 5, 10, 11, 12, 13, 14: continued 2, started 5.
    Chunk 2 (frames 290, 300): its 0 continues chunk 1's 0 (bag id 5, chunk 0's: two boundaries), its 1
    chunk 1's 1 (bag 10); its 8 at chunk 1's 3 10 sigma away, its 9 own, its 7 at track 4 bare: batch ids
    1, 0, 8, 9, track 7 -> 10, 5, 15, 16, 17: continued 2, started 3."""
    rng = np.random.default_rng(11)
    m0 = [None, [True, False, True, True], [False, True, True, False]]
    p0 = grid_pixels(rng, 5)
    c0 = [frame(s, make_batch([0, 2, 5, 7], rng.normal(size=(4, 3)) + [0, 0, 2], spd_cov(rng, 4, 0.01), rng),
                [0, 2, 5, 7, 9], p0, m0[k % 3]) for k, s in enumerate(range(10, 150, 10))]
    a1 = {i: row(c0[-1], i) for i in (0, 2, 5, 7)}
    d = [some_delta(rng) for _ in range(7)]
    m1 = [[True, False, True, True, True, False], None]
    h1, c1, o1 = next_chunk(rng, c0[-1], a1, {0: (5, d[0]), 3: (2, d[1]), 5: (0, d[2]), 6: (7, d[3])},
                            {0: 0.25, 3: 1.0, 5: 100.0, 6: 0.5}, [1, 2], (4, 9), list(range(150, 290, 10)),
                            [3, 0, 1, 5, 6, 2], [m1[k % 2] for k in range(14)], missing={6: {3}})
    cont1 = {0: (5, a1[5], o1[0], d[0]), 3: (2, a1[2], o1[3], d[1])}
    merged1 = {b: join(a, o, row(c1[-1], b), dd) for b, (_, a, o, dd) in cont1.items()}
    a2 = {0: merged1[0], 1: row(c1[-1], 1), 3: merged1[3]}
    h2, c2, o2 = next_chunk(rng, c1[-1], a2, {0: (0, d[4]), 1: (1, d[5]), 8: (3, d[6])},
                            {0: 0.5, 1: 2.0, 8: 100.0}, [9], (7, 4), [290, 300], [1, 0, 8, 9],
                            [[True, True, False, True], None])
    cont2 = {0: (5, a2[0], o2[0], d[4]), 1: (10, a2[1], o2[1], d[5])}
    folders = [write_chunk(tmp_path / '0', c0), write_chunk(tmp_path / '1', c1, h1),
               write_chunk(tmp_path / '2', c2, h2)]
    bag_ids = [{i: i for i in (0, 2, 5, 7, 9)}, dict(zip([3, 0, 1, 5, 6, 2, 4], [2, 5, 10, 11, 12, 13, 14])),
               dict(zip([1, 0, 8, 9, 7], [10, 5, 15, 16, 17]))]
    return dict(folders=folders, raw=[c0, c1, c2], handovers=[None, h1, h2], bag_ids=bag_ids, tmp=tmp_path,
                cont=[{}, cont1, cont2])


def merge(folders: list[Path]) -> tuple[list[FrameEstimates], MergeStats]:
    stats = MergeStats()
    return list(merged_frames(folders, stats=stats)), stats


def check_rows(raw: list[list[FrameEstimates]], out: list[FrameEstimates], bag_ids: list[dict], cont: list[dict]):
    """Frames in order; ids mapped by ``bag_ids``; continued rows (``cont``: b-id -> (bag id, a, o, delta)) the
    join, their box b's scaled, status b's; every other row byte for byte the chunk's; masks and pixels too."""
    pairs = [(k, e) for k in range(len(raw)) for e in raw[k]]
    assert [e.stamp_ns for e in out] == [e.stamp_ns for _, e in pairs]
    for (k, want), got in zip(pairs, out):
        m = bag_ids[k]
        assert got.batch.ids.tolist() == [m[i] for i in want.batch.ids.tolist()]
        assert got.track_ids.tolist() == [m[i] for i in want.track_ids.tolist()]
        assert got.batch.ids.dtype == got.track_ids.dtype == np.int64
        assert got.track_pixels.tobytes() == want.track_pixels.tobytes()
        assert (None if got.published is None else got.published.tolist()) == (
            None if want.published is None else want.published.tolist())
        for r, i in enumerate(want.batch.ids.tolist()):
            if i in cont[k]:
                bag_id, a, o, delta = cont[k][i]
                assert m[i] == bag_id
                x, c, n = join(a, o, row(want, i), delta)
                close(got.batch.points[r], x)
                close(got.batch.covariance[r], c)
                assert got.batch.n_frames[r] == n and got.batch.status[r] == want.batch.status[r]
                ratio = np.sqrt(np.diag(c) / np.diag(want.batch.covariance[r]))
                close(got.batch.box_min[r], x - (want.batch.points[r] - want.batch.box_min[r]) * ratio)
                continue
            for col in BATCH_COLUMNS:
                if col.name != 'ids':
                    w, g = getattr(want.batch, col.name)[r], getattr(got.batch, col.name)[r]
                    assert g.dtype == w.dtype and g.tobytes() == w.tobytes(), col.name


@pytest.mark.parametrize('n', [1, 2, 3])
def test_merged_frames_continues_found_landmarks_under_their_ids(bag: dict, n: int) -> None:
    """Over 1, 2 and 3 chunks (one: its own): continued landmarks under their predecessors' bag ids (chunk 2's
    0 keeps chunk 0's 5 over two boundaries), their rows joined; the rest fresh, never used before in the
    bag, rows the chunk's own; stats as constructed."""
    out, stats = merge(bag['folders'][:n])
    check_rows(bag['raw'][:n], out, bag['bag_ids'], bag['cont'])
    used: set[int] = set()
    for k in range(n):
        ids = {int(i) for e in out if e.stamp_ns in {f.stamp_ns for f in bag['raw'][k]} for i in e.track_ids}
        assert not (ids - {c[0] for c in bag['cont'][k].values()}) & used  # fresh: never used before
        used |= ids
    raw = [e for c in bag['raw'][:n] for e in c]
    assert (stats.frames, stats.estimates) == (len(raw), sum(len(e) for e in raw)) == (len(out),
                                                                                      sum(len(e) for e in out))
    assert stats.continued == [2, 2][:n - 1] and stats.started == [5, 3][:n - 1] and stats.unmatched_boundaries == 0


def test_merged_frames_an_unmatched_boundary_continues_nothing(bag: dict) -> None:
    """Chunk 1's handover frame stamped 139 ns (chunk 0 ended at 140; its overlap as before) and chunk 2
    without a handover: two unmatched boundaries, nothing continued; every later id fresh (chunk 1's
    10..16, chunk 2's 17..21) and every row the chunk's own."""
    tmp, raw, h1 = bag['tmp'], bag['raw'], bag['handovers'][1]
    moved = Handover(replace(h1.frame, stamp_ns=139), h1.overlap)
    folders = [write_chunk(tmp / 'x0', raw[0]), write_chunk(tmp / 'x1', raw[1], moved),
               write_chunk(tmp / 'x2', raw[2])]
    out, stats = merge(folders)
    bag_ids = [bag['bag_ids'][0], dict(zip([3, 0, 1, 5, 6, 2, 4], range(10, 17))),
               dict(zip([1, 0, 8, 9, 7], range(17, 22)))]
    check_rows(raw, out, bag_ids, [{}, {}, {}])
    assert stats.unmatched_boundaries == 2 and stats.continued == [0, 0] and stats.started == [7, 5]

"""``batch.chunk_merge``: a bag's chunks in order, chunk 0's landmark ids kept, every later chunk's landmarks
under new ids, every estimate the chunk's own; ``refound`` counts the previous chunk's landmarks a chunk
finds again at its handover.

Truth by construction: pixel arrays whose true correspondence is known (``match_tracks``); estimate pairs
whose chi-square distance ``r^T (C_a + C_b)^-1 r`` is set exactly (``r = sqrt(d2) L u``, ``L L^T = C_a + C_b``,
``|u| = 1``: ``agree``, ``refound``); chunk folders written as ``chunk_task`` writes them (pickled
``FrameEstimates`` one after another, the handover apart) with ids, estimates and masks chosen so the bag's
ids, rows and counts are known before the merge reads them.
"""
from __future__ import annotations

import pickle
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.batch.chunk_merge import (AGREE_P, MATCH_PX, SAME_PX, IdMap, MergeStats, agree, match_tracks,
                                                  merged_frames, refound)
from wavy_triangulation.batch.chunk_task import FRAMES_FILE, HANDOVER_FILE
from wavy_triangulation.estimation.track_accumulator import BATCH_COLUMNS, TrackBatch
from wavy_triangulation.estimation.track_estimate import EstimateStatus
from wavy_triangulation.pipeline import FrameEstimates

CHI2_3_999 = 16.26623619623813  # chi-square quantile, 3 degrees of freedom, 0.999 (scipy.stats.chi2.ppf)
OK, NOT_CONVERGED, LOST = int(EstimateStatus.OK), int(EstimateStatus.NOT_CONVERGED), int(EstimateStatus.LOST)


# ---------------------------------------------------------------- helpers

def grid_pixels(rng: np.random.Generator, n: int, views: int) -> np.ndarray:
    """(n, views, 2) pixels at least ~14 px apart in every view (a jittered grid, shuffled per view)."""
    cells = np.array([(x, y) for x in range(20, 640, 20) for y in range(20, 480, 20)], np.float64)
    out = np.empty((n, views, 2))
    for v in range(views):
        out[:, v] = cells[rng.choice(len(cells), n, replace=False)] + rng.uniform(-3, 3, (n, 2))
    return out


def direction(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def spd_cov(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3, 3) random covariances (standard deviations 5 cm at most)."""
    m = rng.normal(size=(n, 3, 3))
    return np.linalg.inv(2000.0 * (m @ m.transpose(0, 2, 1) + 0.2 * np.eye(3)))


def at_distance(point_a: np.ndarray, cov_sum: np.ndarray, d2: float, rng: np.random.Generator) -> np.ndarray:
    """A point ``x_b`` with ``(x_a - x_b)^T cov_sum^-1 (x_a - x_b) = d2`` exactly (to rounding)."""
    u = rng.normal(size=3)
    return point_a + np.sqrt(d2) * np.linalg.cholesky(cov_sum) @ (u / np.linalg.norm(u))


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


def with_columns(est: FrameEstimates, pixels: np.ndarray | None = None, **columns: np.ndarray) -> FrameEstimates:
    """``est`` with some batch columns (and its pixels) replaced."""
    batch = TrackBatch(**{c.name: columns.get(c.name, getattr(est.batch, c.name)).copy() for c in BATCH_COLUMNS})
    return FrameEstimates(est.stamp_ns, batch, published=est.published, track_ids=est.track_ids.copy(),
                          track_pixels=(est.track_pixels if pixels is None else pixels).copy())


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
    b = rows[order]
    where = np.argsort(order)  # row of b holding rows[i]
    ra, rb = match_tracks(a, b)
    assert ra.dtype == rb.dtype == np.int64
    assert sorted(zip(ra.tolist(), rb.tolist())) == sorted(zip(good.tolist(), where[:20].tolist()))


def test_match_tracks_uses_the_largest_per_view_distance() -> None:
    """Moved 0.8 MATCH_PX in each of two views (1.13 MATCH_PX over both together): within MATCH_PX in every
    view, a match; exactly MATCH_PX in one view: a match (the tolerance is inclusive); 1.01 MATCH_PX in one
    view: none; all three within twice MATCH_PX."""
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


def test_match_tracks_of_nothing_is_empty() -> None:
    """No track on either side: two empty index arrays."""
    some = np.ones((3, 2, 2))
    for a, b in ((np.zeros((0, 2, 2)), some), (some, np.zeros((0, 2, 2))), (np.zeros((0, 2, 2)),) * 2):
        ra, rb = match_tracks(a, b)
        assert ra.shape == rb.shape == (0,)


# ---------------------------------------------------------------- agree

def test_agree_is_the_chi_square_test_of_the_difference_at_agree_p() -> None:
    """Pairs set at d^2 = r^T (C_a + C_b)^-1 r of 0, 0.98 and 1.02 times chi2_3(0.999) = 16.266 (the literal
    quantile; AGREE_P is 0.999): the first two agree, the third not. Rows are taken as given (a's rows
    [2, 0, 1] against b's [0, 1, 2])."""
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
    # the rows matter: the same b rows against a's rows in their own order are other pairs, far apart
    assert not agree(a, np.array([0, 1, 2]), b, np.arange(3)).any()


def test_agree_weighs_the_difference_by_both_covariances() -> None:
    """C_a = C_b = C and r^T (2C)^-1 r = 0.9 chi2_3(0.999): agree, though by either covariance alone
    (r^T C^-1 r = 1.8 chi2_3(0.999)) they would not."""
    rng = np.random.default_rng(2)
    cov = spd_cov(rng, 1)
    point_a = rng.normal(size=(1, 3))
    point_b = at_distance(point_a[0], 2 * cov[0], 0.9 * CHI2_3_999, rng)[None]
    r = point_a[0] - point_b[0]
    assert r @ np.linalg.solve(cov[0], r) > CHI2_3_999
    a, b = make_batch([0], point_a, cov, rng), make_batch([0], point_b, cov, rng)
    assert agree(a, np.array([0]), b, np.array([0])).tolist() == [True]


def test_agree_of_no_rows_is_empty() -> None:
    """No pair: an empty bool mask."""
    rng = np.random.default_rng(3)
    a = make_batch([0], rng.normal(size=(1, 3)), spd_cov(rng, 1), rng)
    got = agree(a, np.zeros(0, np.int64), a, np.zeros(0, np.int64))
    assert got.shape == (0,) and got.dtype == bool


# ---------------------------------------------------------------- refound

@pytest.fixture
def problem() -> dict:
    """Chunk a's last frame at F (bag ids 40..43, one track each, every one with an estimate) and b's
    handover at F (its own ids 0..3, rows in another order: a's landmark k is b's ``b_of_a[k]``), each of
    b's tracks within 0.3 px of a's in every view and its estimate at d^2 = 0.25 (half a sigma) from a's:
    all four are re-found."""
    rng = np.random.default_rng(7)
    pixels = grid_pixels(rng, 4, 2)
    a_ids, b_of_a = [40, 41, 42, 43], [2, 0, 3, 1]
    b_rows = np.argsort(b_of_a)  # b's row j (its id j) is a's landmark b_rows[j]
    points_a, cov_a, cov_b = rng.normal(size=(4, 3)) + [0, 0, 2], spd_cov(rng, 4), spd_cov(rng, 4)
    points_b = np.stack([at_distance(points_a[k], cov_a[k] + cov_b[j], 0.25, rng) for j, k in enumerate(b_rows)])
    last_a = frame(100, make_batch(a_ids, points_a, cov_a, rng), a_ids, pixels)
    shift = 0.3 * direction(rng, 8).reshape(4, 2, 2)
    handover = frame(100, make_batch([0, 1, 2, 3], points_b, cov_b, rng), [0, 1, 2, 3], (pixels + shift)[b_rows])
    return dict(a=last_a, o=handover, b_rows=b_rows, cov_a=cov_a, rng=rng)


def test_refound_counts_matched_tracks_whose_estimates_agree(problem: dict) -> None:
    """All four landmarks re-found; a track born in b far from any of a's (with an estimate) and one of a's
    that b does not have add nothing."""
    a, o = problem['a'], problem['o']
    assert refound(a, o) == 4
    rng = problem['rng']
    born = make_batch([9], rng.normal(size=(1, 3)), spd_cov(rng, 1), rng)
    o2 = frame(100, TrackBatch(**{c.name: np.concatenate([getattr(o.batch, c.name), getattr(born, c.name)])
                                  for c in BATCH_COLUMNS}),
               [0, 1, 2, 3, 9], np.concatenate([o.track_pixels, np.full((1, 2, 2), 1000.0)]))
    gone = make_batch([44], rng.normal(size=(1, 3)), spd_cov(rng, 1), rng)
    a2 = frame(100, TrackBatch(**{c.name: np.concatenate([getattr(a.batch, c.name), getattr(gone, c.name)])
                                  for c in BATCH_COLUMNS}),
               [40, 41, 42, 43, 44], np.concatenate([a.track_pixels, np.full((1, 2, 2), -1000.0)]))
    assert refound(a2, o2) == 4


def test_refound_does_not_count_estimates_that_disagree(problem: dict) -> None:
    """b's estimate of one landmark moved 10 standard deviations from a's (d^2 = 100 by C_a + C_b), its
    track still within 0.3 px (SAME_PX does not save a pair whose estimates say otherwise): 3; two moved: 2."""
    a, o, rng = problem['a'], problem['o'], problem['rng']
    points = o.batch.points.copy()
    for j in (2, 0):
        k = problem['b_rows'][j]
        points[j] = at_distance(a.batch.points[k], problem['cov_a'][k] + o.batch.covariance[j], 100.0, rng)
        assert refound(a, with_columns(o, points=points)) == (3 if j == 2 else 2)


def test_refound_needs_the_tracks_within_match_px_in_every_view(problem: dict) -> None:
    """b's track of one landmark moved 0.5 (SAME_PX + MATCH_PX) in one view (beyond SAME_PX, within
    MATCH_PX): still re-found, its estimates agree; moved MATCH_PX + 0.5 px: not matched, 3."""
    a, o = problem['a'], problem['o']
    pixels = o.track_pixels.copy()
    pixels[1, 1, 0] += 0.5 * (SAME_PX + MATCH_PX)
    assert refound(a, with_columns(o, pixels=pixels)) == 4
    pixels[1, 1, 0] += MATCH_PX
    assert refound(a, with_columns(o, pixels=pixels)) == 3


def test_refound_without_estimates_counts_tracks_within_same_px(problem: dict) -> None:
    """A handover with tracks and no estimate at all: the four pairs (within 0.3 px) counted by their
    pixels; one moved 0.5 (SAME_PX + MATCH_PX) in one view (matched, beyond SAME_PX): not counted, 3;
    a's side without estimates alike."""
    a, o = problem['a'], problem['o']
    bare_o = frame(100, TrackBatch(), o.track_ids.tolist(), o.track_pixels)
    bare_a = frame(100, TrackBatch(), a.track_ids.tolist(), a.track_pixels)
    assert refound(a, bare_o) == refound(bare_a, o) == refound(bare_a, bare_o) == 4
    pixels = o.track_pixels.copy()
    pixels[3, 0, 1] -= 0.5 * (SAME_PX + MATCH_PX)
    moved = frame(100, TrackBatch(), o.track_ids.tolist(), pixels)
    assert refound(a, moved) == refound(bare_a, moved) == 3


def test_refound_treats_an_unusable_estimate_as_none(problem: dict) -> None:
    """Every b track moved 0.5 (SAME_PX + MATCH_PX) from a's in one view (all matched, beyond SAME_PX): the
    four agree, 4. a's estimate of one landmark NOT_CONVERGED, another's covariance NaN (status OK): those
    two are judged by their pixels, not counted, 2; a LOST estimate (benign: usable) still counts, 2. The
    same two unusable ones with their tracks back within SAME_PX and b's estimates far away (not checked):
    counted, 4."""
    a, o, rng = problem['a'], problem['o'], problem['rng']
    far = o.track_pixels.copy()
    far[:, 0, 0] = a.track_pixels[problem['b_rows'], 0, 0] + 0.5 * (SAME_PX + MATCH_PX)
    far[:, 0, 1] = a.track_pixels[problem['b_rows'], 0, 1]
    o_far = with_columns(o, pixels=far)
    assert refound(a, o_far) == 4
    status, cov = a.batch.status.copy(), a.batch.covariance.copy()
    status[0], cov[1, 2, 2], status[2] = NOT_CONVERGED, np.nan, LOST
    bad_a = with_columns(a, status=status, covariance=cov)
    assert refound(bad_a, o_far) == 2
    points = o.batch.points.copy()
    j0, j1 = (int(np.flatnonzero(problem['b_rows'] == k)[0]) for k in (0, 1))  # b's rows of a's 0 and 1
    points[[j0, j1]] += 100.0  # b's estimates of the two far from a's
    assert refound(bad_a, with_columns(o, points=points)) == 4
    assert refound(a, with_columns(o, points=points)) == 2  # usable on both sides: they disagree


# ---------------------------------------------------------------- IdMap

def test_id_map_keeps_chunk_zero_ids_and_numbers_later_chunks_fresh() -> None:
    """Chunk 0: ids as they are. Every later chunk: each id a new one, from one past the largest seen so
    far, in order of first appearance, the same every time it recurs within the chunk; a later chunk's id
    equal to an earlier chunk's is still new."""
    ids = IdMap()
    ids.start_chunk(fresh=False)
    assert ids(np.array([3, 0, 7])).tolist() == [3, 0, 7]
    assert ids(np.array([7, 1])).tolist() == [7, 1]
    ids.start_chunk(fresh=True)
    got = ids(np.array([0, 5, 2, 5]))
    assert got.dtype == np.int64 and got.tolist() == [8, 9, 10, 9]
    assert ids(np.array([2, 0, 11])).tolist() == [10, 8, 11]
    ids.start_chunk(fresh=True)
    assert ids(np.array([0, 5])).tolist() == [12, 13]
    assert ids(np.array([], np.int64)).tolist() == []


# ---------------------------------------------------------------- merged_frames

def write_chunk(folder: Path, frames: list[FrameEstimates], handover: FrameEstimates | None = None) -> Path:
    folder.mkdir(parents=True)
    with (folder / FRAMES_FILE).open('wb') as fh:
        for est in frames:
            pickle.dump(est, fh, protocol=pickle.HIGHEST_PROTOCOL)
    if handover is not None:
        with (folder / HANDOVER_FILE).open('wb') as fh:
            pickle.dump(handover, fh, protocol=pickle.HIGHEST_PROTOCOL)
    return folder


def handover_of(last: FrameEstimates, rng: np.random.Generator, stamp: int, pairs: dict[int, tuple[int, float]],
                bare: dict[int, int], own: list[int]) -> FrameEstimates:
    """A handover at ``stamp`` re-finding tracks of ``last`` (the previous chunk's last frame, its chunk's own
    ids): ``pairs`` its id -> (last's id, d^2 of its estimate from last's), tracks 0.2 px away; ``bare`` its id
    -> last's id of a track without estimate on either side, 0.1 px away; ``own`` its ids of tracks of its
    own (with estimates), far from any of last's (at 1000 px and on)."""
    rows = {int(i): k for k, i in enumerate(last.batch.ids)}
    tracks = {int(i): k for k, i in enumerate(last.track_ids)}
    ids = list(pairs) + own
    cov = spd_cov(rng, len(ids))
    points = [at_distance(last.batch.points[rows[a]], last.batch.covariance[rows[a]] + cov[j], d2, rng)
              for j, (a, d2) in enumerate(pairs.values())] + [rng.normal(size=3) for _ in own]
    pixels = ([last.track_pixels[tracks[a]] + 0.2 for a, _ in pairs.values()]
              + [np.full((2, 2), 1000.0 + 30.0 * k) for k in range(len(own))]
              + [last.track_pixels[tracks[a]] + 0.1 for a in bare.values()])
    return frame(stamp, make_batch(ids, np.array(points), cov, rng), ids + list(bare), np.array(pixels))


def chunk_frame(stamp: int, rng: np.random.Generator, ids: list[int], bare: list[int],
                published: list[bool] | None) -> FrameEstimates:
    """A frame of landmarks ``ids`` with estimates (random) and tracks ``bare`` without; pixels on a grid."""
    tracks = ids + bare
    return frame(stamp, make_batch(ids, rng.normal(size=(len(ids), 3)) + [0, 0, 2], spd_cov(rng, len(ids)), rng),
                 tracks, grid_pixels(rng, len(tracks), 2), published)


@pytest.fixture
def chunks(tmp_path: Path) -> dict:
    """Three chunks, as run_chunk writes them, with their raw frames and the bag ids by construction.

    Chunk 0: frames 10, 20, 30 ns; landmarks 0, 2, 5, track 9 without estimate (ids used: 0, 2, 5, 9).
    Chunk 1: handover at 30 ns re-finding a's 5 (its 0) and 2 (its 3) with agreeing estimates and a's track 9
    (its track 4, no estimates, 0.1 px); its 5 at a's 0 by pixels but 10 sigma away (not re-found); 1, 2 its
    own: re-found 3. Frames 40 (landmarks 3, 0, 1, 5, track 4) and 50 (3, 0, 1, 5, 4, 2, track 6): first
    appearances 3, 0, 1, 5, 4, 2, 6 -> bag ids 10..16.
    Chunk 2: handover at 50 ns re-finding chunk 1's 1 (its 0) and 5 (its 1) with agreeing estimates and 1's
    track 6 (its 7); its 8 at 1's 3 by pixels, 10 sigma away: re-found 3. Frame 60 (landmarks 1, 0, 9,
    track 7) -> bag ids 17..20 (its 0 and 1 not chunk 1's 11 and 12).
    Published masks are each frame's own, some rows published that a pipeline would not (a landmark seen
    1 frame, a NOT_CONVERGED one), None (every row) for two frames."""
    rng = np.random.default_rng(11)
    c0 = [chunk_frame(10, rng, [0, 2, 5], [9], None), chunk_frame(20, rng, [0, 2, 5], [9], [True, False, True]),
          chunk_frame(30, rng, [0, 2, 5], [9], [False, True, True])]
    h1 = handover_of(c0[-1], rng, 30, pairs={0: (5, 0.25), 3: (2, 1.0), 5: (0, 100.0)}, bare={4: 9}, own=[1, 2])
    c1 = [chunk_frame(40, rng, [3, 0, 1, 5], [4], [True, False, True, True]),
          chunk_frame(50, rng, [3, 0, 1, 5, 4, 2], [6], None)]
    f40 = c1[0].batch
    f40.n_frames[2], f40.status[3] = 1, NOT_CONVERGED  # published anyway: the chunk's own mask
    h2 = handover_of(c1[-1], rng, 50, pairs={0: (1, 0.5), 1: (5, 2.0), 8: (3, 100.0)}, bare={7: 6}, own=[])
    c2 = [chunk_frame(60, rng, [1, 0, 9], [7], [True, True, False])]
    folders = [write_chunk(tmp_path / '0', c0), write_chunk(tmp_path / '1', c1, h1),
               write_chunk(tmp_path / '2', c2, h2)]
    bag_ids = [{i: i for i in (0, 2, 5, 9)}, dict(zip([3, 0, 1, 5, 4, 2, 6], range(10, 17))),
               dict(zip([1, 0, 9, 7], range(17, 21)))]
    return dict(folders=folders, raw=[c0, c1, c2], handovers=[None, h1, h2], bag_ids=bag_ids, tmp=tmp_path)


def merge(folders: list[Path]) -> tuple[list[FrameEstimates], MergeStats]:
    stats = MergeStats()
    return list(merged_frames(folders, stats=stats)), stats


@pytest.mark.parametrize('n', [2, 3])
def test_merged_frames_keeps_chunk_zero_ids_and_gives_later_chunks_fresh_ones(chunks: dict, n: int) -> None:
    """Frames in order with their stamps. Chunk 0's batch and track ids exactly as written; chunk k's each
    mapped by the fixture's bag ids (first come, first numbered from one past every id used before in the
    bag), batch ids and track ids alike, the same in every frame of the chunk; no id of a later chunk was
    used by an earlier one."""
    out, _ = merge(chunks['folders'][:n])
    raw = [(k, e) for k in range(n) for e in chunks['raw'][k]]
    assert [e.stamp_ns for e in out] == [e.stamp_ns for _, e in raw] == [10, 20, 30, 40, 50, 60][:len(raw)]
    for (k, want), got in zip(raw, out):
        m = chunks['bag_ids'][k]
        assert got.batch.ids.tolist() == [m[i] for i in want.batch.ids.tolist()]
        assert got.track_ids.tolist() == [m[i] for i in want.track_ids.tolist()]
        assert got.batch.ids.dtype == got.track_ids.dtype == np.int64
    used: set[int] = set()
    for k in range(n):
        ids = {int(i) for (c, _), e in zip(raw, out) if c == k for i in e.track_ids}
        assert not ids & used
        used |= ids
    for e in out[:3]:
        assert e.batch.ids.tolist() == [0, 2, 5] and e.track_ids.tolist() == [0, 2, 5, 9]


def test_merged_frames_estimates_are_the_chunks_own(chunks: dict) -> None:
    """Every merged frame's batch columns but ids byte for byte the chunk's own (points, boxes, covariance,
    n_frames, status; dtypes too), its published mask the chunk's (None stays None, rows a pipeline would
    not publish stay published) and so its published rows; pixels, stamps and the other fields unchanged."""
    out, _ = merge(chunks['folders'])
    raw = [e for c in chunks['raw'] for e in c]
    assert len(out) == len(raw) == 6
    for want, got in zip(raw, out):
        for c in BATCH_COLUMNS:
            if c.name == 'ids':
                continue
            w, g = getattr(want.batch, c.name), getattr(got.batch, c.name)
            assert g.dtype == w.dtype and g.shape == w.shape and g.tobytes() == w.tobytes(), c.name
        if want.published is None:
            assert got.published is None
        else:
            assert got.published.dtype == bool and got.published.tolist() == want.published.tolist()
        assert len(got) == len(want)
        assert got.points.tobytes() == want.points.tobytes() and got.box_max.tobytes() == want.box_max.tobytes()
        assert got.track_pixels.tobytes() == want.track_pixels.tobytes()
        for f in fields(FrameEstimates):
            if f.name not in ('batch', 'published', 'track_ids', 'track_pixels'):
                assert getattr(got, f.name) == getattr(want, f.name), f.name


@pytest.mark.parametrize('n,frames,estimates,refound_,started', [
    (1, 3, 3 + 2 + 2, [], []),
    (2, 5, 3 + 2 + 2 + 3 + 6, [3], [7]),
    (3, 6, 3 + 2 + 2 + 3 + 6 + 2, [3, 3], [7, 4]),
])
def test_merged_frames_stats(chunks: dict, n: int, frames: int, estimates: int, refound_: list[int],
                             started: list[int]) -> None:
    """MergeStats over one, two and three chunks: frames written, estimates published (the chunks' own
    masks: None every row), per boundary the landmarks re-found (the fixture's 3 and 3: agreeing estimates
    and the pair without estimates counted, the 10-sigma pairs not) and the new ids started (chunk 1's 7,
    chunk 2's 4); no unmatched boundary."""
    out, stats = merge(chunks['folders'][:n])
    assert (stats.frames, stats.estimates) == (frames, estimates) == (len(out), sum(len(e) for e in out))
    assert stats.refound == refound_ and stats.started == started and stats.unmatched_boundaries == 0
    for k in range(1, n):  # the count is refound's, of the previous chunk's last frame as merged
        last = [e for e in out if e.stamp_ns == chunks['raw'][k - 1][-1].stamp_ns][0]
        assert refound(last, chunks['handovers'][k]) == refound_[k - 1]


def test_merged_frames_a_boundary_without_the_same_frame_refinds_nothing(chunks: dict) -> None:
    """Chunk 1's handover stamped 29 ns (chunk 0 ended at 30 ns; otherwise the fixture's, which re-finds 3)
    and chunk 2 without a handover at all: two unmatched boundaries, re-found 0 at each; the ids and
    estimates exactly as with matched boundaries (fresh ids 10..20, the chunks' own rows)."""
    tmp, raw = chunks['tmp'], chunks['raw']
    h1 = chunks['handovers'][1]
    moved = frame(29, h1.batch, h1.track_ids.tolist(), h1.track_pixels)
    assert refound(raw[0][-1], moved) == 3  # only the stamp keeps it from counting
    folders = [write_chunk(tmp / 'x0', raw[0]), write_chunk(tmp / 'x1', raw[1], moved), write_chunk(tmp / 'x2', raw[2])]
    out, stats = merge(folders)
    assert stats.unmatched_boundaries == 2 and stats.refound == [0, 0] and stats.started == [7, 4]
    want, _ = merge(chunks['folders'])
    for w, g in zip(want, out):
        assert g.track_ids.tolist() == w.track_ids.tolist()
        for c in BATCH_COLUMNS:
            assert getattr(g.batch, c.name).tobytes() == getattr(w.batch, c.name).tobytes()
    assert sorted({int(i) for e in out[3:] for i in e.track_ids}) == list(range(10, 21))

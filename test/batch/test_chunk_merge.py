"""``batch.chunk_merge``: landmarks continued across chunk boundaries, their estimates fused, ids kept.

Truth: pixel arrays whose true correspondence is known by construction (``match_tracks``), and a Gaussian
problem solved in closed form in information form (``fuse``): a landmark observed over frames 0..t with
per-frame information J_t and measurements y_t has the all-frames estimate I = sum J_t,
x = I^-1 sum J_t y_t; chunk a holds frames 0..F, chunk b frames F-o..t, b's handover frames F-o..F, and the
fused estimate must be the all-frames one exactly. The id tests write chunk folders as ``chunk_task`` does
(pickled ``FrameEstimates`` one after another) with ids chosen so the bag's id mapping is known.
"""
from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.batch.chunk_merge import (MATCH_PX, SAME_PX, IdMap, MergeStats, continuation, fuse, match_tracks,
                                                  merged_frames)
from wavy_triangulation.batch.chunk_task import FRAMES_FILE, HANDOVER_FILE
from wavy_triangulation.estimation.track_accumulator import BATCH_COLUMNS, TrackBatch
from wavy_triangulation.estimation.track_estimate import EstimateStatus
from wavy_triangulation.pipeline import FrameEstimates


# ---------------------------------------------------------------- match_tracks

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


# ---------------------------------------------------------------- the Gaussian problem

def spd(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    m = rng.normal(size=(3, 3))
    return scale * (m @ m.T + 0.2 * np.eye(3))


@dataclass
class Landmark:
    """A landmark's frames: true point, per-frame information J (T, 3, 3) and measurements y (T, 3)."""

    x: np.ndarray
    info: np.ndarray
    y: np.ndarray

    @classmethod
    def draw(cls, rng: np.random.Generator, frames: int) -> 'Landmark':
        x = rng.normal(size=3) + np.array([0.0, 0.0, 2.0])
        info = np.stack([spd(rng, 50.0) for _ in range(frames)])
        y = np.stack([rng.multivariate_normal(x, np.linalg.inv(j)) for j in info])
        return cls(x, info, y)

    def estimate(self, frames: range) -> tuple[np.ndarray, np.ndarray, int]:
        """(point, covariance, n) of the frames given: the closed-form Gaussian ML estimate."""
        info = self.info[list(frames)].sum(axis=0)
        vec = np.einsum('tij,tj->i', self.info[list(frames)], self.y[list(frames)])
        cov = np.linalg.inv(info)
        return cov @ vec, cov, len(frames)


def make_batch(ids: list[int], estimates: list[tuple[np.ndarray, np.ndarray, int]],
               halves: np.ndarray | None = None, status: list[int] | None = None) -> TrackBatch:
    """A TrackBatch of ``estimates`` (point, covariance, n); the box ``points -/+ halves`` (M, 2, 3: below,
    above; default 3 sigma each side)."""
    points = np.array([e[0] for e in estimates]).reshape(-1, 3)
    cov = np.array([e[1] for e in estimates]).reshape(-1, 3, 3)
    if halves is None:
        sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
        halves = np.stack([3 * sd, 3 * sd], axis=1)
    return TrackBatch(ids=np.array(ids, np.int64), points=points, box_min=points - halves[:, 0],
                      box_max=points + halves[:, 1], covariance=cov,
                      n_frames=np.array([e[2] for e in estimates], np.int64),
                      status=np.array(status if status is not None else [int(EstimateStatus.OK)] * len(ids), np.int64))


def frame(stamp: int, batch: TrackBatch, track_ids: list[int], pixels: np.ndarray,
          published: np.ndarray | None = None) -> FrameEstimates:
    return FrameEstimates(stamp, batch, published=published, track_ids=np.array(track_ids, np.int64),
                          track_pixels=np.asarray(pixels, np.float64).reshape(len(track_ids), 2, 2))


def fused_truth(a: tuple, o: tuple, b: tuple) -> tuple[np.ndarray, np.ndarray, int]:
    """The module docstring's formula in plain numpy: I = I_a + I_b - I_o, x = I^-1 (I_a x_a + I_b x_b - I_o x_o)."""
    ia, io, ib = (np.linalg.inv(e[1]) for e in (a, o, b))
    info = ia + ib - io
    cov = np.linalg.inv(info)
    return cov @ (ia @ a[0] + ib @ b[0] - io @ o[0]), cov, a[2] + b[2] - o[2]


F, O, T = 7, 3, 15  # boundary frame, overlap frames before it, last frame


@pytest.fixture
def problem() -> dict:
    """Four landmarks seen over frames 0..T: chunk a's merged last frame (frame F, bag ids 40..43),
    b's handover at F (its own ids 0..3, rows in another order, pixels within 0.3 px of a's) and b's frame
    T, with asymmetric boxes."""
    rng = np.random.default_rng(7)
    marks = [Landmark.draw(rng, T + 1) for _ in range(4)]
    pixels = grid_pixels(rng, 4, 2)
    a_ids, b_of_a = [40, 41, 42, 43], [2, 0, 3, 1]  # a's landmark k is b's b_of_a[k]
    in_a = [m.estimate(range(0, F + 1)) for m in marks]
    in_o = [m.estimate(range(F - O, F + 1)) for m in marks]
    in_b = [m.estimate(range(F - O, T + 1)) for m in marks]
    b_rows = np.argsort(b_of_a)  # b's rows listed by its own id: row j is landmark b_rows[j]
    last_a = frame(100, make_batch(a_ids, in_a), a_ids, pixels)
    shift = 0.3 * direction(rng, 8).reshape(4, 2, 2)
    handover = frame(100, make_batch(list(range(4)), [in_o[k] for k in b_rows]), list(range(4)),
                     (pixels + shift)[b_rows])
    halves = rng.uniform(0.01, 0.2, (4, 2, 3))
    b_t = make_batch(list(range(4)), [in_b[k] for k in b_rows], halves=halves[b_rows])
    return dict(marks=marks, a=last_a, o=handover, b=b_t, b_rows=b_rows, in_a=in_a, in_o=in_o, in_b=in_b,
                pixels=pixels)


def test_continuation_maps_b_ids_to_a_ids(problem: dict) -> None:
    """The handover's tracks match a's by pixels: b-id -> a-id as constructed, each with a fusion base."""
    cont = continuation(problem['a'], problem['o'])
    assert cont.ids == {2: 40, 0: 41, 3: 42, 1: 43}
    assert sorted(cont.base_ids.tolist()) == [0, 1, 2, 3]


def test_fuse_gives_the_all_frames_estimate(problem: dict) -> None:
    """Fusing a at F (frames 0..F), b's handover (F-o..F) and b at T (F-o..T) gives the estimate of frames
    0..T in closed form: the same point and covariance (to rounding), n_frames T + 1; ids, status and row
    order are b's; the input batch is not changed."""
    b = problem['b']
    before = {c.name: getattr(b, c.name).copy() for c in BATCH_COLUMNS}
    out = fuse(b, continuation(problem['a'], problem['o']))
    for j, k in enumerate(problem['b_rows']):
        point, cov, n = problem['marks'][k].estimate(range(0, T + 1))
        np.testing.assert_allclose(out.points[j], point, rtol=0, atol=1e-10)
        np.testing.assert_allclose(out.covariance[j], cov, rtol=1e-8, atol=1e-14)
        assert out.n_frames[j] == n == T + 1
    assert out.ids.tolist() == [0, 1, 2, 3] and (out.status == int(EstimateStatus.OK)).all()
    for c in BATCH_COLUMNS:
        np.testing.assert_array_equal(getattr(b, c.name), before[c.name])
    # more frames than b alone: every variance smaller than b's
    assert (np.diagonal(out.covariance, axis1=1, axis2=2) < np.diagonal(b.covariance, axis1=1, axis2=2)).all()


def test_fuse_scales_b_box_by_the_standard_deviation_ratio(problem: dict) -> None:
    """The fused box keeps b's shape about the new point: each side of b's box (below and above its point,
    asymmetric here) times sqrt(C_ii / C_b,ii), the all-frames variance over b's."""
    b = problem['b']
    out = fuse(b, continuation(problem['a'], problem['o']))
    for j, k in enumerate(problem['b_rows']):
        point, cov, _ = problem['marks'][k].estimate(range(0, T + 1))
        ratio = np.sqrt(np.diag(cov) / np.diag(b.covariance[j]))
        assert (ratio < 1).all()
        np.testing.assert_allclose(out.box_min[j], point - (b.points[j] - b.box_min[j]) * ratio, atol=1e-10)
        np.testing.assert_allclose(out.box_max[j], point + (b.box_max[j] - b.points[j]) * ratio, atol=1e-10)


def test_fuse_keeps_b_where_the_gained_information_is_not_psd(problem: dict) -> None:
    """A handover that knew more than b does at T in one direction (I_o = I_b + 5 e e^T): the information
    gained is not PSD, so b's row is kept exactly; the other rows are still fused."""
    b, handover = problem['b'], problem['o']
    e = np.array([0.6, 0.0, 0.8])
    rows_o = handover.batch
    info_o = np.linalg.inv(b.covariance[1]) + 5.0 * np.outer(e, e)  # b-id 1 (row 1 of both)
    cov = rows_o.covariance.copy()
    cov[1] = np.linalg.inv(info_o)
    handover = frame(100, TrackBatch(**{c.name: getattr(rows_o, c.name) for c in BATCH_COLUMNS if c.name != 'covariance'},
                                     covariance=cov), handover.track_ids.tolist(), handover.track_pixels)
    out = fuse(b, continuation(problem['a'], handover))
    for c in BATCH_COLUMNS:
        np.testing.assert_array_equal(getattr(out, c.name)[1], getattr(b, c.name)[1])
    k = problem['b_rows'][0]
    np.testing.assert_allclose(out.points[0], problem['marks'][k].estimate(range(0, T + 1))[0], atol=1e-10)


def test_fuse_of_b_that_gained_nothing_since_the_handover_is_a_estimate(problem: dict) -> None:
    """b at a frame equal to its handover (no frame since F): I_b - I_o = 0 (PSD), so the fused estimate is
    a's at F exactly (frames 0..F), n_frames F + 1, the box b's scaled to a's standard deviations."""
    handover = problem['o']
    out = fuse(handover.batch, continuation(problem['a'], handover))
    for j, k in enumerate(problem['b_rows']):
        point, cov, n = problem['in_a'][k]
        np.testing.assert_allclose(out.points[j], point, atol=1e-10)
        np.testing.assert_allclose(out.covariance[j], cov, rtol=1e-8, atol=1e-14)
        assert out.n_frames[j] == n == F + 1
        ratio = np.sqrt(np.diag(cov) / np.diag(handover.batch.covariance[j]))
        np.testing.assert_allclose(out.box_max[j] - out.points[j],
                                   (handover.batch.box_max[j] - handover.batch.points[j]) * ratio, atol=1e-10)


def test_fuse_keeps_b_for_a_landmark_without_a_match(problem: dict) -> None:
    """b-id 3's track MATCH_PX + 0.5 px away from a's in one view at the handover: not continued, its row at
    T is b's own estimate exactly (the others fused); a landmark born in b after F (id 9, not in the
    handover) too."""
    handover = problem['o']
    pixels = handover.track_pixels.copy()
    pixels[3, 1, 0] += MATCH_PX + 0.5
    handover = frame(100, handover.batch, handover.track_ids.tolist(), pixels)
    cont = continuation(problem['a'], handover)
    assert 3 not in cont.ids and len(cont.ids) == 3
    b = problem['b']
    rng = np.random.default_rng(3)
    born = make_batch([9], [(rng.normal(size=3), np.linalg.inv(spd(rng, 10.0)), 2)])
    b = TrackBatch(**{c.name: np.concatenate([getattr(b, c.name), getattr(born, c.name)]) for c in BATCH_COLUMNS})
    out = fuse(b, cont)
    for row in (3, 4):
        for c in BATCH_COLUMNS:
            np.testing.assert_array_equal(getattr(out, c.name)[row], getattr(b, c.name)[row])
    for j in range(3):
        truth = fused_truth(problem['in_a'][problem['b_rows'][j]], problem['in_o'][problem['b_rows'][j]],
                            problem['in_b'][problem['b_rows'][j]])
        np.testing.assert_allclose(out.points[j], truth[0], atol=1e-10)
        assert out.n_frames[j] == truth[2] == T + 1


def test_fuse_keeps_b_where_an_estimate_is_unusable(problem: dict) -> None:
    """b's row at T flagged BELOW_SURFACE (not usable) is not fused; a's side unusable (NOT_CONVERGED at F)
    leaves its landmark unfused too (its id still continues)."""
    b = problem['b']
    status = b.status.copy()
    status[0] = int(EstimateStatus.BELOW_SURFACE)
    b = TrackBatch(**{c.name: getattr(b, c.name) for c in BATCH_COLUMNS if c.name != 'status'}, status=status)
    a = problem['a']
    a_status = a.batch.status.copy()
    a_status[problem['b_rows'][1]] = int(EstimateStatus.NOT_CONVERGED)  # a's landmark that is b-id 1
    a = frame(100, TrackBatch(**{c.name: getattr(a.batch, c.name) for c in BATCH_COLUMNS if c.name != 'status'},
                              status=a_status), a.track_ids.tolist(), a.track_pixels)
    cont = continuation(a, problem['o'])
    assert len(cont.ids) == 4 and sorted(cont.base_ids.tolist()) == [0, 2, 3]
    out = fuse(b, cont)
    for row in (0, 1):
        np.testing.assert_array_equal(out.points[row], b.points[row])
        np.testing.assert_array_equal(out.covariance[row], b.covariance[row])
    np.testing.assert_allclose(out.points[2], problem['marks'][problem['b_rows'][2]].estimate(range(T + 1))[0],
                               atol=1e-10)


def test_fuse_of_an_empty_continuation_is_a_copy(problem: dict) -> None:
    """No landmark continued: a copy of b, equal and not the same arrays."""
    cont = continuation(frame(100, TrackBatch(), [], np.zeros((0, 2, 2))), problem['o'])
    out = fuse(problem['b'], cont)
    assert cont.ids == {}
    for c in BATCH_COLUMNS:
        np.testing.assert_array_equal(getattr(out, c.name), getattr(problem['b'], c.name))
        assert getattr(out, c.name) is not getattr(problem['b'], c.name)


# ---------------------------------------------------------------- IdMap

def test_id_map_first_chunk_keeps_ids_later_chunks_continue_or_number_fresh() -> None:
    """Chunk 0: ids as they are. Chunk 1: continued ids mapped to chunk 0's, the others numbered from
    one past the largest id seen, in order of first appearance, each the same every time it recurs."""
    ids = IdMap()
    ids.start_chunk(None)
    assert ids(np.array([3, 0, 7])).tolist() == [3, 0, 7]
    assert ids(np.array([7, 1])).tolist() == [7, 1]
    ids.start_chunk({5: 3, 6: 1})
    assert ids(np.array([0, 5, 2, 6])).tolist() == [8, 3, 9, 1]
    assert ids(np.array([2, 0, 11])).tolist() == [9, 8, 10]
    ids.start_chunk({})
    assert ids(np.array([0, 5])).tolist() == [11, 12]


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


def gauss(rng: np.random.Generator, n: int, after: tuple | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """A random estimate (point, covariance, n); ``after``: an earlier estimate of the same chunk, this one
    holding its information and more (as a later frame's does)."""
    info = spd(rng, 40.0) + (0 if after is None else np.linalg.inv(after[1]))
    return rng.normal(size=3) + np.array([0.0, 0.0, 2.0]), np.linalg.inv(info), n


@pytest.fixture
def two_chunks(tmp_path: Path) -> dict:
    """Chunk 0: frames at 10, 20, 30 ns, landmarks 0, 2, 5 (9 a track with no estimate yet), 30 ns its
    last. Chunk 1: handover at 30 ns, its own ids 0..4; 0 is a's 5, 3 is a's 2, 4 is a's track 9, 1 and 2
    are new; frames at 40 and 50 ns, track 6 born at 50 ns."""
    rng = np.random.default_rng(11)
    px = grid_pixels(rng, 8, 2)
    c0, c1 = [], []
    a_est = {}
    for stamp in (10, 20, 30):
        a_est = {i: gauss(rng, stamp // 10 + 2) for i in (0, 2, 5)}
        c0.append(frame(stamp, make_batch([0, 2, 5], [a_est[i] for i in (0, 2, 5)]), [0, 2, 5, 9], px[[0, 1, 2, 3]],
                        published=np.array([True, False, True])))
    o_est = {i: gauss(rng, 2) for i in range(4)}
    for b_id, a_id in ((0, 5), (3, 2)):  # continued: b's estimate at F is of a's point (they agree)
        o_est[b_id] = (a_est[a_id][0] + 0.01, o_est[b_id][1], o_est[b_id][2])
    handover = frame(30, make_batch([0, 1, 2, 3], [o_est[i] for i in range(4)]), [0, 1, 2, 3, 4],
                     np.stack([px[2] + 0.2, px[4], px[5], px[1] - 0.3, px[3] + 0.1]))
    b_est = []
    for stamp, n in ((40, 3), (50, 4)):
        est = {i: gauss(rng, n, o_est.get(i)) for i in range(5)}
        est[4] = (est[4][0], est[4][1], 1)  # a landmark of a's track 9: young in b too
        est[1] = (est[1][0], est[1][1], 1)  # a new landmark: too young to publish
        tracks = [0, 1, 2, 3, 4] + ([6] if stamp == 50 else [])
        c1.append(frame(stamp, make_batch([0, 1, 2, 3, 4], [est[i] for i in range(5)]), tracks,
                        px[:len(tracks)] + 5.0))
        b_est.append(est)
    folders = [write_chunk(tmp_path / '0', c0), write_chunk(tmp_path / '1', c1, handover)]
    return dict(folders=folders, a_last=a_est, o=o_est, b=b_est, c0=c0, c1=c1, handover=handover, px=px)


def merge(folders: list[Path], min_frames: int = 3) -> tuple[list[FrameEstimates], MergeStats]:
    stats = MergeStats()
    return list(merged_frames(folders, min_frames=min_frames, stats=stats)), stats


def test_merged_frames_ids_across_a_boundary(two_chunks: dict) -> None:
    """Chunk 0's ids as written; chunk 1's continued landmarks take chunk 0's ids (0 -> 5, 3 -> 2, 4 -> 9);
    its new ones fresh ids never used before in the bag (10, 11, then 12 for track 6), in batch and track
    ids alike; frames in order with their stamps."""
    out, stats = merge(two_chunks['folders'])
    assert [e.stamp_ns for e in out] == [10, 20, 30, 40, 50]
    for e in out[:3]:
        assert e.batch.ids.tolist() == [0, 2, 5] and e.track_ids.tolist() == [0, 2, 5, 9]
    used_before = {0, 2, 5, 9}
    assert out[3].batch.ids.tolist() == [5, 10, 11, 2, 9]
    assert out[3].track_ids.tolist() == [5, 10, 11, 2, 9]
    assert out[4].track_ids.tolist() == [5, 10, 11, 2, 9, 12]
    fresh = {10, 11, 12}
    assert not fresh & used_before
    assert stats.continued == [3] and stats.unmatched_boundaries == 0


def test_merged_frames_fuses_continued_landmarks_and_publishes_as_the_pipeline(two_chunks: dict) -> None:
    """Chunk 1's rows of continued landmarks with both chunks' estimates: the information formula
    (a at 30 ns, b's handover, b at the frame); a's track 9 had no estimate, so b's own. Published rows
    are those usable with n_frames >= min_frames (3) after fusion: the new landmark 1 (1 frame) and 4
    (1 frame, not fused) are not; chunk 0's published masks are kept. MergeStats counts frames and
    published estimates."""
    out, stats = merge(two_chunks['folders'], min_frames=3)
    a, o = two_chunks['a_last'], two_chunks['o']
    for e, b in zip(out[3:], two_chunks['b']):
        for row, (bid, aid) in enumerate([(0, 5), (3, 2)]):
            truth = fused_truth(a[aid], o[bid], b[bid])
            r = [0, 1, 2, 3, 4].index(bid)
            np.testing.assert_allclose(e.batch.points[r], truth[0], atol=1e-10)
            np.testing.assert_allclose(e.batch.covariance[r], truth[1], rtol=1e-8, atol=1e-14)
            assert e.batch.n_frames[r] == truth[2]
        for r in (1, 2, 4):  # not continued with an estimate: b's own
            np.testing.assert_array_equal(e.batch.points[r], b[r][0])
            assert e.batch.n_frames[r] == b[r][2]
        assert e.published.tolist() == [True, False, True, True, False]
    for e in out[:3]:
        assert e.published.tolist() == [True, False, True]
    assert stats.frames == 5
    assert stats.estimates == sum(int(m.sum()) for m in (e.published for e in out)) == 3 * 2 + sum(
        len(e) for e in out[3:])


def test_merged_frames_counts_the_landmarks_started_per_boundary(two_chunks: dict) -> None:
    """MergeStats.started (its docstring: the landmarks continued "and not" per boundary): chunk 1 starts 3
    landmarks of its own (new ids 10, 11, 12), next to the 3 it continues."""
    out, stats = merge(two_chunks['folders'])
    new = {int(i) for e in out[3:] for i in e.track_ids} - {int(i) for e in out[:3] for i in e.track_ids}
    assert new == {10, 11, 12}
    assert stats.started == [len(new)]


def test_merged_frames_a_boundary_without_the_same_frame_continues_nothing(two_chunks: dict, tmp_path: Path) -> None:
    """Chunk 1's handover stamped 29 ns (chunk 0 ended at 30 ns), and a chunk without a handover at all:
    each an unmatched boundary; nothing continued, every landmark of the chunk a fresh id, its estimates b's
    own."""
    h = two_chunks['handover']
    moved = frame(29, h.batch, h.track_ids.tolist(), h.track_pixels)
    folders = [write_chunk(tmp_path / 'x0', two_chunks['c0']), write_chunk(tmp_path / 'x1', two_chunks['c1'], moved),
               write_chunk(tmp_path / 'x2', [frame(60, make_batch([0], [gauss(np.random.default_rng(1), 5)]), [0],
                                                   np.zeros((1, 2, 2)))])]
    out, stats = merge(folders)
    assert stats.unmatched_boundaries == 2 and stats.continued == [0, 0]
    assert out[3].track_ids.tolist() == [10, 11, 12, 13, 14]
    assert out[4].track_ids.tolist() == [10, 11, 12, 13, 14, 15]
    assert out[5].track_ids.tolist() == [16]
    for e, b in zip(out[3:5], two_chunks['b']):
        np.testing.assert_array_equal(e.batch.points, np.array([b[i][0] for i in range(5)]))


def test_merged_frames_continue_over_three_chunks(two_chunks: dict, tmp_path: Path) -> None:
    """A third chunk whose handover is chunk 1's last frame (50 ns): its landmark matching chunk 1's new
    landmark 11 keeps 11, the one matching chunk 1's continued landmark (bag id 5) keeps 5, fused with the
    merged (already fused) estimate of chunk 1; its new landmark gets 13, past every id so far."""
    rng = np.random.default_rng(5)
    c1_last = two_chunks['c1'][-1]
    px1 = c1_last.track_pixels  # chunk 1's tracks at 50 ns: ids 0..4, 6 (bag 5, 10, 11, 2, 9, 12)
    o2 = {0: gauss(rng, 2), 1: gauss(rng, 2)}
    before, _ = merge(two_chunks['folders'])  # chunk 1 as merged: the third chunk's estimates agree with it
    ids_50 = before[4].batch.ids.tolist()
    for b_id, bag_id in ((0, 11), (1, 5)):
        o2[b_id] = (before[4].batch.points[ids_50.index(bag_id)] + 0.01, o2[b_id][1], o2[b_id][2])
    handover = frame(50, make_batch([0, 1], [o2[0], o2[1]]), [0, 1, 7], np.stack([px1[2], px1[0], px1[0] + 50]))
    b2 = {0: gauss(rng, 4, o2[0]), 1: gauss(rng, 4, o2[1]), 7: gauss(rng, 1)}
    c2 = [frame(60, make_batch([0, 1, 7], [b2[0], b2[1], b2[7]]), [0, 1, 7], np.zeros((3, 2, 2)))]
    folders = two_chunks['folders'] + [write_chunk(tmp_path / '2', c2, handover)]
    out, stats = merge(folders)
    merged_50 = out[4]
    assert out[5].track_ids.tolist() == [11, 5, 13] and out[5].batch.ids.tolist() == [11, 5, 13]
    assert stats.continued == [3, 2]
    row5 = merged_50.batch.ids.tolist().index(5)
    a_side = (merged_50.batch.points[row5], merged_50.batch.covariance[row5], int(merged_50.batch.n_frames[row5]))
    truth = fused_truth(a_side, o2[1], b2[1])
    np.testing.assert_allclose(out[5].batch.points[1], truth[0], atol=1e-10)
    assert out[5].batch.n_frames[1] == truth[2]


def test_continuation_needs_the_estimates_to_agree(problem: dict) -> None:
    """Tracks within MATCH_PX whose estimates are of different points (b's handover point of one landmark
    moved by 10 standard deviations along its first axis) are not continued; the others are. Without an
    estimate on one side, a track continues only within SAME_PX."""
    handover = problem['o']
    batch = TrackBatch(**{c.name: getattr(handover.batch, c.name).copy() for c in BATCH_COLUMNS})
    batch.points[2, 0] += 10.0 * np.sqrt(batch.covariance[2, 0, 0] + problem['a'].batch.covariance[0, 0, 0])
    moved = frame(100, batch, handover.track_ids.tolist(), handover.track_pixels)
    cont = continuation(problem['a'], moved)
    assert 2 not in cont.ids and len(cont.ids) == 3 and 2 not in cont.base_ids.tolist()
    # no estimates at all: the same tracks continue only where their pixels agree to SAME_PX
    pixels = handover.track_pixels.copy()
    pixels[0, 0, 0] += 0.5 * (SAME_PX + MATCH_PX)  # within MATCH_PX, beyond SAME_PX
    bare = frame(100, TrackBatch(), handover.track_ids.tolist(), pixels)
    cont = continuation(problem['a'], bare)
    assert set(cont.ids) == {1, 2, 3} and len(cont.base_ids) == 0

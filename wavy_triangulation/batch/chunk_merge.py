"""A bag's chunk files into one output bag: the landmarks continued across the chunk boundaries.

At a boundary, chunk ``b`` (processed from ``overlap_s`` before its start) and chunk ``a`` (ending there)
both saw the overlap's frames, up to the boundary frame ``F``: ``a`` as its last frame, ``b`` at the end of
its overlap (its handover, ``chunk_task.Handover``). A live landmark of ``b`` at ``F`` **continues** one of
``a`` when their tracks are mutually nearest, within ``MATCH_PX`` in every view, and, once carried over
(below), their estimates agree (``agree``). It keeps ``a``'s id; every other landmark of ``b`` gets a new id,
unused so far in the bag.

**The gap.** ``b`` found the feature again as a new birth, its template taken through other waves: its
track follows a point a fraction of a pixel from ``a``'s (0.6 px at the median on the 600-frame pool bench
bag), and ``b``'s estimate is of that point. A 0.1 px disparity is 0.0015 of the range there, three times
the precision after 20 s, so joining the two unmoved biased the joined boxes (64 % held the truth). Both
tracks saw the same waves in the overlap, so their pixel gap ``g_v(t) = x_b,v(t) - x_a,v(t)`` is nearly
free of distortion (0.08 px from frame to frame there); the linearised least squares are linear in the
pixels, so ``b``'s estimate is that of ``a``'s point moved by

    delta = mean_t sum_v K_v(t) g_v(t),    K_v = G^-1 J_v^T W_v,   G = sum_v J_v^T W_v J_v

(``TrackAccumulator.pixel_steps``, recorded by ``b`` in every overlap frame), whose uncertainty is the
covariance ``S_delta`` of the mean over those frames (at least ``MIN_GAP_FRAMES`` of them; the sample
covariance over their count, inflated for a positive lag-1 autocorrelation of the frames' values).

**The join** adds both chunks' information about ``a``'s point, each frame once (the Gaussian
approximation of the likelihood about its maximum, Alterman et al. 2017 §4.3; information adds over
independent frames): with ``I = C^-1`` and ``b``'s points carried over, ``x~_b = x_b - delta``,

    I(t) = I_a(F) + I_b(t) - I_b(F),    x(t) = I(t)^-1 (I_a x_a(F) + I_b x~_b(t) - I_b(F) x~_b(F)),
    C(t) = I(t)^-1 + I(t)^-1 (I_b(t) - I_b(F)) S_delta (I_b(t) - I_b(F)) I(t)^-1,

``a`` at ``F`` as merged (a landmark continued at an earlier boundary carries all of its information). The
box keeps ``b``'s shape about the new point, each side scaled by the standard deviation's ratio
``sqrt(C_ii(t) / C_b,ii(t))``; ``n_frames`` adds the same way. Where ``I_b(t) - I_b(F)`` is not positive
semi-definite (``b``'s estimate has moved away from where it was at ``F``, the information is then not
additive), ``b``'s own estimate is carried over alone: ``x~_b(t)`` with ``C_b(t) + S_delta`` (and a row that
is not usable is moved by ``-delta`` only). The published rows are the chunk's. Frames are written as
``replay`` writes them (``bag.output_frames.write_frame``).
"""
from __future__ import annotations

import pickle
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..estimation.chi_square import chi2_quantile
from ..estimation.track_accumulator import BATCH_COLUMNS, TrackBatch
from ..pipeline import FrameEstimates
from .chunk_task import FRAMES_FILE, HANDOVER_FILE, Handover, OverlapFrame

MATCH_PX = 3.0   # a continued landmark's tracks are this close, in every view, at the boundary frame
AGREE_P = 0.999  # the two chunks' estimates of a continued landmark, carried over, agree at this level
MIN_GAP_FRAMES = 10  # overlap frames measuring the gap of two tracks: fewer, and the landmark is not continued
_PSD_TOL = 1e-6  # relative: I_b(t) - I_b(F) counts as positive semi-definite down to this


@dataclass
class MergeStats:
    """What the merge did: frames written, estimates published and per boundary the previous chunk's
    landmarks continued (``continued``: under their ids) and the ids the next chunk started."""

    frames: int = 0
    estimates: int = 0
    continued: list[int] = field(default_factory=list)
    started: list[int] = field(default_factory=list)
    unmatched_boundaries: int = 0  # a chunk without a handover frame equal to its predecessor's last


@dataclass
class TrackGap:
    """Per pair of tracks (K,): the mean step ``delta`` (K, 3) carrying the second's estimate onto the
    first's point, its covariance ``cov`` (K, 3, 3) and the ``frames`` (K,) it was measured in."""

    delta: np.ndarray
    cov: np.ndarray
    frames: np.ndarray


@dataclass
class Continuation:
    """The continued landmarks of one chunk: ``ids`` b-id -> a-id, and per continued b-id (``base_ids``, sorted
    as given) the join's base: ``I_a``, ``I_a x_a``, ``n_a`` (``a`` at F), ``I_o``, ``I_o x~_o``, ``n_o`` (``b`` at F,
    carried over) and the gap's ``delta`` and covariance ``delta_cov``."""

    ids: dict[int, int]
    base_ids: np.ndarray
    info_a: np.ndarray
    vec_a: np.ndarray
    n_a: np.ndarray
    info_o: np.ndarray
    vec_o: np.ndarray
    n_o: np.ndarray
    delta: np.ndarray
    delta_cov: np.ndarray

    @classmethod
    def none(cls) -> 'Continuation':
        z = np.zeros
        return cls({}, z(0, np.int64), z((0, 3, 3)), z((0, 3)), z(0, np.int64), z((0, 3, 3)), z((0, 3)),
                   z(0, np.int64), z((0, 3)), z((0, 3, 3)))


def chunk_frames(folder: Path) -> Iterator[FrameEstimates]:
    """The frames a chunk published, in order."""
    with (folder / FRAMES_FILE).open('rb') as fh:
        while True:
            try:
                yield pickle.load(fh)
            except EOFError:
                return


def read_handover(folder: Path) -> Handover | None:
    path = folder / HANDOVER_FILE
    if not path.is_file():
        return None
    with path.open('rb') as fh:
        return pickle.load(fh)


def match_tracks(pixels_a: np.ndarray, pixels_b: np.ndarray, tol_px: float = MATCH_PX) -> tuple[np.ndarray, np.ndarray]:
    """Rows (K,), (K,) of ``pixels_a`` (Na, V, 2) and ``pixels_b`` (Nb, V, 2) that are mutually nearest in the
    largest per-view distance, within ``tol_px``."""
    if not len(pixels_a) or not len(pixels_b):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    d = np.linalg.norm(pixels_a[:, None] - pixels_b[None], axis=-1).max(axis=-1)  # (Na, Nb)
    d = np.where(np.isfinite(d), d, np.inf)
    best_b, best_a = d.argmin(axis=1), d.argmin(axis=0)
    rows_a = np.flatnonzero((best_a[best_b] == np.arange(len(pixels_a))) & (d.min(axis=1) <= tol_px))
    return rows_a, best_b[rows_a]


def _positions(ids: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Row of each of ``wanted`` (K,) in ``ids`` (N,), -1 where absent."""
    if not len(ids):
        return np.full(len(wanted), -1, np.int64)
    order = np.argsort(ids, kind='stable')
    pos = order[np.minimum(np.searchsorted(ids, wanted, sorter=order), len(ids) - 1)]
    return np.where(ids[pos] == wanted, pos, -1)


def track_gaps(ids_a: np.ndarray, ids_b: np.ndarray, frames_a: dict[int, tuple[np.ndarray, np.ndarray]],
               overlap: list[OverlapFrame]) -> TrackGap:
    """The gap of each pair of landmarks ``ids_a[k]`` (chunk a's, ``frames_a``: stamp -> (ids, track pixels
    (N, V, 2))) and ``ids_b[k]`` (chunk b's ``overlap``) as a step of b's estimate (module docstring: ``delta``,
    ``S_delta``), over the overlap frames where both tracks and b's step operators are known; NaN where
    fewer than 2 frames did."""
    k = len(ids_a)
    values: list[np.ndarray] = []
    seen: list[np.ndarray] = []
    for o in overlap:
        got = frames_a.get(o.stamp_ns)
        delta, ok = np.zeros((k, 3)), np.zeros(k, bool)
        if got is not None and k:
            ra, rb = _positions(got[0], ids_a), _positions(o.ids, ids_b)
            ok = (ra >= 0) & (rb >= 0)
            gap = o.pixels[np.maximum(rb, 0)] - got[1][np.maximum(ra, 0)]
            steps = o.steps[np.maximum(rb, 0)].astype(np.float64)
            delta = np.einsum('kvia,kva->ki', steps, gap)
            ok &= np.isfinite(delta).all(axis=1)
        values.append(np.where(ok[:, None], delta, 0.0))
        seen.append(ok)
    if not values:
        return TrackGap(np.full((k, 3), np.nan), np.full((k, 3, 3), np.nan), np.zeros(k, np.int64))
    x, w = np.stack(values, axis=1), np.stack(seen, axis=1).astype(np.float64)  # (K, T, 3), (K, T)
    n = w.sum(axis=1)
    with np.errstate(invalid='ignore', divide='ignore'):
        mean = (x * w[..., None]).sum(axis=1) / n[:, None]
        dev = np.nan_to_num((x - mean[:, None]) * w[..., None])  # a pair never seen adds nothing to rho
        sample = np.einsum('kti,ktj->kij', dev, dev) / (n - 1.0)[:, None, None]
        # a positive lag-1 autocorrelation of the frames' steps (pooled over the pairs) leaves fewer
        # independent frames than there are: the mean's variance grows by (1 + rho) / (1 - rho)
        pairs = w[:, 1:] * w[:, :-1]
        lag = np.einsum('kti,kti->', dev[:, 1:] * pairs[..., None], dev[:, :-1])
        rho = float(np.clip(lag / max(np.einsum('kti,kti->', dev, dev), 1e-300), 0.0, 0.9))
        cov = sample / n[:, None, None] * (1.0 + rho) / (1.0 - rho)
    few = n < 2
    mean[few], cov[few] = np.nan, np.nan
    return TrackGap(mean, cov, n.astype(np.int64))


def _information(batch: TrackBatch, rows: np.ndarray, shift: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``I``, ``I x`` (``x`` moved by ``-shift`` (K, 3)) and the usable, finite mask of ``batch``'s ``rows``."""
    cov = batch.covariance[rows]
    pts = batch.points[rows] - (0.0 if shift is None else shift)
    ok = np.isfinite(cov).all(axis=(1, 2)) & np.isfinite(pts).all(axis=1) & batch.usable[rows]
    info = np.full(cov.shape, np.nan)
    if ok.any():
        info[ok] = np.linalg.inv(cov[ok])
    return info, np.einsum('kij,kj->ki', info, pts), ok


def continuation(last_a: FrameEstimates, handover: Handover,
                 frames_a: dict[int, tuple[np.ndarray, np.ndarray]]) -> Continuation:
    """Which landmarks of ``handover`` (chunk b at F, with its overlap) continue which of ``last_a`` (chunk a
    at F, merged; ``frames_a`` its recent frames, stamp -> (ids, track pixels)), and the base of their join
    (module docstring): tracks mutually nearest within ``MATCH_PX`` in every view, usable estimates on both
    sides, a gap measured in ``MIN_GAP_FRAMES`` frames or more, and estimates that agree once carried over."""
    hf = handover.frame
    ra, rb = match_tracks(last_a.track_pixels, hf.track_pixels)
    ids_a, ids_b = last_a.track_ids[ra], hf.track_ids[rb]
    rows_a, rows_b = _positions(last_a.batch.ids, ids_a), _positions(hf.batch.ids, ids_b)
    both = (rows_a >= 0) & (rows_b >= 0)
    ids_a, ids_b, rows_a, rows_b = ids_a[both], ids_b[both], rows_a[both], rows_b[both]
    gap = track_gaps(ids_a, ids_b, frames_a, handover.overlap)
    measured = (gap.frames >= MIN_GAP_FRAMES) & np.isfinite(gap.cov).all(axis=(1, 2))
    info_a, vec_a, ok_a = _information(last_a.batch, rows_a)
    info_o, vec_o, ok_o = _information(hf.batch, rows_b, np.nan_to_num(gap.delta))
    keep = measured & ok_a & ok_o
    keep[keep] = agree(last_a.batch, rows_a[keep], hf.batch, rows_b[keep], shift=gap.delta[keep],
                       shift_cov=gap.cov[keep])
    order = np.argsort(ids_b[keep], kind='stable')
    sel = np.flatnonzero(keep)[order]
    return Continuation({int(b): int(a) for a, b in zip(ids_a[sel], ids_b[sel])}, ids_b[sel], info_a[sel],
                        vec_a[sel], last_a.batch.n_frames[rows_a[sel]], info_o[sel], vec_o[sel],
                        hf.batch.n_frames[rows_b[sel]], gap.delta[sel], gap.cov[sel])


def agree(batch_a: TrackBatch, rows_a: np.ndarray, batch_b: TrackBatch, rows_b: np.ndarray, *,
          shift: np.ndarray | None = None, shift_cov: np.ndarray | None = None) -> np.ndarray:
    """Mask (K,): the estimates of ``rows_a`` and ``rows_b`` (moved by ``-shift`` (K, 3) of covariance ``shift_cov``
    (K, 3, 3)) are of one point, ``d^2 = r^T (C_a + C_b + S) ^-1 r <= chi2_3(AGREE_P)`` with ``r = x_a - x_b + shift``
    (the chunks share the overlap's frames, so ``C_a + C_b`` overstates the difference's covariance: the test keeps
    more pairs than its level says, never fewer)."""
    r = batch_a.points[rows_a] - batch_b.points[rows_b]
    cov = batch_a.covariance[rows_a] + batch_b.covariance[rows_b]
    if shift is not None:
        r = r + shift
    if shift_cov is not None:
        cov = cov + shift_cov
    if not len(r):
        return np.zeros(0, bool)
    d2 = np.einsum('ki,ki->k', r, np.linalg.solve(cov, r[..., None])[..., 0])
    return np.isfinite(d2) & (d2 <= chi2_quantile(AGREE_P, 3))


def fuse(batch: TrackBatch, cont: Continuation) -> TrackBatch:
    """``batch`` (chunk b at some frame, its own ids) with its continued landmarks' rows joined to their
    predecessors' (module docstring)."""
    out = TrackBatch(**{c.name: getattr(batch, c.name).copy() for c in BATCH_COLUMNS})
    if not len(cont.base_ids) or not len(batch):
        return out
    pos = _positions(cont.base_ids, batch.ids)
    rows = np.flatnonzero(pos >= 0)
    k = pos[rows]
    for name in ('points', 'box_min', 'box_max'):  # every row of a continued landmark is of a's point (below)
        getattr(out, name)[rows] -= cont.delta[k]
    info_b, vec_b, ok = _information(batch, rows, cont.delta[k])
    rows, k, info_b, vec_b = rows[ok], k[ok], info_b[ok], vec_b[ok]
    if not len(rows):
        return out
    gained = info_b - cont.info_o[k]
    scale = np.abs(info_b).max(axis=(1, 2), initial=0.0) * _PSD_TOL
    joined = np.linalg.eigvalsh(gained).min(axis=1) >= -scale
    point = batch.points[rows] - cont.delta[k]
    cov = batch.covariance[rows] + cont.delta_cov[k]
    if joined.any():
        j, kj = np.flatnonzero(joined), k[joined]
        inner = np.linalg.inv(cont.info_a[kj] + gained[joined])
        point[j] = np.einsum('kij,kj->ki', inner, cont.vec_a[kj] + vec_b[joined] - cont.vec_o[kj])
        spread = inner @ gained[joined]
        cov[j] = inner + spread @ cont.delta_cov[kj] @ spread.transpose(0, 2, 1)
    ratio = np.sqrt(np.diagonal(cov, axis1=1, axis2=2) / np.diagonal(batch.covariance[rows], axis1=1, axis2=2))
    out.box_min[rows] = point - (batch.points[rows] - batch.box_min[rows]) * ratio
    out.box_max[rows] = point + (batch.box_max[rows] - batch.points[rows]) * ratio
    out.points[rows], out.covariance[rows] = point, cov
    out.n_frames[rows] = np.where(joined, cont.n_a[k] + batch.n_frames[rows] - cont.n_o[k], batch.n_frames[rows])
    return out


class IdMap:
    """The bag's landmark ids: chunk 0's as they are, a later chunk's continued ones as their predecessor's,
    the others new, unused before in the bag (first come, first numbered)."""

    def __init__(self) -> None:
        self.next_id = 0
        self._map: dict[int, int] = {}
        self._fresh = False

    def start_chunk(self, continued: dict[int, int] | None) -> None:
        """A chunk's ids from here on: ``continued`` (b-id -> bag id) kept, the rest new; None: chunk 0's ids."""
        self._map = dict(continued or {})
        self._fresh = continued is not None

    def __call__(self, ids: np.ndarray) -> np.ndarray:
        out = np.empty(len(ids), np.int64)
        for j, i in enumerate(ids.tolist()):
            got = self._map.get(i)
            if got is None:
                got = self.next_id if self._fresh else i
                self._map[i] = got
            self.next_id = max(self.next_id, got + 1)
            out[j] = got
        return out


def merged_frames(folders: list[Path], *, stats: MergeStats) -> Iterator[FrameEstimates]:
    """Every chunk's frames in order, ids continued and estimates joined (module docstring)."""
    ids, last = IdMap(), None
    recent: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    stats.frames, stats.estimates, stats.unmatched_boundaries = 0, 0, 0
    stats.continued, stats.started = [], []
    handover = read_handover(folders[1]) if len(folders) > 1 else None
    for k, folder in enumerate(folders):
        cont = None
        if k > 0:
            if last is None or handover is None or handover.frame.stamp_ns != last.stamp_ns:
                stats.unmatched_boundaries += 1
                cont = Continuation.none()
            else:
                cont = continuation(last, handover, recent)
            stats.continued.append(len(cont.ids))
        following = read_handover(folders[k + 1]) if k + 1 < len(folders) else None
        wanted = {o.stamp_ns for o in following.overlap} if following is not None else set()
        recent = {}
        ids.start_chunk(cont.ids if cont is not None else None)
        before = ids.next_id
        for est in chunk_frames(folder):
            batch = fuse(est.batch, cont) if cont is not None else est.batch
            batch.ids[:] = ids(batch.ids)
            est = replace(est, batch=batch, track_ids=ids(est.track_ids))
            if est.stamp_ns in wanted:
                recent[est.stamp_ns] = (est.track_ids, est.track_pixels)
            stats.frames += 1
            stats.estimates += len(est)
            last = est
            yield est
        if k > 0:
            stats.started.append(ids.next_id - before)
        handover = following

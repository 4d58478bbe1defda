"""A bag's chunk files into one output bag: the landmarks continued across the chunk boundaries.

At a boundary, chunk ``b`` (processed from ``overlap_s`` before its start) and chunk ``a`` (ending there)
both saw the boundary frame ``F``: ``a`` as its last frame, ``b`` at the end of its overlap (its
handover). A live landmark of ``b`` there **continues** one of ``a`` when their tracks are mutually
nearest, within ``MATCH_PX`` in every view (the same image feature, followed by both: two births of one
feature took their templates through different waves, so their tracks sit a pixel or two apart), and
their estimates are of one point (``agree``: a chi-square test on their difference); tracks without an
estimate yet continue only within ``SAME_PX``. It keeps ``a``'s id; every other landmark of ``b`` gets a
new id, unused so far in the bag.

A continued landmark's estimate at each later frame ``t`` joins both chunks' information, each frame
counted once (the Gaussian approximation of the likelihood about its maximum, Alterman et al. 2017 §4.3;
information adds over independent frames): with ``I = C^-1``,

    I(t) = I_a(F) + I_b(t) - I_b(F),      x(t) = I(t)^-1 (I_a x_a(F) + I_b x_b(t) - I_b x_b(F)),

``a`` at ``F`` as merged, ``b`` at ``F`` its handover (the overlap's frames, which ``a`` has too). The box
keeps ``b``'s shape about the new point, each side scaled by the standard deviation's ratio
``sqrt(C_ii(t) / C_b,ii(t))``; ``n_frames`` adds the same way. Where ``I_b(t) - I_b(F)`` is not positive
semi-definite (``b``'s estimate has moved away from where it was at ``F``, the information is then not
additive), ``b``'s own estimate is kept (its box is honest, only wider). The published rows are those the
pipeline would publish (``published_rows``). Frames are written as ``replay`` writes them (``bag.output_frames.write_frame``).
"""
from __future__ import annotations

import pickle
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..estimation.chi_square import chi2_quantile
from ..estimation.track_accumulator import BATCH_COLUMNS, TrackBatch
from ..pipeline import FrameEstimates, published_rows
from .chunk_task import FRAMES_FILE, HANDOVER_FILE

MATCH_PX = 3.0  # a continued landmark's tracks are this close, in every view, at the boundary frame
SAME_PX = 1.0   # ... and this close where either has no estimate to check the match with
AGREE_P = 0.999  # the two chunks' estimates of a continued landmark agree at this chi-square level
_PSD_TOL = 1e-6  # relative: I_b(t) - I_b(F) counts as positive semi-definite down to this


@dataclass
class MergeStats:
    """What the merge did: frames written, estimates published, landmarks continued and not per boundary."""

    frames: int = 0
    estimates: int = 0
    continued: list[int] | None = None
    started: list[int] | None = None
    unmatched_boundaries: int = 0  # a chunk without a handover frame equal to its predecessor's last


def chunk_frames(folder: Path) -> Iterator[FrameEstimates]:
    """The frames a chunk published, in order."""
    with (folder / FRAMES_FILE).open('rb') as fh:
        while True:
            try:
                yield pickle.load(fh)
            except EOFError:
                return


def read_handover(folder: Path) -> FrameEstimates | None:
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


@dataclass
class _Continuation:
    """The continued landmarks of one chunk: b-id -> a-id, and per continued id with a fusion base
    ``I_a``, ``I_a x_a``, ``n_a`` (of ``a`` at F) and ``I_o``, ``I_o x_o``, ``n_o`` (``b`` at F)."""

    ids: dict[int, int]
    base_ids: np.ndarray          # (K,) b-ids that are fused
    info_a: np.ndarray            # (K, 3, 3)
    vec_a: np.ndarray             # (K, 3)
    n_a: np.ndarray               # (K,)
    info_o: np.ndarray
    vec_o: np.ndarray
    n_o: np.ndarray


def _information(batch: TrackBatch, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``I``, ``I x`` and finite mask of ``batch``'s ``rows``."""
    cov = batch.covariance[rows]
    ok = np.isfinite(cov).all(axis=(1, 2)) & np.isfinite(batch.points[rows]).all(axis=1) & batch.usable[rows]
    info = np.full(cov.shape, np.nan)
    if ok.any():
        info[ok] = np.linalg.inv(cov[ok])
    vec = np.einsum('kij,kj->ki', info, batch.points[rows])
    return info, vec, ok


def continuation(last_a: FrameEstimates, handover: FrameEstimates) -> _Continuation:
    """Which landmarks of ``handover`` (chunk b at F) continue which of ``last_a`` (chunk a at F, merged):
    tracks mutually nearest within ``MATCH_PX`` in every view whose estimates agree (``agree``), or, where
    either has no usable estimate yet, whose pixels agree to ``SAME_PX``."""
    ra, rb = match_tracks(last_a.track_pixels, handover.track_pixels)
    a_rows = {int(i): k for k, i in enumerate(last_a.batch.ids)}
    b_rows = {int(i): k for k, i in enumerate(handover.batch.ids)}
    ids_a, ids_b = last_a.track_ids[ra], handover.track_ids[rb]
    rows_a = np.array([a_rows.get(int(i), -1) for i in ids_a], np.int64)
    rows_b = np.array([b_rows.get(int(i), -1) for i in ids_b], np.int64)
    both = (rows_a >= 0) & (rows_b >= 0)
    info_a, vec_a, ok_a = _information(last_a.batch, rows_a[both])
    info_o, vec_o, ok_o = _information(handover.batch, rows_b[both])
    estimated = np.zeros(len(ra), bool)
    estimated[np.flatnonzero(both)[ok_a & ok_o]] = True
    fused = ok_a & ok_o
    agree_rows = agree(last_a.batch, rows_a[both][fused], handover.batch, rows_b[both][fused])
    accepted = np.zeros(len(ra), bool)
    accepted[np.flatnonzero(both)[fused][agree_rows]] = True
    gap = np.linalg.norm(last_a.track_pixels[ra] - handover.track_pixels[rb], axis=-1).max(axis=-1)
    accepted |= ~estimated & (gap <= SAME_PX)
    ids = {int(b): int(a) for a, b in zip(ids_a[accepted], ids_b[accepted])}
    keep = agree_rows
    sel = np.flatnonzero(fused)[keep]
    return _Continuation(ids, ids_b[both][sel], info_a[sel], vec_a[sel], last_a.batch.n_frames[rows_a[both][sel]],
                         info_o[sel], vec_o[sel], handover.batch.n_frames[rows_b[both][sel]])


def agree(batch_a: TrackBatch, rows_a: np.ndarray, batch_b: TrackBatch, rows_b: np.ndarray) -> np.ndarray:
    """Mask (K,): the estimates of ``rows_a`` and ``rows_b`` are of one point, ``d^2 = r^T (C_a + C_b)^-1 r
    <= chi2_3(AGREE_P)`` with ``r = x_a - x_b`` (the chunks share the overlap's frames, so ``C_a + C_b``
    overstates the difference's covariance: the test keeps more pairs than its level says, never fewer)."""
    r = batch_a.points[rows_a] - batch_b.points[rows_b]
    cov = batch_a.covariance[rows_a] + batch_b.covariance[rows_b]
    if not len(r):
        return np.zeros(0, bool)
    d2 = np.einsum('ki,ki->k', r, np.linalg.solve(cov, r[..., None])[..., 0])
    return np.isfinite(d2) & (d2 <= chi2_quantile(AGREE_P, 3))


def fuse(batch: TrackBatch, cont: _Continuation) -> TrackBatch:
    """``batch`` (chunk b at some frame, its own ids) with its continued landmarks' rows fused (module
    docstring)."""
    out = TrackBatch(**{c.name: getattr(batch, c.name).copy() for c in BATCH_COLUMNS})
    if not len(cont.base_ids) or not len(batch):
        return out
    order = np.argsort(cont.base_ids)
    pos = np.searchsorted(cont.base_ids, batch.ids, sorter=order)
    pos = order[np.minimum(pos, len(order) - 1)]
    rows = np.flatnonzero(cont.base_ids[pos] == batch.ids)
    k = pos[rows]
    info_b, vec_b, ok = _information(batch, rows)
    gained = info_b - cont.info_o[k]
    scale = np.abs(info_b).max(axis=(1, 2), initial=0.0) * _PSD_TOL
    psd = ok & (np.linalg.eigvalsh(np.where(ok[:, None, None], gained, np.eye(3))).min(axis=1) >= -scale)
    rows, k, gained, vec_b = rows[psd], k[psd], gained[psd], vec_b[psd]
    if not len(rows):
        return out
    info = cont.info_a[k] + gained
    cov = np.linalg.inv(info)
    point = np.einsum('kij,kj->ki', cov, cont.vec_a[k] + vec_b - cont.vec_o[k])
    ratio = np.sqrt(np.diagonal(cov, axis1=1, axis2=2) / np.diagonal(batch.covariance[rows], axis1=1, axis2=2))
    out.box_min[rows] = point - (batch.points[rows] - batch.box_min[rows]) * ratio
    out.box_max[rows] = point + (batch.box_max[rows] - batch.points[rows]) * ratio
    out.points[rows], out.covariance[rows] = point, cov
    out.n_frames[rows] = cont.n_a[k] + batch.n_frames[rows] - cont.n_o[k]
    return out


class IdMap:
    """The bag's landmark ids: chunk 0's as they are, a later chunk's continued ones as their predecessor's,
    the others new, unused before in the bag (first come, first numbered)."""

    def __init__(self) -> None:
        self.next_id = 0
        self._map: dict[int, int] = {}

    def start_chunk(self, continued: dict[int, int] | None) -> None:
        self._map = dict(continued or {})
        self._fresh = continued is not None

    def __call__(self, ids: np.ndarray) -> np.ndarray:
        out = np.empty(len(ids), np.int64)
        for j, i in enumerate(ids.tolist()):
            got = self._map.get(i)
            if got is None:
                got = i if not self._fresh else self.next_id
                self._map[i] = got
            self.next_id = max(self.next_id, got + 1)
            out[j] = got
        return out


def merged_frames(folders: list[Path], *, min_frames: int, stats: MergeStats) -> Iterator[FrameEstimates]:
    """Every chunk's frames in order, ids continued and estimates fused (module docstring)."""
    ids, last = IdMap(), None
    stats.continued, stats.started = [], []
    for k, folder in enumerate(folders):
        cont = None
        if k > 0:
            handover = read_handover(folder)
            if last is None or handover is None or handover.stamp_ns != last.stamp_ns:
                stats.unmatched_boundaries += 1
                cont = _Continuation({}, *(np.zeros((0,) + s) for s in ((), (3, 3), (3,), (), (3, 3), (3,), ())))
            else:
                cont = continuation(last, handover)
            stats.continued.append(len(cont.ids))
        ids.start_chunk(cont.ids if cont is not None else None)
        before = ids.next_id
        for est in chunk_frames(folder):
            batch = fuse(est.batch, cont) if cont is not None else est.batch
            batch.ids[:] = ids(batch.ids)
            est = replace(est, batch=batch, published=published_rows(batch, min_frames=min_frames)
                          if cont is not None else est.published, track_ids=ids(est.track_ids))
            stats.frames += 1
            stats.estimates += len(est)
            last = est
            yield est
        if k > 0:
            stats.started.append(ids.next_id - before)

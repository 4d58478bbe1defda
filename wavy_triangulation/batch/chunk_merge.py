"""A bag's chunk files into one output bag, in order, each landmark under an id of its own in the bag.

At a boundary, chunk ``b`` (processed from ``overlap_s`` before its start) and chunk ``a`` (ending there)
both saw the boundary frame ``F``: ``a`` as its last frame, ``b`` at the end of its overlap (its
handover). Chunk 0's landmarks keep their ids; every landmark of a later chunk gets a new id, unused so
far in the bag, and its own estimates: the chunks' estimates are not joined.

Why not: ``b`` re-finds many of ``a``'s landmarks in its overlap (tracks mutually nearest within
``MATCH_PX`` in every view, estimates that agree: ``refound``), but as new births, whose templates were
taken through other waves: each track follows a point a fraction of a pixel from the other's, and a
landmark's point is its own track's. On the 600-frame pool bench scene a 0.1 px disparity between two
births of one feature is 0.0015 of the range, three times the precision after 20 s; joining the two
chunks' information (``I = I_a(F) + I_b(t) - I_b(F)``) put the boxes of the joined landmarks around a
point between the two: 64 % of them held their first birth's true point at the end (95 % unjoined), and
``b``'s own estimates under ``a``'s ids 56 %. A box must hold at every frame, so a landmark the next chunk
re-finds starts a new id there; ``MergeStats.refound`` counts them per boundary (the ids a chunked
replay costs). The published rows are the chunks' own. Frames are written as ``replay`` writes them
(``bag.output_frames.write_frame``).
"""
from __future__ import annotations

import pickle
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..estimation.chi_square import chi2_quantile
from ..estimation.track_accumulator import TrackBatch
from ..pipeline import FrameEstimates
from .chunk_task import FRAMES_FILE, HANDOVER_FILE

MATCH_PX = 3.0  # a re-found landmark's tracks are this close, in every view, at the boundary frame
SAME_PX = 1.0   # ... and this close where either has no estimate to check the match with
AGREE_P = 0.999  # the two chunks' estimates of a re-found landmark agree at this chi-square level


@dataclass
class MergeStats:
    """What the merge did: frames written, estimates published, and per boundary the previous chunk's
    landmarks the next one re-found (``refound``: under new ids) and the ids it started."""

    frames: int = 0
    estimates: int = 0
    refound: list[int] | None = None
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


def refound(last_a: FrameEstimates, handover: FrameEstimates) -> int:
    """How many landmarks of ``handover`` (chunk b at F) are ``last_a``'s (chunk a at F) found again: tracks
    mutually nearest within ``MATCH_PX`` in every view whose estimates agree (``agree``), or, where either
    has no usable estimate yet, whose pixels agree to ``SAME_PX``."""
    ra, rb = match_tracks(last_a.track_pixels, handover.track_pixels)
    a_rows = {int(i): k for k, i in enumerate(last_a.batch.ids)}
    b_rows = {int(i): k for k, i in enumerate(handover.batch.ids)}
    rows_a = np.array([a_rows.get(int(i), -1) for i in last_a.track_ids[ra]], np.int64)
    rows_b = np.array([b_rows.get(int(i), -1) for i in handover.track_ids[rb]], np.int64)
    both = (rows_a >= 0) & (rows_b >= 0)
    usable = np.zeros(len(ra), bool)
    usable[both] = _usable(last_a.batch, rows_a[both]) & _usable(handover.batch, rows_b[both])
    same = np.zeros(len(ra), bool)
    same[usable] = agree(last_a.batch, rows_a[usable], handover.batch, rows_b[usable])
    gap = np.linalg.norm(last_a.track_pixels[ra] - handover.track_pixels[rb], axis=-1).max(axis=-1)
    return int((same | ~usable & (gap <= SAME_PX)).sum())


def _usable(batch: TrackBatch, rows: np.ndarray) -> np.ndarray:
    return (np.isfinite(batch.covariance[rows]).all(axis=(1, 2)) & np.isfinite(batch.points[rows]).all(axis=1)
            & batch.usable[rows])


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


class IdMap:
    """The bag's landmark ids: chunk 0's as they are, every later chunk's new, unused before in the bag
    (first come, first numbered)."""

    def __init__(self) -> None:
        self.next_id = 0
        self._map: dict[int, int] = {}
        self._fresh = False

    def start_chunk(self, *, fresh: bool) -> None:
        self._map, self._fresh = {}, fresh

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
    """Every chunk's frames in order, each later chunk's landmarks under new ids (module docstring)."""
    ids, last = IdMap(), None
    stats.frames, stats.estimates, stats.unmatched_boundaries = 0, 0, 0
    stats.refound, stats.started = [], []
    for k, folder in enumerate(folders):
        if k > 0:
            handover = read_handover(folder)
            if last is None or handover is None or handover.stamp_ns != last.stamp_ns:
                stats.unmatched_boundaries += 1
                stats.refound.append(0)
            else:
                stats.refound.append(refound(last, handover))
        ids.start_chunk(fresh=k > 0)
        before = ids.next_id
        for est in chunk_frames(folder):
            batch = est.batch
            batch.ids[:] = ids(batch.ids)
            est = replace(est, batch=batch, track_ids=ids(est.track_ids))
            stats.frames += 1
            stats.estimates += len(est)
            last = est
            yield est
        if k > 0:
            stats.started.append(ids.next_id - before)

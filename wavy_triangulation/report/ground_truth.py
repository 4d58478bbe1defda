"""Errors of estimates against a simulated bag's ground-truth sidecar.

Each track's true point is the scene point its first left-view pixel saw when the track
was born (``sim.pixel_truth.points_seen`` on the scenario rebuilt from the sidecar);
the relative error of an estimate is ``|A_hat - A| / |A - O|``, ``O`` the rig origin.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..sim.distorted_projection import project_through_surface
from ..sim.pixel_truth import points_seen
from .output_bag import OutputFrames
from .truth_file import GroundTruth, load_truth


@dataclass
class ErrorTable:
    """One row per (frame, track) estimate with a known truth: ``ids``, ``n_frames``,
    ``error_m`` (3D distance), ``relative`` (to the range), ``inside`` (truth in the box),
    ``stamps_ns`` (the frame's stamp)."""

    ids: np.ndarray
    n_frames: np.ndarray
    error_m: np.ndarray
    relative: np.ndarray
    inside: np.ndarray
    stamps_ns: np.ndarray

    def at_frames(self, n: int) -> 'ErrorTable':
        keep = self.n_frames == n
        return ErrorTable(*(a[keep] for a in (self.ids, self.n_frames, self.error_m, self.relative, self.inside,
                                              self.stamps_ns)))


@dataclass
class BirthTruth:
    """Per track (birth order): ``ids``, the true ``points`` (N, 3) its first left-view pixel saw
    (NaN: no target there) and ``right_residual_px`` (N,): the distance of its first right-view
    pixel from where the truth's scene puts that point in the right view (NaN where unknown)."""

    ids: np.ndarray
    points: np.ndarray
    right_residual_px: np.ndarray


def frame_index(truth: GroundTruth, stamp_ns: int) -> int:
    """The simulated frame a left-view stamp belongs to (the simulator renders every view of a frame
    at one instant)."""
    return int(round((stamp_ns - truth.start_ns) * truth.fps / 1e9))


def left_view_points(truth: GroundTruth, stamp_ns: int, pixels: np.ndarray) -> np.ndarray:
    """The scene points (N, 3) the left view's ``pixels`` (N, 2) saw in the frame of ``stamp_ns``
    (NaN: no target there): ``sim.pixel_truth.points_seen`` on the sidecar's scenario."""
    sc = truth.scenario
    f = frame_index(truth, stamp_ns)
    # a moving rig's left camera is where the rig was at that camera's stamp (sim.scenario.frame_cameras)
    return points_seen(sc.frame_cameras(f)[0], sc.surface, sc.frame_time(f), sc.scene_at(f),
                       np.asarray(pixels, dtype=np.float64))


def birth_truth(frames: OutputFrames, truth: GroundTruth) -> BirthTruth:
    """The truth of every track's birth (see :class:`BirthTruth`), from the output's track pixels."""
    if not frames.tracks:
        raise InputError('the output bag has no /wavy_triangulation/track_pixels (replay writes them)')
    sc = truth.scenario
    seen: set[int] = set()
    ids, pts, res = [], [], []
    for stamp in sorted(frames.tracks):
        rows = frames.tracks[stamp]
        new = np.array([int(i) not in seen for i in rows['id']], dtype=bool)
        seen.update(int(i) for i in rows['id'])
        if not new.any():
            continue
        t = sc.frame_time(frame_index(truth, stamp))
        p = left_view_points(truth, stamp, np.stack([rows['u0'][new], rows['v0'][new]], axis=1))
        r = np.full(len(p), np.nan)
        known = np.isfinite(p).all(axis=1)
        if len(sc.cameras) > 1 and known.any():
            right, _ = project_through_surface(sc.frame_cameras(frame_index(truth, stamp))[1], sc.surface, t, p[known])
            tracked = np.stack([rows['u1'][new][known], rows['v1'][new][known]], axis=1).astype(np.float64)
            r[known] = np.linalg.norm(right - tracked, axis=1)
        ids.append(rows['id'][new].astype(np.int64))
        pts.append(p)
        res.append(r)
    if not ids:
        return BirthTruth(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0))
    return BirthTruth(np.concatenate(ids), np.concatenate(pts), np.concatenate(res))


def true_points(frames: OutputFrames, sidecar: str | Path | GroundTruth) -> dict[int, np.ndarray]:
    """Track id -> true 3D point (tracks whose birth pixel sees no target are left out)."""
    truth = sidecar if isinstance(sidecar, GroundTruth) else load_truth(sidecar)
    births = birth_truth(frames, truth)
    return {int(i): p for i, p in zip(births.ids, births.points) if np.isfinite(p).all()}


def rig_origins(truth: GroundTruth, stamps_ns: np.ndarray) -> np.ndarray:
    """The rig origin (N, 3) in the truth's world frame at each stamp's frame (zeros for a rig at rest)."""
    sc = truth.scenario
    frames = np.array([frame_index(truth, int(s)) for s in np.asarray(stamps_ns).reshape(-1)])
    return np.asarray(sc.motion.pose(frames / sc.fps)[1], dtype=np.float64).reshape(-1, 3)


def error_table(frames: OutputFrames, truth: dict[int, np.ndarray], origin: np.ndarray = np.zeros(3),
                ground: GroundTruth | None = None) -> ErrorTable:
    """Every estimate with a known truth (:class:`ErrorTable`); the relative error's range is from
    ``origin``, or with ``ground`` from the rig's origin at each estimate's frame (a moving rig)."""
    rows = [c[np.isin(c['id'], list(truth))] for c in frames.clouds]
    stamps = np.concatenate([np.full(len(r), s, np.int64) for r, s in zip(rows, frames.stamps_ns)]) if rows \
        else np.zeros(0, np.int64)
    est = np.concatenate(rows) if rows else np.zeros(0)
    if not len(est):
        total = sum(len(c) for c in frames.clouds)
        raise InputError(f'the output has no estimates ({len(frames.clouds)} frames) to compare with the truth'
                         if total == 0 else f'none of the output\'s {total} estimates has a known true point '
                         f'(their tracks\' birth pixels see no target of the truth\'s scene)')
    ids = est['id'].astype(np.int64)
    true = np.array([truth[int(i)] for i in ids])
    pts = np.stack([est['x'], est['y'], est['z']], axis=1).astype(np.float64)
    lo = np.stack([est['x_min'], est['y_min'], est['z_min']], axis=1)
    hi = np.stack([est['x_max'], est['y_max'], est['z_max']], axis=1)
    err = np.linalg.norm(pts - true, axis=1)
    if ground is not None:
        origin = rig_origins(ground, stamps)
    rel = err / np.linalg.norm(true - origin, axis=1)
    inside = ((true >= lo) & (true <= hi)).all(axis=1)
    return ErrorTable(ids, est['n_frames'].astype(np.int64), err, rel, inside, stamps)

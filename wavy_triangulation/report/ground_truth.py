"""Errors of estimates against a simulated bag's ground-truth sidecar.

Each track's true point is the scene point its first left-view pixel saw when the track
was born (``sim.pixel_truth.points_seen`` on the scenario rebuilt from the sidecar);
the relative error of an estimate is ``|A_hat - A| / |A - O|``, ``O`` the rig origin.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..sim.pixel_truth import points_seen
from ..sim.scenario import scenario_from_spec
from .output_bag import OutputFrames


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


def true_points(frames: OutputFrames, sidecar: str | Path) -> dict[int, np.ndarray]:
    """Track id -> true 3D point (tracks whose birth pixel sees no target are left out)."""
    truth = json.loads(Path(sidecar).read_text())
    sc = scenario_from_spec(truth['scenario'])
    start, fps = int(truth['start_ns']), float(truth['fps'])
    if not frames.tracks:
        raise ValueError('the output bag has no /wavy_triangulation/track_pixels (replay writes them)')
    seen: dict[int, np.ndarray] = {}
    for stamp in sorted(frames.tracks):
        rows = frames.tracks[stamp]
        new = np.array([int(i) not in seen for i in rows['id']], dtype=bool)
        if not new.any():
            continue
        f = int(round((stamp - start) * fps / 1e9))
        px = np.stack([rows['u0'][new], rows['v0'][new]], axis=1).astype(np.float64)
        pts = points_seen(sc.cameras[0], sc.surface, (stamp - start) / 1e9, sc.scene_at(f), px)
        for i, p in zip(rows['id'][new], pts):
            seen[int(i)] = p
    return {i: p for i, p in seen.items() if np.isfinite(p).all()}


def error_table(frames: OutputFrames, truth: dict[int, np.ndarray], origin: np.ndarray = np.zeros(3)) -> ErrorTable:
    rows = [c[np.isin(c['id'], list(truth))] for c in frames.clouds]
    stamps = np.concatenate([np.full(len(r), s, np.int64) for r, s in zip(rows, frames.stamps_ns)]) if rows \
        else np.zeros(0, np.int64)
    est = np.concatenate(rows) if rows else np.zeros(0)
    if not len(est):
        raise ValueError('no estimate has a known true point')
    ids = est['id'].astype(np.int64)
    true = np.array([truth[int(i)] for i in ids])
    pts = np.stack([est['x'], est['y'], est['z']], axis=1).astype(np.float64)
    lo = np.stack([est['x_min'], est['y_min'], est['z_min']], axis=1)
    hi = np.stack([est['x_max'], est['y_max'], est['z_max']], axis=1)
    err = np.linalg.norm(pts - true, axis=1)
    rel = err / np.linalg.norm(true - origin, axis=1)
    inside = ((true >= lo) & (true <= hi)).all(axis=1)
    return ErrorTable(ids, est['n_frames'].astype(np.int64), err, rel, inside, stamps)

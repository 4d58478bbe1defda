"""Made-up frame estimates for the output tests (test/outputs, test/ros): random but valid."""
from __future__ import annotations

import numpy as np

from wavy_triangulation.pipeline import FrameEstimates


def sample_estimates(n: int, *, seed: int = 0, stamp_ns: int = 1_700_000_001_234_567_891,
                     n_tracks: int | None = None) -> FrameEstimates:
    """``n`` published estimates (distinct ids, boxes around the points) and ``n_tracks`` (default
    ``n + 3``) live tracks with pixels in two views."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1, 2, (n, 3))
    half = rng.uniform(0.001, 0.3, (n, 3))
    est = FrameEstimates.from_arrays(stamp_ns, rng.choice(10_000, n, replace=False), pts, pts - half, pts + half,
                                     np.zeros((n, 3, 3)), rng.integers(1, 50, n))
    est.tracks_alive = n + 3
    k = n + 3 if n_tracks is None else n_tracks
    est.track_ids = rng.choice(20_000, k, replace=False)
    est.track_pixels = rng.uniform(0, 640, (k, 2, 2))
    return est

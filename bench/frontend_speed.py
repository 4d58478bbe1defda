"""Front-end speed per 640x480 stereo pair of the simulated pool, on this machine.

* tracking: 300 live tracks followed in both views (pyramidal LK forward and backward,
  NCC appearance checks) plus the front end's stereo-consistency check of all 300;
  best of several pairs. Target <= 15 ms.
* matching of new points, amortised per frame: one full birth match (features in both
  images, ratio + mutual test, refractive gate, bounded-distortion consistency) divided
  by the front end's matching interval (``FrontEndParams.spawn_every``). Target <= 10 ms.

Run: python bench/frontend_speed.py
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _frontend_scene import pool_frames  # noqa: E402
from _report import emit  # noqa: E402

from wavy_triangulation.estimation.distortion_model import DistortionModel  # noqa: E402
from wavy_triangulation.vision.front_end import FrontEnd, FrontEndParams  # noqa: E402
from wavy_triangulation.vision.lk_tracker import extract_templates, track  # noqa: E402

N_TRACKS = 300


def main() -> None:
    sc, images = pool_frames(40)
    sigma = DistortionModel(covariance=np.diag([3.2 ** 2, 2.4 ** 2]))
    params = FrontEndParams()
    fe = FrontEnd(sc.cameras, [sigma, sigma], params)
    # 300 trackable points per view: strongest corners of the first frame, and their 3D points for the stereo check
    pts = [cv2.goodFeaturesToTrack(images[0, v], N_TRACKS, 0.001, 5).reshape(-1, 2).astype(np.float64)
           for v in range(2)]
    n = min(len(p) for p in pts)
    pts = [p[:n] for p in pts]
    tpl = [extract_templates(images[0, v], pts[v], params.tracker.patch_size) for v in range(2)]
    fe.ids = np.arange(n)
    fe._points = np.tile(np.array([[0.0, 0.0, 1.5]]), (n, 1))
    fe._count = np.ones(n, np.int64)
    times = []
    for f in range(1, 16):
        t0 = time.perf_counter()
        new = [track(images[f - 1, v], images[f, v], pts[v], params.tracker, templates=tpl[v]) for v in range(2)]
        fe._stereo_d2(np.stack([r.points for r in new], axis=1))
        times.append(time.perf_counter() - t0)
        pts = [np.where(r.ok[:, None], r.points, p) for r, p in zip(new, pts)]
    match_times = []
    for f in range(0, 40, 8):
        t0 = time.perf_counter()
        m = fe.matcher.match(images[f, 0], images[f, 1])
        match_times.append(time.perf_counter() - t0)
    tracking_ms = 1e3 * float(np.min(times))
    match_ms = 1e3 * float(np.min(match_times))
    metrics = {'tracking_ms_per_pair': tracking_ms, 'tracking_ms_median': 1e3 * float(np.median(times)),
               'tracks': float(n), 'matching_ms_per_call': match_ms, 'matches_per_call': float(len(m.left)),
               'spawn_every_frames': float(params.spawn_every),
               'matching_ms_amortised': match_ms / params.spawn_every}
    for k, v in metrics.items():
        print(f'{k}: {v:.4g}')
    emit('frontend_speed', metrics, {'tracking_ms_per_pair': (tracking_ms, '<=', 15.0),
                                     'matching_ms_amortised': (metrics['matching_ms_amortised'], '<=', 10.0)})


if __name__ == '__main__':
    main()

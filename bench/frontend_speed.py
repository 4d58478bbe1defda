"""Front-end speed per 640x480 stereo pair of the simulated pool, on this machine.

* tracking: 300 live tracks (Shi-Tomasi corners of the left image, their true 3D points
  and true right pixels from the ray tracer, seeded with ``FrontEnd.add_tracks``)
  followed by ``FrontEnd.process`` with births switched off: pyramidal LK forward and
  backward in both views (one thread per view), NCC appearance checks and the
  stereo-consistency check. The front end's own per-frame timings over 15 frames, in the
  least disturbed of 3 runs: the target (<= 15 ms) is on the median; best and mean (which includes the refresh of the
  tracks' 3D points every ``refine_every`` frames) are printed too.
* matching of new points, amortised per frame: the default front end run over 40 frames,
  total time spent in birth matching (features, ratio + mutual test, refractive gate,
  bounded-distortion consistency) divided by the frames. Target <= 10 ms.

Run: python bench/frontend_speed.py
"""
from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _frontend_scene import pool_frames  # noqa: E402
from _report import emit  # noqa: E402

from wavy_triangulation.estimation.distortion_model import DistortionModel  # noqa: E402
from wavy_triangulation.sim.distorted_projection import project_through_surface  # noqa: E402
from wavy_triangulation.sim.pixel_truth import points_seen  # noqa: E402
from wavy_triangulation.vision.front_end import FrontEnd, FrontEndParams  # noqa: E402

N_TRACKS = 300
SIGMA = DistortionModel(covariance=np.diag([3.2 ** 2, 2.4 ** 2]))


def tracking(sc, images: np.ndarray) -> tuple[list[float], list[int]]:
    t = sc.frame_time(0)
    corners = cv2.goodFeaturesToTrack(images[0, 0], 3 * N_TRACKS, 0.001, 5).reshape(-1, 2).astype(np.float64)
    pts = points_seen(sc.cameras[0], sc.surface, t, sc.scene_at(0), corners)
    right, ok = project_through_surface(sc.cameras[1], sc.surface, t, pts)
    keep = np.nonzero(np.isfinite(pts).all(axis=1) & ok)[0][:N_TRACKS]
    fe = FrontEnd(sc.cameras, [SIGMA, SIGMA], FrontEndParams(spawn_every=10_000, respawn_below=0.0))
    fe.add_tracks(list(images[0]), np.stack([corners[keep], right[keep]], axis=1), pts[keep])
    times, alive = [], []
    for f in range(1, 16):
        out = fe.process(list(images[f]))
        times.append(out.timings_ms['tracking'] + out.timings_ms['stereo'])
        alive.append(len(out.ids))
    return times, alive


def matching(sc, images: np.ndarray) -> tuple[float, int, float]:
    fe = FrontEnd(sc.cameras, [SIGMA, SIGMA])
    spent, calls, alive = 0.0, 0, []
    for f in range(len(images)):
        out = fe.process(list(images[f]))
        spent += out.timings_ms.get('matching', 0.0)
        calls += out.timings_ms.get('matching', 0.0) > 1.0  # a matcher run, not the bookkeeping
        alive.append(len(out.ids))
    return spent / len(images), calls, float(np.mean(alive))


def main() -> None:
    sc, images = pool_frames(40)
    runs = [tracking(sc, images) for _ in range(3)]  # the shared machine: the least disturbed of 3 runs
    times, alive = min(runs, key=lambda r: float(np.median(r[0])))
    per_frame, calls, mean_alive = matching(sc, images)
    metrics = {'tracking_ms_per_pair': float(np.median(times)), 'tracking_ms_best': float(np.min(times)),
               'tracking_ms_mean': float(np.mean(times)),
               'tracks_min': float(min(alive)), 'tracks_mean': float(np.mean(alive)),
               'matching_ms_amortised': per_frame, 'matching_calls_in_40_frames': float(calls),
               'tracks_alive_default_front_end': mean_alive}
    for k, v in metrics.items():
        print(f'{k}: {v:.4g}')
    emit('frontend_speed', metrics, {'tracking_ms_per_pair': (metrics['tracking_ms_per_pair'], '<=', 15.0),
                                     'matching_ms_amortised': (per_frame, '<=', 10.0)})


if __name__ == '__main__':
    main()

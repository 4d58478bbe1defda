"""End to end on the shipped pool bag: accuracy against truth and the Cramér–Rao bound, speed.

``wavy-triangulation replay bags/pool`` (30 frames, paper-like waves: 2.5 m/s wind, 2 cm peak
to peak), then against the bag's ground truth (``report.ground_truth``: each track's true
point is what its birth pixel saw):
* median relative 3D error of the estimates after 16 frames (target <= 2.5 %);
* the same median predicted by the Cramér–Rao bound for this bag: per track
  ``C = VIF(16) / 16 * (sum_v J_v^T Sigma_v^-1 J_v)^-1`` at the true point, ``Sigma_v`` and
  the autocorrelation (through ``VIF``) measured from the bag's own true distortions
  (sidecar: exact distorted minus flat pixels), the median of ``|e|``, ``e ~ N(0, C)``,
  over the tracks; target: measured / predicted <= 1.3;
* box coverage over every published estimate (target >= 90 %);
* per-frame pinhole stereo that ignores refraction (lens only, no port, no water; midpoint of
  the two rays) on the same tracks' pixels in the same frames: its median relative error
  divided by ours after 16 frames (target >= 5). (Port and water surface are parallel flat
  interfaces, so their bending of directions cancels and the pinhole's error is mostly the
  waves' per-frame jitter plus the slab offset);
* replay throughput in stereo pairs/s (wall time of the replay itself, best of 3) and the live
  tracks per frame (target >= 60 pairs/s with >= 200 tracks);
* live latency from image stamp to PointCloud2 publish at 30 Hz, p95 (``bench/live_latency.py``
  run in its own process; target <= 50 ms), with the images published raw as a camera driver
  does, and (``_compressed``) as the bag's png CompressedImages.

Run: python bench/end_to_end.py   (writes bench/out/end_to_end/ report plots)
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _crlb import crlb_median_error, measured_statistics  # noqa: E402
from _report import emit  # noqa: E402

from wavy_triangulation.cli import main as cli  # noqa: E402
from wavy_triangulation.estimation.autocorrelation import variance_inflation  # noqa: E402
from wavy_triangulation.report.ground_truth import error_table, true_points  # noqa: E402
from wavy_triangulation.report.output_bag import read_output_bag  # noqa: E402
from wavy_triangulation.sim.scenario import scenario_from_spec  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BAG, PARAMS = REPO / 'bags' / 'pool', REPO / 'config' / 'pool_rig.yaml'
OUT = REPO / 'bench' / 'out' / 'end_to_end'
N = 16


def replay() -> tuple[float, Path]:
    best, out = np.inf, OUT / 'replay'
    for _ in range(3):
        t0 = time.perf_counter()
        assert cli(['replay', str(BAG), '--params', str(PARAMS), '--output', str(out), '--quiet', '--overwrite']) == 0
        best = min(best, time.perf_counter() - t0)
    return best, out


def pinhole_errors(sc, frames, truth_pts: dict[int, np.ndarray],  # type: ignore[no-untyped-def]
                   pairs: set[tuple[int, int]]) -> np.ndarray:
    """Relative errors of per-frame pinhole stereo (no refraction) at the (stamp, track id) ``pairs``."""
    rel = []
    for stamp, rows in frames.tracks.items():
        keep = np.array([int(i) in truth_pts and (stamp, int(i)) in pairs for i in rows['id']], bool)
        if not keep.any():
            continue
        o, d = [], []
        for v, cam in enumerate(sc.cameras[:2]):
            px = np.stack([rows[f'u{v}'][keep], rows[f'v{v}'][keep]], axis=1).astype(float)
            ray = cam.lens.pixel_to_ray(px)
            d.append(ray @ cam.R_rig_cam.T)
            o.append(np.broadcast_to(cam.t_rig_cam, d[-1].shape))
        # midpoint of the closest approach of the two lines
        w = o[0] - o[1]
        a, b, c = (d[0] * d[0]).sum(1), (d[0] * d[1]).sum(1), (d[1] * d[1]).sum(1)
        dd, e = (d[0] * w).sum(1), (d[1] * w).sum(1)
        den = a * c - b * b
        s, t = (b * e - c * dd) / den, (a * e - b * dd) / den
        x = 0.5 * (o[0] + s[:, None] * d[0] + o[1] + t[:, None] * d[1])
        true = np.array([truth_pts[int(i)] for i in rows['id'][keep]])
        rel.append(np.linalg.norm(x - true, axis=1) / np.linalg.norm(true, axis=1))
    return np.concatenate(rel)


def main() -> None:
    seconds, out = replay()
    frames = read_output_bag(out)
    truth = json.loads((BAG / 'ground_truth.json').read_text())
    sc = scenario_from_spec(truth['scenario'])
    truth_pts = true_points(frames, BAG / 'ground_truth.json')
    table = error_table(frames, truth_pts)
    at = table.at_frames(N)
    sigma, rho = measured_statistics(truth)
    ids = at.ids
    pred = crlb_median_error(sc, np.array([truth_pts[int(i)] for i in ids]), sigma, rho, N)
    ranges = np.linalg.norm(np.array([truth_pts[int(i)] for i in ids]), axis=1)
    ours = float(np.median(at.relative))
    crlb = float(np.median(pred / ranges))
    # the same tracks at the same frames as our estimates after 16 frames
    pinhole = float(np.median(pinhole_errors(sc, frames, truth_pts, set(zip(at.stamps_ns.tolist(), ids.tolist())))))
    pinhole_all = float(np.median(pinhole_errors(sc, frames, truth_pts, set(zip(table.stamps_ns.tolist(),
                                                                                table.ids.tolist())))))
    alive = np.mean([len(t) for t in frames.tracks.values()])
    cli(['report', str(out), '--truth', str(BAG / 'ground_truth.json'), '--output', str(OUT / 'report')])
    metrics = {'median_relative_error_at_16': ours, 'crlb_median_relative_error_at_16': crlb,
               'error_over_crlb': ours / crlb, 'box_coverage': float(table.inside.mean()),
               'box_coverage_at_16': float(at.inside.mean()), 'estimates_at_16': float(len(ids)),
               'pinhole_median_relative_error': pinhole, 'pinhole_over_ours': pinhole / ours,
               'pinhole_median_relative_error_all_frames': pinhole_all,
               'replay_pairs_per_s': len(frames.clouds) / seconds, 'tracks_per_frame': float(alive),
               'sigma_px_left_x': float(np.sqrt(sigma[0, 0, 0])), 'lag1': float(rho[1]),
               'vif_16': float(variance_inflation(rho, N))}
    for suffix, flags in (('', []), ('_compressed', ['--compressed'])):  # raw images as a driver sends, png
        live = subprocess.run([sys.executable, str(Path(__file__).with_name('live_latency.py')), *flags],
                              capture_output=True, text=True, timeout=120)
        try:
            live_metrics = json.loads(live.stdout.strip().splitlines()[-1])['metrics']
        except (IndexError, KeyError, ValueError):
            live_metrics = {}
        metrics['live_latency_p50_ms' + suffix] = live_metrics.get('latency_p50_ms') or float('nan')
        metrics['live_latency_p95_ms' + suffix] = live_metrics.get('latency_p95_ms') or float('nan')
        metrics['live_frames_processed_of_360' + suffix] = live_metrics.get('frames_processed') or float('nan')
    for k, v in metrics.items():
        print(f'{k}: {v:.4g}')
    emit('end_to_end', metrics, {
        'live_latency_p95_ms': (metrics['live_latency_p95_ms'], '<=', 50.0),
        'median_relative_error_at_16': (ours, '<=', 0.025), 'error_over_crlb': (ours / crlb, '<=', 1.3),
        'box_coverage': (metrics['box_coverage'], '>=', 0.90), 'pinhole_over_ours': (pinhole / ours, '>=', 5.0),
        'replay_pairs_per_s': (metrics['replay_pairs_per_s'], '>=', 60.0),
        'tracks_per_frame': (alive, '>=', 200.0)})


if __name__ == '__main__':
    main()

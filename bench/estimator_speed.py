"""Track-update throughput of Algorithm 1, Algorithm 2 and the continuous estimator, in one run.

One *track update* = one new stereo frame for one track, including the
refreshed estimate and its uncertainty box. Data: 500 random airborne points of
the pool rig (2 cameras, 27.5 cm baseline, 15 cm deep, f = 800 px), observed
over WARMUP + TIMED = 5 + 30 frames with independent Gaussian distortion
sigma = 5 px (``synthetic_tracks.make_tracks``).

* continuous (``TrackAccumulator``): all 500 tracks, one ``update`` call per
  frame returns the refreshed points and boxes of the 500 tracks; the 30 timed
  frames (after 5 warm-up frames) are run ``REPEATS`` times from copies of the
  warmed-up state, best time kept.
* Algorithm 2 (``ImagePlaneLUT``): per track and frame ``accumulate`` (one pass
  over the voxel LUT) + ``estimate_from`` (arg-min, sub-voxel fit, box). Run on
  a SUBSET of A2_TRACKS tracks over the same 5 + 30 frames (the per-update cost
  does not depend on the number of tracks: every track has its own volume).
* Algorithm 1 (``VoxelLikelihood``): per track and frame ``accumulate`` (the
  back-projected PDF samples marched through the voxels) + ``estimate_from``.
  Slow: timed on a SUBSET of A1_TRACKS tracks x A1_FRAMES frames (its cost per
  update does not depend on how many frames came before), reported per update.

Both grid algorithms use the paper's 2 cm voxels over the volume
x in [-0.6, 0.6], y in [-0.45, 0.45], z in [0.7, 2.1] m (1.2 x 0.9 x 1.4 m,
60 x 45 x 70 = 189 000 voxels) around the points (drawn with a 0.1 m margin).

For information only, the continuous rate is also measured over the next 30
frames (tracks 35-64 frames old), where estimates no longer move by
centimetres and relinearisation is rare.

Accuracy on the timed data is reported for each (RMSE against the truth,
box coverage, usable share), next to the continuous estimator's on the same
tracks and frame counts, so nobody compares a fast wrong answer.

Run: python bench/estimator_speed.py
"""
from __future__ import annotations

import copy
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import best_time, emit  # noqa: E402

from wavy_triangulation.estimation.continuous_ml import ContinuousConfig, estimate_tracks  # noqa: E402
from wavy_triangulation.estimation.distortion_model import DistortionModel  # noqa: E402
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points  # noqa: E402
from wavy_triangulation.estimation.track_accumulator import AccumulatorConfig, TrackAccumulator  # noqa: E402

N_TRACKS = 500
WARMUP = 5
TIMED = 30
REPEATS = 5
A2_TRACKS = 50
A1_TRACKS = 8
A1_FRAMES = 4
SIGMA_PX = 5.0
TAU = 0.01
VOXEL = 0.02
GRID_LOWER = np.array([-0.6, -0.45, 0.7])
GRID_UPPER = np.array([0.6, 0.45, 2.1])
MARGIN = 0.1
LATE = 30  # informational: a second window of continuous updates on older tracks


def progress(msg: str) -> None:
    print(f'\r[estimator_speed] {msg:70s}', end='', file=sys.stderr, flush=True)


def done() -> None:
    print(file=sys.stderr)


def inner_points(rng: np.random.Generator, cams, n: int) -> np.ndarray:
    """Random points visible in both views and at least MARGIN inside the voxel volume."""
    out = []
    while sum(len(o) for o in out) < n:
        cand = random_points(rng, cams, 4 * n, heights=(GRID_LOWER[2] + MARGIN, GRID_UPPER[2] - MARGIN))
        ok = np.all((cand >= GRID_LOWER + MARGIN) & (cand <= GRID_UPPER - MARGIN), axis=1)
        out.append(cand[ok])
    return np.concatenate(out)[:n]


def crlb_rmse(cams, models, points: np.ndarray, n_frames: int) -> float:
    """sqrt(mean tr F^-1) with F = n sum_views J^T Sigma^-1 J at the truth."""
    info = np.zeros((len(points), 3, 3))
    for cam, model in zip(cams, models):
        jac = cam.project(points, jacobian=True).jacobian
        info += np.einsum('tai,ab,tbj->tij', jac, model.precision, jac)
    return float(np.sqrt(np.mean(np.trace(np.linalg.inv(n_frames * info), axis1=1, axis2=2))))


def summary(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, usable: np.ndarray, truth: np.ndarray
            ) -> dict[str, float]:
    err2 = np.sum((points - truth) ** 2, axis=-1)
    ok = usable & np.isfinite(err2)
    inside = np.all((truth >= lo) & (truth <= hi), axis=-1) & usable
    return {'rmse_m': float(np.sqrt(np.mean(err2[ok]))) if ok.any() else float('nan'),
            'coverage': float(np.mean(inside)), 'usable': float(np.mean(usable))}


def from_estimates(est, truth: np.ndarray) -> dict[str, float]:
    return summary(np.array([e.point for e in est]), np.array([e.box_min for e in est]),
                   np.array([e.box_max for e in est]), np.array([e.usable for e in est]), truth)


def continuous(cams, models, tracks) -> tuple[dict[str, float], dict[str, object]]:
    ids = np.arange(N_TRACKS)
    progress('continuous: warm-up')
    warm = TrackAccumulator(cams, models, AccumulatorConfig(tau=TAU))
    history = []
    for f in range(WARMUP):
        history.append(warm.update(ids, tracks.pixels[:, f]))
    states = [copy.deepcopy(warm) for _ in range(REPEATS)]
    runs: list[list] = []

    def timed() -> None:
        acc = states[len(runs)]
        out = []
        for f in range(WARMUP, WARMUP + TIMED):
            out.append(acc.update(ids, tracks.pixels[:, f]))
        runs.append(out)

    progress(f'continuous: {REPEATS} x {TIMED} frames of {N_TRACKS} tracks')
    t = best_time(timed, repeats=REPEATS)
    done()
    history += runs[0]
    # per-call spread (relinearisation / correlation refresh frames are slower)
    acc = copy.deepcopy(warm)
    per_call = []
    for f in range(WARMUP, WARMUP + TIMED):
        t0 = time.perf_counter()
        acc.update(ids, tracks.pixels[:, f])
        per_call.append(time.perf_counter() - t0)
    last = history[-1]
    rate = N_TRACKS * TIMED / t
    # informational: the next LATE frames (tracks 35+ frames old, estimates no longer moving by cm)
    late_start = [copy.deepcopy(acc) for _ in range(REPEATS)]
    late_runs: list[int] = []

    def timed_late() -> None:
        a = late_start[len(late_runs)]
        for f in range(WARMUP + TIMED, WARMUP + TIMED + LATE):
            a.update(ids, tracks.pixels[:, f])
        late_runs.append(1)

    t_late = best_time(timed_late, repeats=REPEATS)
    return {'rate': rate, 'per_update_us': 1e6 / rate, 'call_ms_median': 1e3 * float(np.median(per_call)),
            'call_ms_max': 1e3 * float(np.max(per_call)), 'late_rate': N_TRACKS * LATE / t_late,
            'per_call_ms': [1e3 * v for v in per_call]}, {'history': history, 'last': last}


def algorithm2(cams, models, tracks, grid) -> tuple[dict[str, float], dict[int, list]]:
    from wavy_triangulation.estimation.image_plane_lut import ImagePlaneLUT
    progress('Algorithm 2: building the LUT')
    t0 = time.perf_counter()
    lut = ImagePlaneLUT(cams, grid)
    t_build = time.perf_counter() - t0
    volumes = [None] * A2_TRACKS
    estimates: dict[int, list] = {f: [] for f in range(WARMUP + TIMED)}
    for f in range(WARMUP):
        progress(f'Algorithm 2: warm-up frame {f + 1}/{WARMUP}')
        for k in range(A2_TRACKS):
            volumes[k] = lut.accumulate(volumes[k], tracks.pixels[k, f], models)
            estimates[f].append(lut.estimate_from(volumes[k], tau=TAU))
    parts = {'accumulate': 0.0, 'estimate': 0.0}

    def timed() -> None:
        for f in range(WARMUP, WARMUP + TIMED):
            progress(f'Algorithm 2: frame {f - WARMUP + 1}/{TIMED} of {A2_TRACKS} tracks')
            for k in range(A2_TRACKS):
                t1 = time.perf_counter()
                volumes[k] = lut.accumulate(volumes[k], tracks.pixels[k, f], models)
                t2 = time.perf_counter()
                estimates[f].append(lut.estimate_from(volumes[k], tau=TAU))
                parts['accumulate'] += t2 - t1
                parts['estimate'] += time.perf_counter() - t2

    t = best_time(timed, repeats=1)  # stateful: one pass of A2_TRACKS x TIMED updates
    done()
    n = A2_TRACKS * TIMED
    return {'rate': n / t, 'per_update_ms': 1e3 * t / n, 'accumulate_ms': 1e3 * parts['accumulate'] / n,
            'estimate_ms': 1e3 * parts['estimate'] / n, 'lut_build_s': t_build,
            'lut_mb': (lut.flat.nbytes + lut.visible.nbytes) / 2 ** 20,
            'volume_mb': grid.size * 8 / 2 ** 20}, estimates


def algorithm1(cams, models, tracks, grid) -> tuple[dict[str, float], list]:
    from wavy_triangulation.estimation.voxel_likelihood import VoxelLikelihood
    vl = VoxelLikelihood(cams, grid)
    progress('Algorithm 1: warm-up update')
    vl.estimate_from(vl.accumulate(None, tracks.pixels[A1_TRACKS, 0], models), tau=TAU)  # first-call costs
    volumes = [None] * A1_TRACKS
    estimates: list = [None] * A1_TRACKS
    parts = {'accumulate': 0.0, 'estimate': 0.0}

    def timed() -> None:
        for f in range(A1_FRAMES):
            for k in range(A1_TRACKS):
                progress(f'Algorithm 1: frame {f + 1}/{A1_FRAMES}, track {k + 1}/{A1_TRACKS}')
                t1 = time.perf_counter()
                volumes[k] = vl.accumulate(volumes[k], tracks.pixels[k, f], models)
                t2 = time.perf_counter()
                estimates[k] = vl.estimate_from(volumes[k], tau=TAU)
                parts['accumulate'] += t2 - t1
                parts['estimate'] += time.perf_counter() - t2

    t = best_time(timed, repeats=1)
    done()
    n = A1_TRACKS * A1_FRAMES
    samples = sum(len(vl.samples(m)[0]) for m in models) / len(models)
    return {'rate': n / t, 'per_update_ms': 1e3 * t / n, 'accumulate_ms': 1e3 * parts['accumulate'] / n,
            'estimate_ms': 1e3 * parts['estimate'] / n, 'samples_per_view': samples}, estimates


def max_diff_mm(points: np.ndarray, usable: np.ndarray, est) -> float:
    """Largest distance (mm) between two estimators' points over the tracks both call usable."""
    both = usable & np.array([e.usable for e in est])
    if not both.any():
        return float('nan')
    return 1e3 * float(np.max(np.linalg.norm(points[both] - np.array([e.point for e in est])[both], axis=-1)))


def main() -> None:
    t_start = time.perf_counter()
    rng = np.random.default_rng(20171215)
    cams = pool_rig()
    models = [DistortionModel.isotropic(SIGMA_PX)] * len(cams)
    from wavy_triangulation.estimation.voxel_grid import VoxelGrid
    grid = VoxelGrid(GRID_LOWER, GRID_UPPER, VOXEL)
    truth = inner_points(rng, cams, N_TRACKS)
    tracks = make_tracks(rng, cams, truth, WARMUP + TIMED + LATE, models)
    n_all = WARMUP + TIMED

    cont, cstate = continuous(cams, models, tracks)
    a2, a2_est = algorithm2(cams, models, tracks, grid)
    a1, a1_est = algorithm1(cams, models, tracks, grid)

    # ---- accuracy on the timed data
    last = cstate['last']
    acc_all = summary(last.points, last.box_min, last.box_max, last.usable, truth)
    batch = estimate_tracks(cams, models, tracks.pixels[:, :n_all], ContinuousConfig(tau=TAU))
    batch_all = from_estimates(batch, truth)
    online_vs_batch_mm = max_diff_mm(last.points, last.usable, batch)
    crlb_all = crlb_rmse(cams, models, truth, n_all)
    sub2 = slice(0, A2_TRACKS)
    a2_acc = from_estimates(a2_est[n_all - 1], truth[sub2])
    cont_sub2 = summary(last.points[sub2], last.box_min[sub2], last.box_max[sub2], last.usable[sub2], truth[sub2])
    sub1 = slice(0, A1_TRACKS)
    a1_acc = from_estimates(a1_est, truth[sub1])
    a2_at_a1 = from_estimates(a2_est[A1_FRAMES - 1][:A1_TRACKS], truth[sub1])
    hist = cstate['history'][A1_FRAMES - 1]
    cont_at_a1 = summary(hist.points[sub1], hist.box_min[sub1], hist.box_max[sub1], hist.usable[sub1], truth[sub1])
    a1_vs_cont_mm = max_diff_mm(hist.points[sub1], hist.usable[sub1], a1_est)
    a2_vs_cont_mm = max_diff_mm(last.points[sub2], last.usable[sub2], a2_est[n_all - 1])
    a1_vs_a2_mm = max_diff_mm(np.array([e.point for e in a2_est[A1_FRAMES - 1][:A1_TRACKS]]),
                              np.array([e.usable for e in a2_est[A1_FRAMES - 1][:A1_TRACKS]]), a1_est)

    print(f'pool rig, sigma = {SIGMA_PX} px independent Gaussian, tau = {TAU}; grid {VOXEL * 100:g} cm voxels over '
          f'{" x ".join(f"{v:.2f}" for v in GRID_UPPER - GRID_LOWER)} m = {grid.shape} = {grid.size} voxels')
    print(f'continuous (TrackAccumulator): {N_TRACKS} tracks x {TIMED} frames after {WARMUP} warm-up, best of '
          f'{REPEATS}: {cont["rate"]:,.0f} track-updates/s ({cont["per_update_us"]:.2f} us/update; per update call '
          f'of {N_TRACKS} tracks median {cont["call_ms_median"]:.2f} ms, max {cont["call_ms_max"]:.2f} ms)')
    print('  per update call, ms: ' + ' '.join(f'{v:.1f}' for v in cont['per_call_ms']))
    print(f'  (information) the next {LATE} frames, tracks {n_all}+ frames old: {cont["late_rate"]:,.0f} '
          f'track-updates/s')
    print(f'Algorithm 2 (ImagePlaneLUT), SUBSET {A2_TRACKS} tracks x {TIMED} frames after {WARMUP} warm-up: '
          f'{a2["rate"]:,.1f} track-updates/s ({a2["per_update_ms"]:.2f} ms/update = accumulate '
          f'{a2["accumulate_ms"]:.2f} + estimate {a2["estimate_ms"]:.2f}); LUT build {a2["lut_build_s"]:.2f} s, '
          f'LUT {a2["lut_mb"]:.0f} MB, {a2["volume_mb"]:.1f} MB per track volume '
          f'({N_TRACKS} tracks: {N_TRACKS * a2["volume_mb"]:.0f} MB)')
    print(f'Algorithm 1 (VoxelLikelihood), SUBSET {A1_TRACKS} tracks x {A1_FRAMES} frames: {a1["rate"]:.2f} '
          f'track-updates/s ({a1["per_update_ms"]:.0f} ms/update = accumulate {a1["accumulate_ms"]:.0f} + estimate '
          f'{a1["estimate_ms"]:.1f}; {a1["samples_per_view"]:.0f} PDF samples per view)')
    print(f'continuous / Algorithm 1 = {cont["rate"] / a1["rate"]:,.0f}; continuous / Algorithm 2 = '
          f'{cont["rate"] / a2["rate"]:,.0f}; Algorithm 2 / Algorithm 1 = {a2["rate"] / a1["rate"]:,.1f}')
    print('accuracy on the timed data (RMSE of usable estimates, box coverage, usable share):')
    rows = [
        (f'continuous online, {N_TRACKS} tracks, {n_all} frames', acc_all),
        (f'continuous batch,  {N_TRACKS} tracks, {n_all} frames', batch_all),
        (f'Algorithm 2,       {A2_TRACKS} tracks, {n_all} frames', a2_acc),
        (f'continuous online, same {A2_TRACKS} tracks', cont_sub2),
        (f'Algorithm 1,       {A1_TRACKS} tracks, {A1_FRAMES} frames', a1_acc),
        (f'Algorithm 2,       same {A1_TRACKS} tracks, {A1_FRAMES} frames', a2_at_a1),
        (f'continuous online, same {A1_TRACKS} tracks, {A1_FRAMES} frames', cont_at_a1),
    ]
    for name, r in rows:
        print(f'  {name:48s} RMSE {r["rmse_m"] * 1e3:7.2f} mm  coverage {r["coverage"]:.3f}  usable {r["usable"]:.3f}')
    print(f'  CRLB for the {N_TRACKS} points at {n_all} frames: {crlb_all * 1e3:.2f} mm; online vs batch max '
          f'difference {online_vs_batch_mm:.3f} mm; max |A2 - continuous| {a2_vs_cont_mm:.2f} mm, '
          f'max |A1 - continuous| {a1_vs_cont_mm:.2f} mm, max |A1 - A2| {a1_vs_a2_mm:.2f} mm (tracks both call '
          f'usable)')
    print(f'wall time {time.perf_counter() - t_start:.1f} s')

    metrics = {
        'continuous_track_updates_per_s': cont['rate'],
        'continuous_update_call_ms_median': cont['call_ms_median'],
        'continuous_update_call_ms_max': cont['call_ms_max'],
        'continuous_track_updates_per_s_late_frames': cont['late_rate'],
        'algorithm2_track_updates_per_s': a2['rate'],
        'algorithm2_ms_per_update': a2['per_update_ms'],
        'algorithm2_accumulate_ms': a2['accumulate_ms'],
        'algorithm2_estimate_ms': a2['estimate_ms'],
        'algorithm2_lut_build_s': a2['lut_build_s'],
        'algorithm1_track_updates_per_s': a1['rate'],
        'algorithm1_ms_per_update': a1['per_update_ms'],
        'algorithm1_accumulate_ms': a1['accumulate_ms'],
        'algorithm1_estimate_ms': a1['estimate_ms'],
        'continuous_over_algorithm1': cont['rate'] / a1['rate'],
        'continuous_over_algorithm2': cont['rate'] / a2['rate'],
        'algorithm2_over_algorithm1': a2['rate'] / a1['rate'],
        'grid_voxels': grid.size,
        'n_tracks': N_TRACKS, 'timed_frames': TIMED, 'algorithm2_tracks': A2_TRACKS,
        'algorithm1_tracks': A1_TRACKS, 'algorithm1_frames': A1_FRAMES,
        'continuous_rmse_m': acc_all['rmse_m'], 'continuous_coverage': acc_all['coverage'],
        'continuous_usable': acc_all['usable'], 'continuous_batch_rmse_m': batch_all['rmse_m'],
        'continuous_online_vs_batch_max_mm': online_vs_batch_mm, 'crlb_rmse_m': crlb_all,
        'algorithm2_rmse_m': a2_acc['rmse_m'], 'algorithm2_coverage': a2_acc['coverage'],
        'algorithm2_usable': a2_acc['usable'], 'continuous_rmse_m_on_algorithm2_tracks': cont_sub2['rmse_m'],
        'algorithm2_vs_continuous_max_mm': a2_vs_cont_mm,
        'algorithm1_rmse_m': a1_acc['rmse_m'], 'algorithm1_coverage': a1_acc['coverage'],
        'algorithm1_usable': a1_acc['usable'], 'continuous_rmse_m_on_algorithm1_tracks': cont_at_a1['rmse_m'],
        'algorithm2_rmse_m_on_algorithm1_tracks': a2_at_a1['rmse_m'],
        'algorithm1_vs_continuous_max_mm': a1_vs_cont_mm,
        'algorithm1_vs_algorithm2_max_mm': a1_vs_a2_mm,
    }
    emit('estimator_speed', metrics, {
        'continuous_over_algorithm1': (metrics['continuous_over_algorithm1'], '>=', 100.0),
        'continuous_track_updates_per_s': (metrics['continuous_track_updates_per_s'], '>=', 100_000.0),
    })


if __name__ == '__main__':
    main()

"""Front-end accuracy on simulated pool frames against the simulator's exact truth, and on real video.

Simulated (``pool`` scenario, 40 frames rendered at 2x2 supersampling with 1 % noise, cached
in bench/out/cache):
* match precision: births whose two pixels see the same 3D target point within 2 cm
  (``sim.pixel_truth``), for the full matcher (ratio + mutual + refractive gate + bounded
  distortion) and for plain SIFT + ratio test (the paper's Fig. 4 baseline), with matches
  per pair;
* tracking error: each live track's pixel against the true distorted pixel of the point it
  was born on (``sim.distorted_projection``), median and 95th percentile;
* loss detection: every 5 frames a tenth of the live tracks are made to jump 10-20 px in
  one view (what a silent LK failure does); the share aborted within 2 frames, and the share
  aborted or back within 2 px of their true pixel in every view by then (the front end's
  template search where a lost track must be, ``FrontEndParams.rescue``, may put one back).
Real (``../shared/external/through_water``): track survival and forward-backward error on
the CMU sequences (``vision.through_water``, the front end's tracker settings); on the
checkerboard the corner tracks must survive half the sequence with a median
forward-backward error under 1 px.

Run: python bench/frontend_accuracy.py   (writes bench/out/frontend_accuracy.png)
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _frontend_scene import pool_frames  # noqa: E402
from _report import emit  # noqa: E402

from wavy_triangulation.estimation.distortion_model import DistortionModel  # noqa: E402
from wavy_triangulation.sim.distorted_projection import project_through_surface  # noqa: E402
from wavy_triangulation.sim.pixel_truth import points_seen  # noqa: E402
from wavy_triangulation.vision.feature_matching import sift_ratio_matches  # noqa: E402
from wavy_triangulation.vision.front_end import FrontEnd, FrontEndParams  # noqa: E402

FRAMES = 40
JUMP_FRAMES = (5, 10, 15, 20, 25, 30, 35)
# Sigma_x of the pool waves as learn-distortion finds it on bags/static (px^2)
SIGMA = DistortionModel(covariance=np.diag([3.2 ** 2, 2.4 ** 2]), kind='mixture')
EXTERNAL = Path(__file__).resolve().parents[1].parent / 'shared' / 'external' / 'through_water'


def _same_point(sc, f: int, left: np.ndarray, right: np.ndarray) -> np.ndarray:
    t = sc.frame_time(f)
    a = points_seen(sc.cameras[0], sc.surface, t, sc.scene_at(f), left)
    b = points_seen(sc.cameras[1], sc.surface, t, sc.scene_at(f), right)
    return np.linalg.norm(a - b, axis=-1) < 0.02


def simulated(params: FrontEndParams = FrontEndParams()) -> dict[str, float]:
    sc, images = pool_frames(FRAMES)
    fe = FrontEnd(sc.cameras, [SIGMA, SIGMA], params)
    # baseline and full matcher on the same pairs
    prec_full, prec_base, n_full, n_base = [], [], [], []
    for f in range(0, FRAMES, 8):
        m = fe.matcher.match(images[f, 0], images[f, 1])
        b = sift_ratio_matches(images[f, 0], images[f, 1])
        prec_full.append(_same_point(sc, f, m.left, m.right))
        prec_base.append(_same_point(sc, f, b.left, b.right))
        n_full.append(len(m.left))
        n_base.append(len(b.left))
    rng = np.random.default_rng(0)
    truth: dict[int, list[np.ndarray]] = {}
    errors, births_ok, jumped, lost_at, alive, timing = [], [], {}, {}, [], []
    healed: set[int] = set()
    for f in range(FRAMES):
        if f in JUMP_FRAMES and len(fe.ids):
            k = rng.choice(len(fe.ids), size=max(1, len(fe.ids) // 10), replace=False)
            view = rng.integers(0, 2, len(k))
            ang = rng.uniform(0, 2 * np.pi, len(k))
            step = rng.uniform(10, 20, len(k))[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
            fe.pixels[k, view] += step
            for i in fe.ids[k]:
                jumped[int(i)] = f
        out = fe.process(list(images[f]))
        alive.append(len(out.ids))
        timing.append(out.timings_ms)
        for i in out.lost:
            lost_at[int(i)] = f
        if len(out.born):
            rows = np.isin(out.ids, out.born)
            t = sc.frame_time(f)
            pts = [points_seen(cam, sc.surface, t, sc.scene_at(f), out.pixels[rows, v])
                   for v, cam in enumerate(sc.cameras)]
            births_ok.append(np.linalg.norm(pts[0] - pts[1], axis=1) < 0.02)
            for j, i in enumerate(out.ids[rows]):
                truth[int(i)] = [pts[0][j], pts[1][j]]
        back = np.array([jumped.get(int(i), -9) == f - 1 and int(i) in truth for i in out.ids], bool)
        if back.any():  # a jumped track still alive the frame after: on its own point again?
            t = sc.frame_time(f)
            off = np.zeros(int(back.sum()))
            for v, cam in enumerate(sc.cameras):
                px, ok = project_through_surface(cam, sc.surface, t, np.array([truth[int(i)][v] for i in out.ids[back]]))
                off = np.maximum(off, np.where(ok, np.linalg.norm(out.pixels[back, v] - px, axis=1), np.inf))
            healed.update(int(i) for i in out.ids[back][off < 2.0])
        old = np.array([int(i) not in jumped and int(i) in truth and int(i) not in out.born for i in out.ids], bool)
        if old.any():
            t = sc.frame_time(f)
            for v, cam in enumerate(sc.cameras):
                x = np.array([truth[int(i)][v] for i in out.ids[old]])
                px, ok = project_through_surface(cam, sc.surface, t, x)
                errors.append(np.linalg.norm(out.pixels[old, v] - px, axis=1)[ok])
    err = np.concatenate(errors)
    detected = [i for i, f in jumped.items() if i in lost_at and lost_at[i] - f <= 1]  # this frame or the next
    full, base = np.concatenate(prec_full), np.concatenate(prec_base)
    _plot(err, full.mean(), base.mean())
    return {'match_precision': full.mean(), 'matches_per_pair': float(np.mean(n_full)),
            'baseline_sift_ratio_precision': base.mean(), 'baseline_matches_per_pair': float(np.mean(n_base)),
            'birth_precision_in_front_end': float(np.concatenate(births_ok).mean()),
            'tracking_error_median_px': float(np.median(err)), 'tracking_error_p95_px': float(np.percentile(err, 95)),
            'tracking_samples': float(err.size), 'jumps_injected': float(len(jumped)),
            'jump_abort_within_2_frames': len(detected) / max(len(jumped), 1),
            'jump_healed_within_2_frames': len(healed - set(detected)) / max(len(jumped), 1),
            'jump_aborted_or_healed_within_2_frames': len(set(detected) | healed) / max(len(jumped), 1),
            'tracks_alive_mean': float(np.mean(alive[5:])),
            'losses_per_frame': (len(lost_at) - len([i for i in jumped if i in lost_at])) / FRAMES,
            'matching_ms_per_frame': float(np.mean([t.get('matching', 0.0) for t in timing])),
            'tracking_ms_per_frame': float(np.mean([t.get('tracking', 0.0) + t.get('stereo', 0.0)
                                                    for t in timing[1:]]))}


def real_video() -> dict[str, float]:
    from wavy_triangulation.vision.through_water import evaluate_tracking, load_video

    out: dict[str, float] = {}
    seqs = {'checkerboard': 'tian_narasimhan_via_fluidy/checkboard.avi',
            'brick': 'tian_narasimhan_via_fluidy/brick.avi',
            'middle': 'tian_narasimhan_via_CompressiveFlows/distorted_avi/Middle.avi'}
    for name, rel in seqs.items():
        path = EXTERNAL / rel
        if not path.is_file():
            print(f'{name}: {path} absent, skipped')
            continue
        frames = load_video(path)
        # as the front end runs it (templates renewed every 10 frames), and for reference without any
        # template check (in the front end, stereo consistency also catches jumps)
        for tag, kw in (('', {}), ('_no_templates', {'use_templates': False, 'saddles': True})):
            ev = evaluate_tracking(frames, **kw)
            print(f'{name}{tag}: {ev.n_tracks} tracks, median survival {ev.median_survival:.2f}, FB median '
                  f'{ev.fb_median:.3f} px, p95 {ev.fb_p95:.3f} px')
            out[f'{name}{tag}_median_survival'] = float(ev.median_survival)
            out[f'{name}{tag}_fb_median_px'] = float(ev.fb_median)
    return out


def _plot(err: np.ndarray, full: float, base: float) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out = Path(__file__).resolve().parent / 'out'
    out.mkdir(exist_ok=True)
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].hist(np.clip(err, 0, 6), bins=60, color='tab:blue')
    ax[0].axvline(np.median(err), color='k', ls='--', label=f'median {np.median(err):.2f} px')
    ax[0].axvline(np.percentile(err, 95), color='r', ls='--', label=f'p95 {np.percentile(err, 95):.2f} px')
    ax[0].set_xlabel('tracking error vs true distorted pixel (px)')
    ax[0].legend(fontsize=8)
    ax[1].bar(['SIFT + ratio', 'full matcher'], [base, full], color=['grey', 'tab:green'])
    ax[1].axhline(0.98, color='r', ls='--', lw=0.8)
    ax[1].set_ylim(0.5, 1.0)
    ax[1].set_ylabel('match precision (same point within 2 cm)')
    fig.tight_layout()
    fig.savefig(out / 'frontend_accuracy.png', dpi=120)
    plt.close(fig)


def main() -> None:
    metrics = simulated()
    metrics.update(real_video())
    for k, v in metrics.items():
        print(f'{k}: {v:.4g}')
    targets = {'match_precision': (metrics['match_precision'], '>=', 0.98),
               'tracking_error_median_px': (metrics['tracking_error_median_px'], '<=', 1.0),
               'tracking_error_p95_px': (metrics['tracking_error_p95_px'], '<=', 3.0),
               'jump_aborted_or_healed_within_2_frames': (metrics['jump_aborted_or_healed_within_2_frames'], '>=', 0.95)}
    if 'checkerboard_median_survival' in metrics:
        targets['checkerboard_median_survival'] = (metrics['checkerboard_median_survival'], '>=', 0.5)
        targets['checkerboard_fb_median_px'] = (metrics['checkerboard_fb_median_px'], '<=', 1.0)
    emit('frontend_accuracy', metrics, targets)


if __name__ == '__main__':
    main()

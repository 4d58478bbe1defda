"""Long sequences (issue 15): does the accumulation last, and does it stay honest, over 20 s?

Scenes (``sim/scenarios``), rendered on the fly and cached (``_long_scenes``):
* ``paper`` (600 frames): the paper's pool regime, sigma ~7 px per axis, lag-1 ~0.58;
* ``rough`` (600 frames): sigma ~14 px per axis (single-frame error eps_A ~0.3 m);
* ``lab_tank`` (300 frames): the lab tank of §7.1 (ripple trains, sigma ~25 px), with the
  shipped ``config/lab_tank.yaml``.

Each bag is replayed in this process through the same ``Pipeline`` object ``replay`` drives
(settings from ``load_settings``, frames from ``bag.stereo_frames``, read ahead by
``prefetch``, the next frame's tracking started early), so every frame is timed and the
resident memory read after it. The parameter file is ``config/pool_rig.yaml`` with each
camera's ``distortion.covariance`` replaced by the scene's own Sigma_x, measured from the truth
sidecar (exact distorted minus flat pixels, ``_crlb.measured_statistics``), and
``distortion.lag1`` (the AR(1) prior of the distortion) set to the measured lag-1 when the
settings table has that parameter; for ``lab_tank`` it is ``config/lab_tank.yaml`` as shipped
(its Sigma_x learnt by ``learn-distortion``; scaled by factor^2 at a reduced ``--size``).

Truth, per published id: the scene point its first left-view pixel saw
(``report.ground_truth.left_view_points``, from ``FrameEstimates.track_ids`` / ``track_pixels``
the frame the id first appears; an id published before it is ever tracked has no truth and is
counted). Scored per frame, after its timing (scoring is not timed):
* published count; median relative error ``|A_hat - A| / |A|`` over those with a truth; box
  coverage (the truth inside the box), also by ``n_frames`` bucket (3-5, 6-20, > 20); median age
  of the published ids (frames since their first appearance in ``track_ids``, or their first
  publication); wall time of the frame (reading + ``Pipeline.process``); RSS;
* re-associations: an id that reappears in ``track_ids`` after being absent; its current left
  pixel's scene point is compared with its birth truth, a "truth change" when farther than
  1.5 % of the range (or no target there); ``wrong_reassociation_fraction`` = changes / re-
  associations. Every 30 frames the same check runs on every id present (``drift_fraction``).
  When the frame carries ``landmarks`` (the landmark layer's diagnostics) its ``reassociated``
  count is summed and printed too;
* the Cramér–Rao median (``_crlb``) at the true points of the published ids for N frames with
  the scene's measured temporal correlation;
* printed, not targets: the median of the per-frame medians over frames 250-350 and over the last
  tenth (one frame's median moves with which points happen to be published then), and at frame 300
  and at the end the share of the published points still young (n_frames <= 5) with the median
  error of those and of the others (rough water: the young share is what sets the median).

Targets (issue 15; window frames scale with ``--frames``: early 50-150 and late 500-600 of 600):
``paper``: median_age_fraction_end >= 0.8, err600_over_crlb <= 1.3, err16_over_err600 >= 3,
min_coverage >= 0.9 (every frame with >= 20 points with a truth), min_coverage_n3_5 >= 0.9
(n_frames 3-5, pooled per 30 frames, windows with >= 20 of them), min_points_from_30 >= 150,
wrong_reassociation_fraction <= 0.005, late_over_early_throughput >= 0.9 (pairs/s),
rss_growth_100_600 <= 0.1 (|change| from frame 100 to 600); ``rough``: min_points_from_30 >= 150,
err300 <= 0.015, min_coverage and min_coverage_n3_5 >= 0.9; ``lab_tank``: min_points_from_30 >=
100, coverage as above, err_over_crlb printed. Metrics and targets are named ``<scene>_<name>``.

A plot of error, coverage and counts over the frames goes to ``bench/out/long_horizon/<scene>.png``.

Run: python bench/long_horizon.py [--scene paper|rough|lab_tank] [--frames N] [--size 320x240]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _crlb import crlb_median_error, measured_statistics  # noqa: E402
from _long_scenes import parse_size, scene_bag  # noqa: E402
from _report import emit  # noqa: E402

from wavy_triangulation.bag.stereo_frames import stereo_frames  # noqa: E402
from wavy_triangulation.param_file_edit import set_parameters  # noqa: E402
from wavy_triangulation.pipeline import FrameEstimates, Pipeline  # noqa: E402
from wavy_triangulation.prefetch import prefetch  # noqa: E402
from wavy_triangulation.progress import ProgressBar  # noqa: E402
from wavy_triangulation.report.ground_truth import left_view_points  # noqa: E402
from wavy_triangulation.report.truth_file import GroundTruth, load_truth  # noqa: E402
from wavy_triangulation.settings.parameter_file import read_parameter_file  # noqa: E402
from wavy_triangulation.settings.settings import load_settings  # noqa: E402
from wavy_triangulation.settings.table import BY_NAME  # noqa: E402
from wavy_triangulation.sim.scenario import load_scenario  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / 'bench' / 'out' / 'long_horizon'
FRAMES = {'paper': 600, 'rough': 600, 'lab_tank': 300}
BASE_PARAMS = {'paper': REPO / 'config' / 'pool_rig.yaml', 'rough': REPO / 'config' / 'pool_rig.yaml',
               'lab_tank': REPO / 'config' / 'lab_tank.yaml'}
TRUTH_CHANGE = 0.015  # of the range: the id's current pixel sees another scene point
CHECK_EVERY = 30
BUCKETS = {'n3_5': (3, 5), 'n6_20': (6, 20), 'n21_up': (21, 1 << 30)}
MIN_POINTS_FOR_COVERAGE = 20
PAGE = os.sysconf('SC_PAGE_SIZE')


def rss_bytes() -> int:
    """Resident set size now (/proc/self/statm)."""
    with open('/proc/self/statm') as f:
        return int(f.read().split()[1]) * PAGE


# ------------------------------------------------------------------ parameter file
def parameter_file(scene: str, truth: dict, sigma: np.ndarray, rho: np.ndarray, factor: float) -> Path:
    """The scene's parameter file in bench/out/long_horizon (module docstring)."""
    text = BASE_PARAMS[scene].read_text()
    values: dict[str, object] = {}
    cameras = truth['views']
    if scene == 'lab_tank':
        if factor != 1.0:  # the shipped Sigma_x is in 640x480 pixels
            settings = load_settings(BASE_PARAMS[scene])
            for cam in settings.rig.cameras:
                values[f'{cam.name}.distortion.covariance'] = \
                    [float(v) for v in (cam.distortion.covariance * factor ** 2).reshape(-1)]
    else:
        for v, name in enumerate(cameras):
            values[f'{name}.distortion.covariance'] = [float(x) for x in sigma[v].reshape(-1)]
    if 'distortion.lag1' in BY_NAME and (scene != 'lab_tank'
                                         or 'distortion.lag1' not in read_parameter_file(BASE_PARAMS[scene])):
        values['distortion.lag1'] = float(rho[1])
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f'{scene}_params.yaml'
    path.write_text(set_parameters(text, values))
    return path


# ------------------------------------------------------------------ scoring
@dataclass
class FrameScore:
    """One frame's numbers (module docstring)."""

    frame: int
    published: int
    with_truth: int
    median_relative: float
    coverage: float
    bucket_inside: dict[str, int]
    bucket_count: dict[str, int]
    median_age: float
    wall_s: float
    rss: int
    tracks: int


@dataclass
class Scorer:
    """Truth bookkeeping over the frames of one bag."""

    truth: GroundTruth
    birth: dict[int, np.ndarray] = field(default_factory=dict)  # id -> birth truth (NaN: no target)
    first_frame: dict[int, int] = field(default_factory=dict)   # id -> first appearance / publication
    last_seen: dict[int, int] = field(default_factory=dict)     # id -> last frame in track_ids
    reassociations: int = 0
    wrong_reassociations: int = 0
    checks: int = 0
    drifted: int = 0
    untracked_published: int = 0
    landmark_reassociated: int = 0
    has_landmarks: bool = False
    final: dict[str, np.ndarray] = field(default_factory=dict)

    def _changed(self, ids: np.ndarray, now: np.ndarray) -> np.ndarray:
        birth = np.array([self.birth[int(i)] for i in ids]).reshape(-1, 3)
        dist = np.linalg.norm(now - birth, axis=1)
        return ~(dist <= TRUTH_CHANGE * np.linalg.norm(birth, axis=1))  # NaN (no target now): changed

    def score(self, k: int, est: FrameEstimates, wall_s: float, rss: int) -> FrameScore:
        stamp = est.stamp_ns
        tid = np.asarray(est.track_ids, dtype=np.int64)
        left = np.asarray(est.track_pixels, dtype=np.float64)[:, 0] if len(tid) else np.zeros((0, 2))
        new = np.array([int(i) not in self.birth for i in tid], dtype=bool)
        if new.any():
            for i, p in zip(tid[new], left_view_points(self.truth, stamp, left[new])):
                self.birth[int(i)] = p
                self.first_frame.setdefault(int(i), k)
        old = ~new & np.array([np.isfinite(self.birth.get(int(i), np.nan)).all() for i in tid], dtype=bool)
        back = old & np.array([self.last_seen.get(int(i), k - 1) < k - 1 for i in tid], dtype=bool)
        periodic = old if k % CHECK_EVERY == 0 else np.zeros(len(tid), bool)
        look = back | periodic
        if look.any():
            changed = self._changed(tid[look], left_view_points(self.truth, stamp, left[look]))
            is_back, is_periodic = back[look], periodic[look]
            self.reassociations += int(is_back.sum())
            self.wrong_reassociations += int((changed & is_back).sum())
            self.checks += int(is_periodic.sum())
            self.drifted += int((changed & is_periodic).sum())
        for i in tid:
            self.last_seen[int(i)] = k
        landmarks = getattr(est, 'landmarks', None)  # the landmark layer's diagnostics, once it exists
        if landmarks is not None:
            self.has_landmarks = True
            count = getattr(landmarks, 'reassociated', 0)
            self.landmark_reassociated += int(np.size(count) if np.ndim(count) else count)
        ids = np.asarray(est.ids, dtype=np.int64)
        for i in ids:
            if int(i) not in self.first_frame:
                self.first_frame[int(i)] = k
                self.untracked_published += 1
        known = np.array([np.isfinite(self.birth.get(int(i), np.nan)).all() for i in ids], dtype=bool)
        true = np.array([self.birth[int(i)] for i in ids[known]]).reshape(-1, 3)
        pts = np.asarray(est.points, dtype=float)[known]
        rel = np.linalg.norm(pts - true, axis=1) / np.linalg.norm(true, axis=1)
        inside = ((true >= np.asarray(est.box_min)[known]) & (true <= np.asarray(est.box_max)[known])).all(axis=1)
        n_frames = np.asarray(est.n_frames)[known]
        b_in = {b: int(inside[(n_frames >= lo) & (n_frames <= hi)].sum()) for b, (lo, hi) in BUCKETS.items()}
        b_n = {b: int(((n_frames >= lo) & (n_frames <= hi)).sum()) for b, (lo, hi) in BUCKETS.items()}
        ages = np.array([k - self.first_frame[int(i)] + 1 for i in ids], dtype=float)
        self.final = {'ids': ids[known], 'true': true, 'relative': rel, 'n_frames': n_frames}
        return FrameScore(k, len(ids), int(known.sum()), float(np.median(rel)) if len(rel) else float('nan'),
                          float(inside.mean()) if len(inside) else float('nan'), b_in, b_n,
                          float(np.median(ages)) if len(ages) else float('nan'), wall_s, rss, len(tid))


# ------------------------------------------------------------------ replay
def replay_scored(bag: Path, params: Path, truth: GroundTruth, *, frames: int,
                  on_frame=None, on_estimate=None) -> tuple[list[FrameScore], Scorer]:  # type: ignore[no-untyped-def]
    """Every frame of ``bag`` through one ``Pipeline``, timed, then scored (module docstring).
    ``on_frame(k, score, scorer)`` is called after each scored frame (CRLB snapshots), ``on_estimate(k, est)``
    with the frame's ``FrameEstimates``."""
    settings = load_settings(params)
    rig, pairing = settings.rig, settings.pairing
    scorer = Scorer(truth)
    scores: list[FrameScore] = []
    with Pipeline(rig, settings.pipeline) as pipeline, ProgressBar(frames, f'replay {bag.name}') as bar:
        source = stereo_frames(bag, rig, slop_ns=pairing.slop_ns, queue_size=pairing.queue_size,
                               jump_ns=pairing.jump_ns, pressure_topic=settings.pressure_topic)
        with closing(prefetch(source, depth=4)) as ahead:
            following = next(ahead, None)
            k = 0
            while following is not None:
                t0 = time.perf_counter()
                frame = following
                following = next(ahead, None)
                est = pipeline.process(frame, lookahead=following)
                wall = time.perf_counter() - t0
                if est.skipped:
                    continue
                k += 1
                score = scorer.score(k, est, wall, rss_bytes())
                scores.append(score)
                if on_frame is not None:
                    on_frame(k, score, scorer)
                if on_estimate is not None:
                    on_estimate(k, est)
                bar.update()
    return scores, scorer


# ------------------------------------------------------------------ summary
def _window(scores: list[FrameScore], lo: int, hi: int) -> list[FrameScore]:
    return [s for s in scores if lo <= s.frame <= hi]


def _throughput(rows: list[FrameScore]) -> float:
    total = sum(s.wall_s for s in rows)
    return len(rows) / total if total > 0 else float('nan')


def _at(scores: list[FrameScore], frame: int) -> FrameScore | None:
    return next((s for s in scores if s.frame == frame), None)


def _min_pooled_coverage(scores: list[FrameScore], bucket: str) -> float:
    """Coverage of ``bucket`` pooled per CHECK_EVERY frames; min over windows with enough estimates."""
    values = []
    for start in range(1, scores[-1].frame + 1, CHECK_EVERY):
        rows = _window(scores, start, start + CHECK_EVERY - 1)
        n = sum(s.bucket_count[bucket] for s in rows)
        if n >= MIN_POINTS_FOR_COVERAGE:
            values.append(sum(s.bucket_inside[bucket] for s in rows) / n)
    return min(values) if values else float('nan')


def summarise(scene: str, scores: list[FrameScore], scorer: Scorer, crlb: dict[int, float],
              crlb_own: float, stats: dict[str, float],
              split: dict[int, tuple[np.ndarray, np.ndarray]] | None = None
              ) -> tuple[dict[str, float], dict[str, tuple]]:
    n = scores[-1].frame
    end = scores[-1]
    m: dict[str, float] = dict(stats)
    m['frames'] = n
    m['median_age_end'] = end.median_age
    m['median_age_fraction_end'] = end.median_age / n
    m['published_end'] = end.published
    m['published_mean'] = float(np.mean([s.published for s in scores]))
    from30 = [s.published for s in scores if s.frame >= 30]
    m['min_points_from_30'] = min(from30) if from30 else float('nan')
    m['tracks_alive_mean'] = float(np.mean([s.tracks for s in scores]))
    for f in sorted({16, 30, 100, 300, n}):
        s = _at(scores, f)
        if s is not None:
            m[f'err{f}'] = s.median_relative
            m[f'published_at_{f}'] = s.published
            m[f'median_age_at_{f}'] = s.median_age
    for f, c in sorted(crlb.items()):
        m[f'crlb{f}'] = c
    m['err_end'] = end.median_relative
    # one frame's median moves with which points happen to be published then: the median over a window is steadier
    for lo, hi in ((250, 350), (round(0.9 * n), n)):
        rows = _window(scores, lo, hi)
        if rows:
            m[f'err_median_{lo}_{hi}'] = float(np.nanmedian([s.median_relative for s in rows]))
    # what a frame's median is made of: the published points still young (n_frames <= 5) and the others
    for f, (frames, rel) in sorted((split or {}).items()):
        young = frames <= BUCKETS['n3_5'][1]
        m[f'young_share_at_{f}'] = float(young.mean()) if len(rel) else float('nan')
        m[f'err{f}_young'] = float(np.median(rel[young])) if young.any() else float('nan')
        m[f'err{f}_older'] = float(np.median(rel[~young])) if (~young).any() else float('nan')
    m['crlb_end'] = crlb.get(n, float('nan'))
    m['err_over_crlb'] = m['err_end'] / m['crlb_end']
    m['err_over_crlb_own_n'] = end.median_relative / crlb_own if crlb_own > 0 else float('nan')
    m['err16_over_err_end'] = m.get('err16', float('nan')) / m['err_end']
    dense = [s.coverage for s in scores if s.with_truth >= MIN_POINTS_FOR_COVERAGE]
    m['min_coverage'] = min(dense) if dense else float('nan')
    m['mean_coverage'] = float(np.mean(dense)) if dense else float('nan')
    m['frames_with_20_points'] = len(dense)
    for b in BUCKETS:
        total = sum(s.bucket_count[b] for s in scores)
        m[f'coverage_{b}'] = sum(s.bucket_inside[b] for s in scores) / total if total else float('nan')
        m[f'estimates_{b}'] = total
        m[f'min_coverage_{b}'] = _min_pooled_coverage(scores, b)
    m['reassociations'] = scorer.reassociations
    m['wrong_reassociations'] = scorer.wrong_reassociations
    m['wrong_reassociation_fraction'] = (scorer.wrong_reassociations / scorer.reassociations
                                         if scorer.reassociations else float('nan'))
    m['drift_checks'] = scorer.checks
    m['drift_fraction'] = scorer.drifted / scorer.checks if scorer.checks else float('nan')
    m['landmark_reassociated'] = scorer.landmark_reassociated if scorer.has_landmarks else float('nan')
    m['ids_total'] = len(scorer.birth)
    m['ids_without_truth'] = int(sum(not np.isfinite(p).all() for p in scorer.birth.values()))
    m['published_untracked_ids'] = scorer.untracked_published
    early = _window(scores, round(n / 12), round(n / 4))
    late = _window(scores, round(5 * n / 6), n)
    m['early_pairs_per_s'], m['late_pairs_per_s'] = _throughput(early), _throughput(late)
    m['late_over_early_throughput'] = m['late_pairs_per_s'] / m['early_pairs_per_s']
    m['pairs_per_s'] = _throughput(scores)
    m['frame_ms_p50'] = 1e3 * float(np.median([s.wall_s for s in scores]))
    m['frame_ms_p95'] = 1e3 * float(np.percentile([s.wall_s for s in scores], 95))
    r0, r1 = _at(scores, max(1, round(n / 6))), end
    m['rss_mb_start'] = (r0.rss if r0 else float('nan')) / 2 ** 20
    m['rss_mb_end'] = r1.rss / 2 ** 20
    m['rss_change_100_600'] = (r1.rss - r0.rss) / r0.rss if r0 else float('nan')
    m['rss_growth_100_600'] = abs(m['rss_change_100_600'])
    m['err600_over_crlb'] = m['err_over_crlb']
    m['err16_over_err600'] = m['err16_over_err_end']

    coverage = {'min_coverage': (m['min_coverage'], '>=', 0.9),
                'min_coverage_n3_5': (m['min_coverage_n3_5'], '>=', 0.9)}
    if scene == 'paper':
        targets = {'median_age_fraction_end': (m['median_age_fraction_end'], '>=', 0.8),
                   'err600_over_crlb': (m['err600_over_crlb'], '<=', 1.3),
                   'err16_over_err600': (m['err16_over_err600'], '>=', 3.0), **coverage,
                   'min_points_from_30': (m['min_points_from_30'], '>=', 150),
                   'wrong_reassociation_fraction': (m['wrong_reassociation_fraction'], '<=', 0.005),
                   'late_over_early_throughput': (m['late_over_early_throughput'], '>=', 0.9),
                   'rss_growth_100_600': (m['rss_growth_100_600'], '<=', 0.1)}
    elif scene == 'rough':
        m['err300'] = m.get('err300', m['err_end'])  # a shorter run: at its last frame
        targets = {'min_points_from_30': (m['min_points_from_30'], '>=', 150),
                   'err300': (m['err300'], '<=', 0.015), **coverage}
    else:
        targets = {'min_points_from_30': (m['min_points_from_30'], '>=', 100), **coverage}
    return m, targets


def plot(scene: str, scores: list[FrameScore], crlb: dict[int, float]) -> None:
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError:
        print('matplotlib not available: no plot')
        return
    k = np.array([s.frame for s in scores])
    fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    ax[0].semilogy(k, [s.median_relative for s in scores], label='median relative error')
    ax[0].semilogy(list(crlb), list(crlb.values()), 'o--', label='Cramér–Rao median, N = frame')
    ax[0].set_ylabel('relative error')
    ax[0].legend()
    ax[1].plot(k, [s.coverage for s in scores], label='all')
    n35 = [s.bucket_inside['n3_5'] / s.bucket_count['n3_5'] if s.bucket_count['n3_5'] else np.nan for s in scores]
    ax[1].plot(k, n35, '.', ms=3, label='n_frames 3-5')
    ax[1].axhline(0.9, color='k', lw=0.5)
    ax[1].set_ylabel('box coverage')
    ax[1].legend()
    ax[2].plot(k, [s.published for s in scores], label='published')
    ax[2].plot(k, [s.tracks for s in scores], label='live tracks')
    ax[2].plot(k, [s.median_age for s in scores], label='median age (frames)')
    ax[2].set_xlabel('frame')
    ax[2].legend()
    fig.suptitle(f'long horizon: {scene}')
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT / f'{scene}.png', dpi=90)
    plt.close(fig)


def run_scene(scene: str, frames: int, size: tuple[int, int] | None, workers: int
              ) -> tuple[dict[str, float], dict[str, tuple]]:
    bag = scene_bag(scene, frames, size=size, workers=workers)
    raw = json.loads((bag / 'ground_truth.json').read_text())
    truth = load_truth(bag / 'ground_truth.json')
    sigma, rho = measured_statistics(raw)
    factor = truth.scenario.cameras[0].lens.K[0, 0] / load_scenario(scene).cameras[0].lens.K[0, 0]
    params = parameter_file(scene, raw, sigma, rho, factor)
    print(f'{scene}: bag {bag}, parameters {params}')
    snapshots = sorted({f for f in (1, 3, 5, 10, 16, 30, 60, 100, 150, 200, 300, 400, 500, 600, frames)
                        if f <= frames})
    crlb: dict[int, float] = {}
    split: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def snapshot(k: int, score: FrameScore, scorer: Scorer) -> None:
        if k in (300, frames):
            split[k] = (scorer.final['n_frames'].copy(), scorer.final['relative'].copy())
        if k in snapshots and len(scorer.final['true']):
            pts = scorer.final['true']
            crlb[k] = float(np.median(crlb_median_error(truth.scenario, pts, sigma, rho, k)
                                      / np.linalg.norm(pts, axis=1)))

    scores, scorer = replay_scored(bag, params, truth, frames=frames, on_frame=snapshot)
    if not scores:
        raise SystemExit(f'{scene}: no frame was processed')
    final = scorer.final  # the last frame's published ids, each at its own frame count
    crlb_own = float(np.median(crlb_median_error(truth.scenario, final['true'], sigma, rho, final['n_frames'])
                               / np.linalg.norm(final['true'], axis=1))) if len(final['true']) else float('nan')
    stats = {'sigma_px_left_x': float(np.sqrt(sigma[0, 0, 0])), 'sigma_px_left_y': float(np.sqrt(sigma[0, 1, 1])),
             'sigma_px_right_x': float(np.sqrt(sigma[1, 0, 0])), 'sigma_px_right_y': float(np.sqrt(sigma[1, 1, 1])),
             'lag1': float(rho[1]), 'lag1_prior_set': float('distortion.lag1' in BY_NAME)}
    metrics, targets = summarise(scene, scores, scorer, crlb, crlb_own, stats, split)
    plot(scene, scores, crlb)
    print(f'{scene}: frame, published, with truth, median rel error, coverage, median age, ms, RSS MB')
    step = max(1, frames // 20)
    for s in scores:
        if s.frame % step == 0 or s.frame in (1, 16):
            print(f'  {s.frame:4d} {s.published:4d} {s.with_truth:4d} {s.median_relative:8.4f} {s.coverage:6.3f} '
                  f'{s.median_age:6.1f} {1e3 * s.wall_s:6.1f} {s.rss / 2 ** 20:7.1f}')
    for key, value in metrics.items():
        print(f'{scene}_{key}: {value:.4g}')
    return metrics, targets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scene', choices=sorted(FRAMES), default=None, help='one scene (default: all three)')
    parser.add_argument('--frames', type=int, default=None, help='frames per scene (default: 600, 600, 300)')
    parser.add_argument('--size', type=parse_size, default=None, help='WIDTHxHEIGHT, e.g. 320x240 (quick runs)')
    parser.add_argument('--workers', type=int, default=2, help='processes rendering a missing bag')
    args = parser.parse_args()
    metrics: dict[str, float] = {}
    targets: dict[str, tuple] = {}
    for scene in [args.scene] if args.scene else ['paper', 'rough', 'lab_tank']:
        m, t = run_scene(scene, args.frames or FRAMES[scene], args.size, args.workers)
        metrics.update({f'{scene}_{k}': v for k, v in m.items()})
        targets.update({f'{scene}_{k}': v for k, v in t.items()})
    emit('long_horizon', metrics, targets)


if __name__ == '__main__':
    main()

"""A rig that moves (issue 16): a heaving, rolling buoy and a drifting vehicle, against the same scene held still.

Scenes (``sim/scenarios``, the paper's wave regime, rendered on the fly and cached by ``_long_scenes``):
* ``buoy``: heave, roll and pitch, no translation; the bag has Imu, FluidPressure and Odometry. The
  pipeline takes the pose from the IMU attitude and the pressure depth (``pose_source: imu``, the
  moored buoy's case);
* ``drift``: a vehicle drifting forward and sideways while it yaws and rolls; Odometry and Imu
  (``pose_source: odometry``). Its targets are 1.3-2.0 m above: the drift carries the view past
  everything it saw first (none of frame 0's points is in view at the end);
* ``drift_far``: the same vehicle under a deck 5 m above, which stays in view while the yaw turns it
  60 deg in the image (the median point in view at the end has been in view for 84 % of the frames).
Each scene is rendered twice: moving, and with the rig held still (``sim.scenario.held_still``: the
same waves, targets and cameras). Three pipelines run frame by frame, interleaved in this process
(so the machine's load falls on all three alike):
* ``moving``: the moving bag with its pose source (world-frame landmarks);
* ``still``: the still bag, static rig (today's behaviour where it is right);
* ``ignored``: the moving bag with the motion ignored (``pose_source: none``: today's behaviour).

The parameter file is ``config/pool_rig.yaml`` with each camera's Sigma_x and ``distortion.lag1``
measured from the still bag's truth (as ``long_horizon``) and the pose source set. Truth, per
published id: the scene point its first left-view pixel saw (``report.ground_truth.left_view_points``,
through that frame's own cameras); the relative error is ``|A_hat - A| / |A - O|``, ``O`` the rig's
origin at that frame (world frame; the still and ignored runs' rig frame is the world at rest).

Numbers, at frame 48 and at the last frame (``L``; a causal pipeline's frame 48 of a long bag is a
48-frame bag):
* ``<scene>_err_ratio_<L>``: the moving run's median relative error over the still run's (<= 1.3);
  printed beside it, ``..._age_matched``: over the still run's at the frame as old as the moving
  run's median landmark (a landmark of a point that entered the view late has had fewer frames);
* ``<scene>_min_coverage_<L>``: the lowest share of truths inside their boxes over frames 1..L with
  >= 20 points (>= 0.9);
* ``<scene>_median_age_fraction_<L>``: the median age of the published ids at L over L (>= 0.7);
  printed beside it, ``..._in_view``: that age over the frames its point has been in both views
  (a drifting vehicle leaves what it saw first behind: no landmark can be older than its view);
* ``<scene>_ignored_over_moving_<L>``: the ignored run's median error over the moving run's (>= 3);
* ``<scene>_cost_ratio``: the moving run's median per-frame ``Pipeline.process`` time over the still
  run's (<= 1.3).
A plot of error and coverage over the frames, and the rig's trajectory, goes to
``bench/out/moving_rig/<scene>.png``.

Run: python bench/moving_rig.py [--scene buoy|drift|drift_far|all] [--frames 600] [--size 320x240] [--workers 2]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _crlb import measured_statistics  # noqa: E402
from _long_scenes import parse_size, scene_bag  # noqa: E402
from _report import emit  # noqa: E402

from wavy_triangulation.bag.stereo_frames import stereo_frames  # noqa: E402
from wavy_triangulation.param_file_edit import set_parameters  # noqa: E402
from wavy_triangulation.pipeline import FrameEstimates, Pipeline  # noqa: E402
from wavy_triangulation.progress import ProgressBar  # noqa: E402
from wavy_triangulation.report.ground_truth import frame_index, left_view_points  # noqa: E402
from wavy_triangulation.report.truth_file import GroundTruth, load_truth  # noqa: E402
from wavy_triangulation.settings.settings import Settings, load_settings  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / 'bench' / 'out' / 'moving_rig'
POSE_SOURCE = {'buoy': {'pose_source': 'imu', 'use_pressure': True},
               'drift': {'pose_source': 'odometry', 'use_pressure': False},
               'drift_far': {'pose_source': 'odometry', 'use_pressure': False}}
SHORT = 48
MIN_POINTS = 20
RUNS = ('moving', 'still', 'ignored')
SCENES = tuple(POSE_SOURCE)


def parameter_file(scene: str, raw_still: dict, run: str) -> Path:
    """``config/pool_rig.yaml`` with the still bag's Sigma_x and lag-1, and the run's pose source."""
    sigma, rho = measured_statistics(raw_still)
    values: dict[str, object] = {f'{name}.distortion.covariance': [float(x) for x in sigma[v].reshape(-1)]
                                 for v, name in enumerate(raw_still['views'])}
    values['distortion.lag1'] = float(rho[1])
    values.update(POSE_SOURCE[scene] if run == 'moving' else {'pose_source': 'none', 'use_pressure': False})
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f'{scene}_{run}_params.yaml'
    path.write_text(set_parameters((REPO / 'config' / 'pool_rig.yaml').read_text(), values))
    return path


def frames_of(bag: Path, settings: Settings):  # type: ignore[no-untyped-def]
    p = settings.pairing
    return stereo_frames(bag, settings.rig, slop_ns=p.slop_ns, queue_size=p.queue_size, jump_ns=p.jump_ns,
                         pressure_topic=settings.pressure_topic, **settings.pose_topics, pose=settings.pose)


@dataclass
class Track:
    """One run's truth bookkeeping and per-frame numbers."""

    truth: GroundTruth
    birth: dict[int, np.ndarray] = field(default_factory=dict)
    first: dict[int, int] = field(default_factory=dict)
    errors: list[float] = field(default_factory=list)
    coverage: list[float] = field(default_factory=list)
    counts: list[int] = field(default_factory=list)
    ages: list[np.ndarray] = field(default_factory=list)  # per frame, the published ids' ages (frames)
    ids: list[np.ndarray] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    origins: list[np.ndarray] = field(default_factory=list)

    def score(self, k: int, est: FrameEstimates, seconds: float) -> None:
        tid = np.asarray(est.track_ids, dtype=np.int64)
        new = np.array([int(i) not in self.birth for i in tid], dtype=bool)
        if new.any():
            seen = left_view_points(self.truth, est.stamp_ns, np.asarray(est.track_pixels)[new, 0])
            for i, p in zip(tid[new], seen):
                self.birth[int(i)] = p
                self.first.setdefault(int(i), k)
        ids = np.asarray(est.ids, dtype=np.int64)
        for i in ids:
            self.first.setdefault(int(i), k)
        known = np.array([np.isfinite(self.birth.get(int(i), np.nan)).all() for i in ids], dtype=bool)
        true = np.array([self.birth[int(i)] for i in ids[known]]).reshape(-1, 3)
        sc = self.truth.scenario
        origin = sc.motion.pose(sc.frame_time(frame_index(self.truth, est.stamp_ns)))[1]
        rel = np.linalg.norm(np.asarray(est.points)[known] - true, axis=1) / np.linalg.norm(true - origin, axis=1)
        inside = ((true >= np.asarray(est.box_min)[known]) & (true <= np.asarray(est.box_max)[known])).all(axis=1)
        self.errors.append(float(np.median(rel)) if len(rel) else float('nan'))
        self.coverage.append(float(inside.mean()) if len(inside) >= MIN_POINTS else float('nan'))
        self.counts.append(int(known.sum()))
        self.ages.append(np.array([k - self.first[int(i)] + 1 for i in ids], dtype=float))
        self.ids.append(ids)
        self.seconds.append(seconds)
        self.origins.append(origin)


def in_view_frames(truth: GroundTruth, points: np.ndarray, last: int) -> np.ndarray:
    """Per point of ``points`` (N, 3), the frames up to ``last`` (1-based, inclusive) through which it has
    been in both views without a break, counted back from ``last``: the oldest a landmark of it can be."""
    sc = truth.scenario
    inside = np.ones((last, len(points)), bool)
    for f in range(last):
        for c in sc.frame_cameras(f):
            inside[f] &= c.project(points).in_image
    broken = ~inside[::-1]  # from the last frame back
    return np.where(broken.any(axis=0), broken.argmax(axis=0), last)


def run_scene(scene: str, frames: int, size: tuple[int, int] | None, workers: int
              ) -> tuple[dict[str, float], dict[str, tuple]]:
    bags = {'moving': scene_bag(scene, frames, size=size, workers=workers),
            'still': scene_bag(scene, frames, size=size, workers=workers, still=True)}
    bags['ignored'] = bags['moving']
    raw_still = json.loads((bags['still'] / 'ground_truth.json').read_text())
    truths = {'moving': load_truth(bags['moving'] / 'ground_truth.json'),
              'still': load_truth(bags['still'] / 'ground_truth.json')}
    truths['ignored'] = truths['moving']
    settings = {r: load_settings(parameter_file(scene, raw_still, r)) for r in RUNS}
    tracks = {r: Track(truths[r]) for r in RUNS}
    with ExitStack() as stack:
        pipes = {r: stack.enter_context(Pipeline(settings[r].rig, settings[r].pipeline)) for r in RUNS}
        sources = {r: frames_of(bags[r], settings[r]) for r in RUNS}
        bar = stack.enter_context(ProgressBar(frames, f'moving_rig {scene}'))
        k = 0
        while True:
            batch = {r: next(sources[r], None) for r in RUNS}
            if any(f is None for f in batch.values()):
                break
            k += 1
            for r in RUNS:
                t0 = time.perf_counter()
                est = pipes[r].process(batch[r])
                tracks[r].score(k, est, time.perf_counter() - t0)
            bar.update()
    return summarise(scene, tracks, k)


def summarise(scene: str, tracks: dict[str, Track], frames: int) -> tuple[dict[str, float], dict[str, tuple]]:
    m: dict[str, float] = {}
    t: dict[str, tuple] = {}
    mv, st, ig = tracks['moving'], tracks['still'], tracks['ignored']
    for length in sorted({min(SHORT, frames), frames}):
        i = length - 1
        err_m, err_s, err_i = mv.errors[i], st.errors[i], ig.errors[i]
        m[f'{scene}_err_moving_{length}'], m[f'{scene}_err_still_{length}'] = err_m, err_s
        m[f'{scene}_err_ignored_{length}'] = err_i
        m[f'{scene}_err_ratio_{length}'] = err_m / err_s
        m[f'{scene}_ignored_over_moving_{length}'] = err_i / err_m
        cov = np.array(mv.coverage[:length])
        m[f'{scene}_min_coverage_{length}'] = float(np.nanmin(cov)) if np.isfinite(cov).any() else float('nan')
        m[f'{scene}_min_coverage_still_{length}'] = float(np.nanmin(np.array(st.coverage[:length])))
        ages = mv.ages[i]
        m[f'{scene}_median_age_fraction_{length}'] = float(np.median(ages)) / length if len(ages) else float('nan')
        m[f'{scene}_median_age_fraction_still_{length}'] = float(np.median(st.ages[i])) / length
        ids = mv.ids[i]
        known = [j for j, lm in enumerate(ids) if np.isfinite(mv.birth.get(int(lm), np.nan)).all()]
        span = in_view_frames(mv.truth, np.array([mv.birth[int(ids[j])] for j in known]).reshape(-1, 3), length)
        frac = [ages[j] / max(int(n), 1) for j, n in zip(known, span)]
        m[f'{scene}_median_age_fraction_in_view_{length}'] = float(np.median(frac)) if frac else float('nan')
        if len(ages):
            m[f'{scene}_err_ratio_{length}_age_matched'] = err_m / st.errors[int(np.clip(np.median(ages), 1, length)) - 1]
        m[f'{scene}_points_{length}'] = float(mv.counts[i])
        t[f'{scene}_err_ratio_{length}'] = (m[f'{scene}_err_ratio_{length}'], '<=', 1.3)
        t[f'{scene}_min_coverage_{length}'] = (m[f'{scene}_min_coverage_{length}'], '>=', 0.9)
        t[f'{scene}_median_age_fraction_{length}'] = (m[f'{scene}_median_age_fraction_{length}'], '>=', 0.7)
        t[f'{scene}_ignored_over_moving_{length}'] = (m[f'{scene}_ignored_over_moving_{length}'], '>=', 3.0)
    cost = float(np.median(mv.seconds[5:] or mv.seconds)) / float(np.median(st.seconds[5:] or st.seconds))
    m[f'{scene}_cost_ratio'] = cost
    m[f'{scene}_ms_moving'] = 1e3 * float(np.median(mv.seconds))
    m[f'{scene}_ms_still'] = 1e3 * float(np.median(st.seconds))
    t[f'{scene}_cost_ratio'] = (cost, '<=', 1.3)
    plot(scene, tracks)
    print(f'{scene}: frame, points, median rel error moving / still / ignored, coverage moving, ms moving / still')
    step = max(1, frames // 20)
    for k in range(frames):
        if (k + 1) % step == 0 or k + 1 in (1, SHORT):
            print(f'  {k + 1:4d} {mv.counts[k]:4d} {mv.errors[k]:8.4f} {st.errors[k]:8.4f} {ig.errors[k]:8.4f} '
                  f'{mv.coverage[k]:6.3f} {1e3 * mv.seconds[k]:6.1f} {1e3 * st.seconds[k]:6.1f}')
    for key, value in m.items():
        print(f'{key}: {value:.4g}')
    return m, t


def plot(scene: str, tracks: dict[str, Track]) -> None:
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError:
        print('matplotlib not installed: no plot')
        return
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4))
    for r, style in zip(RUNS, ('-', '--', ':')):
        ax1.semilogy(np.arange(1, len(tracks[r].errors) + 1), tracks[r].errors, style, label=r)
    ax1.set_xlabel('frame')
    ax1.set_ylabel('median relative error')
    ax1.legend()
    ax2.plot(tracks['moving'].coverage, label='moving')
    ax2.plot(tracks['still'].coverage, '--', label='still')
    ax2.axhline(0.9, color='k', lw=0.5)
    ax2.set_xlabel('frame')
    ax2.set_ylabel('box coverage')
    ax2.legend()
    o = np.array(tracks['moving'].origins)
    ax3.plot(o[:, 0], o[:, 1])
    ax3.set_aspect('equal', adjustable='datalim')
    ax3.set_xlabel('x (m, world)')
    ax3.set_ylabel('y (m, world)')
    ax3.set_title(f'rig trajectory; z {o[:, 2].min():+.3f} .. {o[:, 2].max():+.3f} m')
    fig.suptitle(f'moving rig: {scene}')
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT / f'{scene}.png', dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scene', choices=(*SCENES, 'all'), default='all')
    ap.add_argument('--frames', type=int, default=600)
    ap.add_argument('--size', type=parse_size, default=None)
    ap.add_argument('--workers', type=int, default=2)
    args = ap.parse_args()
    metrics: dict[str, float] = {}
    targets: dict[str, tuple] = {}
    for scene in (SCENES if args.scene == 'all' else (args.scene,)):
        m, t = run_scene(scene, args.frames, args.size, args.workers)
        metrics.update(m)
        targets.update(t)
    emit('moving_rig', metrics, targets)


if __name__ == '__main__':
    main()

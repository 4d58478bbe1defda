"""Online distortion statistics (issue 17): does Sigma_x follow the sea from a wrong start, and a growing sea?

Scenes (``sim/scenarios``), rendered on the fly and cached (``_long_scenes``), replayed through the
same ``Pipeline`` object ``replay`` drives and scored against the truth as ``long_horizon`` does
(``long_horizon.replay_scored``: the truth of a published id is the scene point its first left pixel saw):

* ``paper`` (600 frames), static. The true Sigma_x per view and the lag-1 are measured from the sidecar's
  exact distorted minus flat pixels (``_crlb.measured_statistics``), and how the variance varies over each
  image (``true_shape``: the sample points' variance per cell of the pipeline's grid over their mean; behind
  the flat ports it grows outwards, sigma 0.85x to 1.2x the mean). Runs, each its own pipeline:
  ``reference``: the truth, Sigma_x and its shape (``<camera>.distortion.shape``), held fixed
  (``distortion.online: false``); ``small`` / ``large``: the parameter file's Sigma_x 4x too small / too
  large (variance) and no shape, both followed online (the default); printed beside them, not targets:
  ``reference_uniform``, the true Sigma_x without its shape (one for the whole image, the reference before
  the shape was followed: the landmarks sit where the distortion is ~7 % below the mean, so its boxes are
  ~20 % larger in volume than the truth makes them); ``reference_jitter``, the reference times 1.001 (how far a
  run moves by chance: another set of tracks, ~3 % in the median error); the wrong values held fixed (what
  the issue measured before).
* ``growing_sea`` (600 frames): the waves ramped so that sigma grows 4x over 20 s. The parameter file
  has the sea's Sigma_x of its first second (from the sidecar); ``online``: followed (the default),
  ``fixed``: held (printed beside).

Metrics (``<scene>_<run>_<name>``):
* ``sigma_error_90``: the largest ``|sigma_hat / sigma - 1|`` over views and image axes at frame 90 (3 s);
* ``err_ratio``: the median over frames 90..600 of the per-frame median relative error, over the
  reference's (the target: at most 10 % worse; a lower error is not a miss);
* ``volume_ratio``: the same for the median box volume; ``volume_deviation`` its distance from 1;
* ``min_coverage``: the lowest share of truths inside their boxes over frames 90..600 with >= 20
  points (``min_coverage_from_1``: over every frame, printed);
* growing sea: ``min_coverage_from_30`` and ``min_points_from_30`` (published points) from frame 30 on;
* printed, not targets: ``paper_<run>_err_over_reference_uniform`` / ``_volume_over_reference_uniform``;
  ``paper_true_sigma_at_tracks_over_global``, the true sigma where the reference run's
  landmarks are tracked (each tracked pixel's nearest sidecar sample point) over the sequence-wide one (the
  distortion grows from the image centre outwards, and the tracked texture is nearer the centre than the
  sample points), and ``..._sigma_over_true_at_tracks_end``, the online sigma at the end over that.

Targets (issue 17): paper small and large: sigma_error_90 <= 0.15, err_ratio <= 1.10,
volume_deviation <= 0.25 (boxes neither 25 % larger, less informative, nor 25 % smaller), min_coverage >= 0.9; growing_sea online: min_coverage_from_30 >= 0.9 and
min_points_from_30 >= 150.

A plot of sigma (estimated and true), error, box volume and coverage over the frames goes to
``bench/out/online_distortion/<scene>.png``.

Run: python bench/online_distortion.py [--scene paper|growing_sea|all] [--frames N] [--size 320x240]
(default: the scenes' own 640x480, the paper regime's sigma ~7 px; 320x240 halves sigma)
"""
from __future__ import annotations

import argparse
import json
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _crlb import measured_statistics  # noqa: E402
from _long_scenes import parse_size, scene_bag  # noqa: E402
from _report import emit  # noqa: E402
from long_horizon import FrameScore, replay_scored  # noqa: E402

from wavy_triangulation.estimation.distortion_shape import SHAPE_CELLS, DistortionShape  # noqa: E402
from wavy_triangulation.param_file_edit import set_parameters  # noqa: E402
from wavy_triangulation.pipeline import FrameEstimates  # noqa: E402
from wavy_triangulation.report.truth_file import load_truth  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / 'bench' / 'out' / 'online_distortion'
BASE_PARAMS = REPO / 'config' / 'pool_rig.yaml'
MIN_POINTS = 20
FROM = 90          # the frame from which the static targets hold (3 s)
GROWING_FROM = 30  # ... and the growing sea's


def true_sigma_per_frame(truth: dict) -> np.ndarray:
    """The true distortion's standard deviation (F, V, 2) per frame, view and image axis: over the
    sidecar's sample points inside the image, about each point's mean over the sequence."""
    flat = np.array(truth['flat_pixels'], dtype=float)  # (F, V, P, 2)
    d = np.array(truth['distorted_pixels'], dtype=float) - flat
    size = np.array([c['size'] for c in truth['cameras']], dtype=float)[None, :, None]
    d = np.where(((flat >= 0.0) & (flat <= size - 1.0)).all(axis=-1, keepdims=True), d, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        d = d - np.nanmean(d, axis=0, keepdims=True)
        return np.sqrt(np.nanmean(d * d, axis=2))


def parameter_file(name: str, sigma: np.ndarray, lag1: float, *, online: bool, cameras: list[str],
                   shape: np.ndarray | None = None) -> Path:
    """``config/pool_rig.yaml`` with each camera's Sigma_x ``sigma`` (V, 2, 2) (and its ``distortion.shape``,
    ``shape`` (V, ny, nx)), ``distortion.lag1`` and ``distortion.online`` set, in bench/out/online_distortion."""
    values: dict[str, object] = {f'{c}.distortion.covariance': [float(x) for x in sigma[v].reshape(-1)]
                                 for v, c in enumerate(cameras)}
    if shape is not None:
        values.update({f'{c}.distortion.shape': [round(float(x), 4) for x in shape[v].reshape(-1)]
                       for v, c in enumerate(cameras)})
    values['distortion.lag1'] = float(np.clip(lag1, 0.0, 0.99))
    values['distortion.online'] = online
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f'{name}.yaml'
    path.write_text(set_parameters(BASE_PARAMS.read_text(), values))
    return path


def point_variance(truth: dict) -> tuple[np.ndarray, np.ndarray]:
    """Each sidecar sample point's mean image position (V, P, 2) and its true distortion variance per axis
    (V, P, 2) over the sequence (about its mean; NaN: never in the image)."""
    flat = np.array(truth['flat_pixels'], dtype=float)
    d = np.array(truth['distorted_pixels'], dtype=float) - flat
    size = np.array([c['size'] for c in truth['cameras']], dtype=float)[None, :, None]
    seen = ((flat >= 0.0) & (flat <= size - 1.0)).all(axis=-1, keepdims=True)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        d = np.where(seen, d, np.nan)
        d = d - np.nanmean(d, axis=0, keepdims=True)
        return np.nanmean(np.where(seen, flat, np.nan), axis=0), np.nanmean(d * d, axis=0)


def true_shape(truth: dict) -> np.ndarray:
    """The true variance ratio (V, ny, nx) over each image on the pipeline's grid (``SHAPE_CELLS``): the mean
    variance (per axis, about each point's mean) of the sidecar's sample points in a cell over that of all
    of them, the normalisation of ``measured_statistics``' Sigma_x (1 in a cell without any)."""
    pos, var = point_variance(truth)
    sizes = np.array([c['size'] for c in truth['cameras']], dtype=float)
    nx, ny = SHAPE_CELLS
    out = np.ones((len(pos), ny, nx))
    for v in range(len(pos)):
        level = var[v].mean(axis=1)  # (P,)
        ok = np.isfinite(level) & np.isfinite(pos[v]).all(axis=1)
        cell = DistortionShape.uniform(sizes, SHAPE_CELLS).cell_of(v, pos[v][ok])
        mean = float(level[ok].mean())
        for c in np.unique(cell[cell >= 0]):
            out[v].reshape(-1)[c] = float(level[ok][cell == c].mean()) / mean
    return out


@dataclass
class Run:
    """One replay's per-frame numbers; with ``points`` (a sidecar's ``point_variance``), also the true
    variance at the tracked pixels (that of the nearest sample point) summed per view."""

    scores: list[FrameScore] = field(default_factory=list)
    volume: list[float] = field(default_factory=list)          # median box volume (m^3) of the published
    sigma: list[np.ndarray] = field(default_factory=list)      # (V, 2) the statistics in use (NaN: fixed)
    lag1: list[np.ndarray] = field(default_factory=list)
    warnings: int = 0
    points: tuple[np.ndarray, np.ndarray] | None = None
    tracked_variance: list[np.ndarray] = field(default_factory=list)  # per frame (V, 2) at the tracked pixels

    def on_estimate(self, k: int, est: FrameEstimates) -> None:
        if self.points is not None:
            self.tracked_variance.append(self._at_tracks(np.asarray(est.track_pixels, dtype=float)))
        size = np.asarray(est.box_max) - np.asarray(est.box_min)
        self.volume.append(float(np.median(np.prod(size, axis=1))) if len(size) else float('nan'))
        stats = est.distortion
        self.sigma.append(stats.sigma.copy() if stats is not None else np.full((2, 2), np.nan))
        self.lag1.append(stats.lag1.copy() if stats is not None else np.full(2, np.nan))
        self.warnings += sum('changed suddenly' in p for p in est.problems)

    def _at_tracks(self, pixels: np.ndarray) -> np.ndarray:
        assert self.points is not None
        pos, var = self.points
        out = np.full(var.shape[::2], np.nan)
        for v in range(len(pos)):
            px = pixels[:, v][np.isfinite(pixels[:, v]).all(axis=1)] if len(pixels) else np.zeros((0, 2))
            if len(px):
                dist = np.nan_to_num(np.linalg.norm(px[:, None] - pos[v][None], axis=-1), nan=np.inf)
                out[v] = np.nanmean(var[v][np.argmin(dist, axis=1)], axis=0)
        return out

    def series(self, name: str) -> np.ndarray:
        return np.array([getattr(s, name) for s in self.scores], dtype=float)


def replay(bag: Path, params: Path, frames: int, points: tuple[np.ndarray, np.ndarray] | None = None) -> Run:
    run = Run(points=points)
    run.scores, _ = replay_scored(bag, params, load_truth(bag / 'ground_truth.json'), frames=frames,
                                  on_estimate=run.on_estimate)
    last = run.scores[-1]
    sigma = np.round(run.sigma[-1], 2).tolist() if np.isfinite(run.sigma[-1]).all() else 'fixed'
    print(f'  {params.stem}: {len(run.scores)} frames, at the end {last.published} points, median error '
          f'{last.median_relative:.4f}, coverage {last.coverage:.3f}; sigma {sigma}', flush=True)
    return run


def _window(values: np.ndarray, lo: int, counts: np.ndarray | None = None) -> np.ndarray:
    """``values`` of frames lo.. (1-based), and with >= MIN_POINTS truths when ``counts`` is given."""
    v = values[lo - 1:]
    if counts is not None:
        v = v[counts[lo - 1:] >= MIN_POINTS]
    return v[np.isfinite(v)]


def _min(values: np.ndarray) -> float:
    return float(values.min()) if len(values) else float('nan')


def static_scene(frames: int, size: tuple[int, int] | None, workers: int
                 ) -> tuple[dict[str, float], dict[str, tuple], dict[str, Run], np.ndarray]:
    bag = scene_bag('paper', frames, size=size, workers=workers)
    raw = json.loads((bag / 'ground_truth.json').read_text())
    sigma, rho = measured_statistics(raw)
    truth_sd = np.sqrt(np.einsum('vii->vi', sigma))
    cams = raw['views']
    print(f'paper: bag {bag}; true sigma {np.round(truth_sd, 2).tolist()} px, lag-1 {rho[1]:.3f}')
    runs: dict[str, Run] = {}
    shape = true_shape(raw)
    print(f'  true sigma over the image (per cell, over the mean): {np.round(np.sqrt(shape), 2).tolist()}')
    # (factor on Sigma_x, online, the true shape given): the reference is given the whole truth, Sigma_x and
    # how it varies over the image, held fixed; the online runs start from a wrong Sigma_x and no shape
    plan = {'reference': (1.0, False, True), 'small': (0.25, True, False), 'large': (4.0, True, False),
            'reference_uniform': (1.0, False, False), 'reference_jitter': (1.001, False, True),
            'small_fixed': (0.25, False, False), 'large_fixed': (4.0, False, False)}
    points = point_variance(raw)
    for name, (factor, online, shaped) in plan.items():
        runs[name] = replay(bag, parameter_file(f'paper_{name}', sigma * factor, rho[1], online=online, cameras=cams,
                                                shape=shape if shaped else None),
                            frames, points if name == 'reference' else None)
    m: dict[str, float] = {}
    t: dict[str, tuple] = {}
    ref = runs['reference']
    ref_err = np.nanmedian(_window(ref.series('median_relative'), FROM))
    ref_vol = np.nanmedian(_window(np.array(ref.volume), FROM))
    for name, run in runs.items():
        key = f'paper_{name}'
        counts = run.series('with_truth')
        m[f'{key}_err_ratio'] = float(np.nanmedian(_window(run.series('median_relative'), FROM)) / ref_err)
        m[f'{key}_volume_ratio'] = float(np.nanmedian(_window(np.array(run.volume), FROM)) / ref_vol)
        m[f'{key}_min_coverage'] = _min(_window(run.series('coverage'), FROM, counts))
        m[f'{key}_min_coverage_from_1'] = _min(_window(run.series('coverage'), 1, counts))
        m[f'{key}_published_end'] = float(run.scores[-1].published)
        if name in ('small', 'large'):
            at = min(FROM, len(run.sigma)) - 1
            m[f'{key}_sigma_error_90'] = float(np.abs(run.sigma[at] / truth_sd - 1.0).max())
            m[f'{key}_sigma_error_end'] = float(np.abs(run.sigma[-1] / truth_sd - 1.0).max())
            m[f'{key}_lag1_end'] = float(np.mean(run.lag1[-1]))
            m[f'{key}_volume_deviation'] = abs(m[f'{key}_volume_ratio'] - 1.0)
            m[f'{key}_sudden_warnings'] = float(run.warnings)
            t[f'{key}_sigma_error_90'] = (m[f'{key}_sigma_error_90'], '<=', 0.15)
            t[f'{key}_err_ratio'] = (m[f'{key}_err_ratio'], '<=', 1.10)
            t[f'{key}_volume_deviation'] = (m[f'{key}_volume_deviation'], '<=', 0.25)
            t[f'{key}_min_coverage'] = (m[f'{key}_min_coverage'], '>=', 0.9)
    # the distortion grows from the image centre outwards: the truth where the landmarks are tracked (the
    # nearest sample point's variance, over the reference's frames 90..) against the sequence-wide one
    at_tracks = np.sqrt(np.nanmean(np.array(ref.tracked_variance[FROM - 1:]), axis=0))
    m['paper_true_sigma_at_tracks_over_global'] = float(np.nanmean(at_tracks / truth_sd))
    for name in ('small', 'large'):
        m[f'paper_{name}_sigma_over_true_at_tracks_end'] = float(np.nanmean(runs[name].sigma[-1] / at_tracks))
        # printed: against the reference given one Sigma_x for the whole image (as before the shape)
        uniform = runs['reference_uniform']
        m[f'paper_{name}_err_over_reference_uniform'] = float(
            np.nanmedian(_window(runs[name].series('median_relative'), FROM))
            / np.nanmedian(_window(uniform.series('median_relative'), FROM)))
        m[f'paper_{name}_volume_over_reference_uniform'] = float(
            np.nanmedian(_window(np.array(runs[name].volume), FROM)) / np.nanmedian(_window(np.array(uniform.volume),
                                                                                          FROM)))
    m['paper_true_lag1'] = float(rho[1])
    m['paper_reference_median_error'] = float(ref_err)
    return m, t, runs, np.broadcast_to(truth_sd, (frames,) + truth_sd.shape)


def growing_scene(frames: int, size: tuple[int, int] | None, workers: int
                  ) -> tuple[dict[str, float], dict[str, tuple], dict[str, Run], np.ndarray]:
    bag = scene_bag('growing_sea', frames, size=size, workers=workers)
    raw = json.loads((bag / 'ground_truth.json').read_text())
    per_frame = true_sigma_per_frame(raw)
    first = per_frame[:30]
    prior = np.stack([np.diag(np.nanmean(first[:, v] ** 2, axis=0)) for v in range(per_frame.shape[1])])
    _, rho = measured_statistics(raw)
    cams = raw['views']
    print(f'growing_sea: bag {bag}; true sigma first second {np.round(np.sqrt(np.einsum("vii->vi", prior)), 2)}'
          f' px, last second {np.round(np.nanmean(per_frame[-30:], axis=0), 2).tolist()} px')
    runs = {name: replay(bag, parameter_file(f'growing_{name}', prior, rho[1], online=(name == 'online'),
                                             cameras=cams), frames) for name in ('online', 'fixed')}
    m: dict[str, float] = {}
    t: dict[str, tuple] = {}
    for name, run in runs.items():
        key = f'growing_sea_{name}'
        counts = run.series('with_truth')
        m[f'{key}_min_coverage_from_30'] = _min(_window(run.series('coverage'), GROWING_FROM, counts))
        m[f'{key}_min_points_from_30'] = _min(_window(run.series('published'), GROWING_FROM))
        m[f'{key}_median_error_end'] = float(run.scores[-1].median_relative)
        m[f'{key}_sudden_warnings'] = float(run.warnings)
    est = np.array(runs['online'].sigma)
    m['growing_sea_online_sigma_over_true_end'] = float(np.nanmean(est[-30:] / np.nanmean(per_frame[-30:], axis=0)))
    for name in ('min_coverage_from_30', 'min_points_from_30'):
        key = f'growing_sea_online_{name}'
        t[key] = (m[key], '>=', 0.9 if 'coverage' in name else 150)
    return m, t, runs, per_frame


def plot(scene: str, runs: dict[str, Run], truth_sd: np.ndarray) -> None:
    try:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
    except ImportError:
        print('matplotlib not installed: no plot', file=sys.stderr)
        return
    fig, ax = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    frames = np.arange(1, len(truth_sd) + 1)
    for v, style in enumerate(('-', '--')):
        ax[0].plot(frames, truth_sd[:, v].mean(axis=1), 'k' + style, lw=0.8, label=f'true, view {v}')
    for name, run in runs.items():
        sig = np.array(run.sigma)
        if np.isfinite(sig).any():
            for v, style in enumerate(('-', '--')):
                ax[0].plot(np.arange(1, len(sig) + 1), sig[:, v].mean(axis=1), style, label=f'{name}, view {v}')
        k = np.arange(1, len(run.scores) + 1)
        ax[1].plot(k, run.series('median_relative'), label=name)
        ax[2].semilogy(k, np.array(run.volume) * 1e6, label=name)
        ax[3].plot(k, run.series('coverage'), label=name)
    ax[0].set_ylabel('sigma (px, mean of x, y)')
    ax[1].set_ylabel('median rel. error')
    ax[2].set_ylabel('median box volume (cm^3)')
    ax[3].set_ylabel('box coverage')
    ax[3].axhline(0.9, color='grey', lw=0.5)
    ax[3].set_xlabel('frame')
    for a in ax:
        a.legend(fontsize=7)
    OUT.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(OUT / f'{scene}.png', dpi=90)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scene', choices=('paper', 'growing_sea', 'all'), default='all')
    ap.add_argument('--frames', type=int, default=600)
    ap.add_argument('--size', type=parse_size, default=None, help="image size (default: the scenes' own, 640x480)")
    ap.add_argument('--workers', type=int, default=2)
    args = ap.parse_args()
    metrics: dict[str, float] = {}
    targets: dict[str, tuple] = {}
    scenes = ('paper', 'growing_sea') if args.scene == 'all' else (args.scene,)
    for scene in scenes:
        run = static_scene if scene == 'paper' else growing_scene
        m, t, runs, truth_sd = run(args.frames, args.size, args.workers)
        plot(scene, runs, truth_sd)
        for key, value in m.items():
            print(f'{key}: {value:.4g}')
        metrics.update(m)
        targets.update(t)
    emit('online_distortion', metrics, targets)


if __name__ == '__main__':
    main()

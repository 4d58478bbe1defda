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
* ``sigma_error_90``: the largest ``|sigma_hat / sigma - 1|`` over views and image axes at frame 90 (3 s),
  ``sigma_hat`` the estimate over the image (``sigma_over_image``) and ``sigma`` the sea the frames so far
  showed (``seen_so_far``; ``sigma_error_end`` likewise at frame 600, where that is the whole sequence's).
  A stationary sea's sigma over 2-3 s departs from its 20 s value by up to 15-35 % (a wave group; paper
  seas 11-13, frames 30-90 against 1-600: 0.85 to 1.17 per view and axis), which no estimate of the sea
  as it is can follow: against the whole sequence's it is printed, ``sigma_error_90_vs_sequence``;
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

The paper scene is run on ``--seeds`` realisations of its sea (``waves.seed`` 11, its own, then 12, 13, ...;
``paper_seed<k>_*`` per realisation, the first's as ``paper_*``, the printed-beside runs on the first only):
one realisation's ~380 landmarks are one sample of the median error, and the reference given its truth times
1.001 already moves it by 3-5 % (``paper_reference_jitter_err_ratio``), half the target's margin.

Targets (issue 17), ``paper_all_<small|large>_*``: sigma_error_90 <= 0.15 (the largest over the
realisations), err_ratio <= 1.10 (the geometric mean over them), volume_deviation <= 0.25 (of the geometric
mean: boxes neither 25 % larger, less informative, nor 25 % smaller), min_coverage >= 0.9 (the lowest);
growing_sea online: min_coverage_from_30 >= 0.9 and min_points_from_30 >= 150.

A plot of sigma (estimated and true), error, box volume and coverage over the frames goes to
``bench/out/online_distortion/<scene>.png``.

Run: python bench/online_distortion.py [--scene paper|growing_sea|all] [--frames N] [--size 320x240] [--seeds K]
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


def seen_so_far(truth: dict) -> np.ndarray:
    """The true sigma (F, V, 2) over the frames seen by frame k = 1..F: the root mean of
    ``true_sigma_per_frame``'s variances over frames 1..k (the sea those frames showed)."""
    var = true_sigma_per_frame(truth) ** 2
    return np.sqrt(np.cumsum(var, axis=0) / np.arange(1, len(var) + 1)[:, None, None])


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
    samples: np.ndarray | None = None  # the sidecar's sample points' mean pixels (V, P, 2; NaN: not seen)
    sigma_image: list[np.ndarray] = field(default_factory=list)  # (V, 2) over the samples (sigma_over_image)
    tracked_variance: list[np.ndarray] = field(default_factory=list)  # per frame (V, 2) at the tracked pixels

    def on_estimate(self, k: int, est: FrameEstimates) -> None:
        if self.points is not None:
            self.tracked_variance.append(self._at_tracks(np.asarray(est.track_pixels, dtype=float)))
        size = np.asarray(est.box_max) - np.asarray(est.box_min)
        self.volume.append(float(np.median(np.prod(size, axis=1))) if len(size) else float('nan'))
        stats = est.distortion
        self.sigma.append(stats.sigma.copy() if stats is not None else np.full((2, 2), np.nan))
        self.lag1.append(stats.lag1.copy() if stats is not None else np.full(2, np.nan))
        self.sigma_image.append(self.sigma[-1] if stats is None or self.samples is None
                                else sigma_over_image(stats.sigma, stats.shape, self.samples))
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


def sigma_over_image(sigma: np.ndarray, shape: DistortionShape | None, samples: np.ndarray) -> np.ndarray:
    """The estimate's sigma (V, 2) where the truth is measured: ``sigma_v sqrt(mean_p s_v(x_p))`` over the
    sidecar's sample points ``samples`` (V, P, 2) seen by view v, the normalisation of the truth's Sigma_x
    (``measured_statistics``: the mean variance of the sample points). Sigma_x alone is the variance where
    the landmarks are (the shape's mean over their residuals is 1), ~7 % below that on the paper scene."""
    if shape is None:
        return np.asarray(sigma, dtype=float).copy()
    out = np.array(sigma, dtype=float)
    for v in range(len(out)):
        seen = samples[v][np.isfinite(samples[v]).all(axis=1)]
        out[v] = out[v] * np.sqrt(float(np.mean(shape.scale_at(v, seen)))) if len(seen) else np.nan
    return out


def replay(bag: Path, params: Path, frames: int, points: tuple[np.ndarray, np.ndarray] | None = None,
           samples: np.ndarray | None = None) -> Run:
    run = Run(points=points, samples=samples)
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


def _seed_runs(frames: int, size: tuple[int, int] | None, workers: int, wave_seed: int | None, *, extras: bool
               ) -> tuple[dict[str, Run], np.ndarray, float, np.ndarray]:
    """The paper scene's runs on one realisation of its sea (``wave_seed``; None: its own); ``extras``: also
    the runs printed beside the targets. Returns the runs, the true sigma (V, 2), the lag-1 and the true
    sigma over the frames seen so far (F, V, 2, ``seen_so_far``)."""
    bag = scene_bag('paper', frames, size=size, workers=workers, wave_seed=wave_seed)
    raw = json.loads((bag / 'ground_truth.json').read_text())
    sigma, rho = measured_statistics(raw)
    truth_sd = np.sqrt(np.einsum('vii->vi', sigma))
    cams = raw['views']
    shape = true_shape(raw)
    print(f'paper (waves seed {wave_seed or "own"}): bag {bag}; true sigma {np.round(truth_sd, 2).tolist()} px, '
          f'lag-1 {rho[1]:.3f}; over the image (per cell, over the mean) {np.round(np.sqrt(shape), 2).tolist()}')
    # (factor on Sigma_x, online, the true shape given): the reference is given the whole truth, Sigma_x and
    # how it varies over the image, held fixed; the online runs start from a wrong Sigma_x and no shape
    plan = {'reference': (1.0, False, True), 'small': (0.25, True, False), 'large': (4.0, True, False)}
    if extras:
        plan.update({'reference_uniform': (1.0, False, False), 'reference_jitter': (1.001, False, True),
                     'small_fixed': (0.25, False, False), 'large_fixed': (4.0, False, False)})
    points = point_variance(raw)
    tag = '' if wave_seed is None else f'_seed{wave_seed}'
    runs = {name: replay(bag, parameter_file(f'paper{tag}_{name}', sigma * factor, rho[1], online=online,
                                             cameras=cams, shape=shape if shaped else None),
                         frames, points if name == 'reference' else None, samples=points[0])
            for name, (factor, online, shaped) in plan.items()}
    return runs, truth_sd, float(rho[1]), seen_so_far(raw)


def _median(run: Run, lo: int = FROM) -> tuple[float, float]:
    """The median over frames lo.. of the per-frame median error and median box volume."""
    return (float(np.nanmedian(_window(run.series('median_relative'), lo))),
            float(np.nanmedian(_window(np.array(run.volume), lo))))


def static_scene(frames: int, size: tuple[int, int] | None, workers: int, seeds: int = 3
                 ) -> tuple[dict[str, float], dict[str, tuple], dict[str, Run], np.ndarray]:
    """The paper scene on ``seeds`` realisations of its sea: the targets' ratios are the geometric means over
    them (one realisation's landmarks are one sample: a run given the reference's truth times 1.001 moves
    its median error by 3-5 %), sigma's error the largest and the coverage the lowest of any."""
    m: dict[str, float] = {}
    t: dict[str, tuple] = {}
    first: dict[str, Run] = {}
    first_sd = np.zeros((frames, 2, 2))
    pooled: dict[str, list[dict[str, float]]] = {'small': [], 'large': []}
    for k, wave_seed in enumerate([None] + [12 + i for i in range(seeds - 1)]):
        runs, truth_sd, lag1, seen = _seed_runs(frames, size, workers, wave_seed, extras=k == 0)
        key0 = 'paper' if wave_seed is None else f'paper_seed{wave_seed}'
        ref_err, ref_vol = _median(runs['reference'])
        for name, run in runs.items():
            key = f'{key0}_{name}'
            err, vol = _median(run)
            counts = run.series('with_truth')
            m[f'{key}_err_ratio'] = err / ref_err
            m[f'{key}_volume_ratio'] = vol / ref_vol
            m[f'{key}_min_coverage'] = _min(_window(run.series('coverage'), FROM, counts))
            m[f'{key}_min_coverage_from_1'] = _min(_window(run.series('coverage'), 1, counts))
            m[f'{key}_published_end'] = float(run.scores[-1].published)
            if name in pooled:
                at = min(FROM, len(run.sigma)) - 1
                m[f'{key}_sigma_error_90'] = float(np.abs(run.sigma_image[at] / seen[at] - 1.0).max())
                m[f'{key}_sigma_error_end'] = float(np.abs(run.sigma_image[-1] / seen[-1] - 1.0).max())
                # printed: against the whole sequence's sigma, and Sigma_x alone (where the landmarks are)
                m[f'{key}_sigma_error_90_vs_sequence'] = float(np.abs(run.sigma_image[at] / truth_sd - 1.0).max())
                m[f'{key}_sigma_x_error_90'] = float(np.abs(run.sigma[at] / seen[at] - 1.0).max())
                m[f'{key}_lag1_end'] = float(np.mean(run.lag1[-1]))
                m[f'{key}_sudden_warnings'] = float(run.warnings)
                pooled[name].append({n: m[f'{key}_{n}'] for n in ('err_ratio', 'volume_ratio', 'min_coverage',
                                                                   'sigma_error_90')})
        m[f'{key0}_reference_median_error'] = ref_err
        m[f'{key0}_true_lag1'] = lag1
        # the distortion grows from the image centre outwards: the truth where the landmarks are tracked (the
        # nearest sample point's variance, over the reference's frames 90..) against the sequence-wide one
        at_tracks = np.sqrt(np.nanmean(np.array(runs['reference'].tracked_variance[FROM - 1:]), axis=0))
        m[f'{key0}_true_sigma_at_tracks_over_global'] = float(np.nanmean(at_tracks / truth_sd))
        if k == 0:
            first, first_sd = runs, seen
            uniform_err, uniform_vol = _median(runs['reference_uniform'])
            for name in pooled:  # printed: against the reference given one Sigma_x for the whole image
                err, vol = _median(runs[name])
                m[f'paper_{name}_err_over_reference_uniform'] = err / uniform_err
                m[f'paper_{name}_volume_over_reference_uniform'] = vol / uniform_vol
    for name, rows in pooled.items():
        key = f'paper_all_{name}'
        m[f'{key}_err_ratio'] = float(np.exp(np.mean([np.log(r['err_ratio']) for r in rows])))
        m[f'{key}_volume_ratio'] = float(np.exp(np.mean([np.log(r['volume_ratio']) for r in rows])))
        m[f'{key}_volume_deviation'] = abs(m[f'{key}_volume_ratio'] - 1.0)
        m[f'{key}_min_coverage'] = min(r['min_coverage'] for r in rows)
        m[f'{key}_sigma_error_90'] = max(r['sigma_error_90'] for r in rows)
        t[f'{key}_sigma_error_90'] = (m[f'{key}_sigma_error_90'], '<=', 0.15)
        t[f'{key}_err_ratio'] = (m[f'{key}_err_ratio'], '<=', 1.10)
        t[f'{key}_volume_deviation'] = (m[f'{key}_volume_deviation'], '<=', 0.25)
        t[f'{key}_min_coverage'] = (m[f'{key}_min_coverage'], '>=', 0.9)
    m['paper_seeds'] = float(seeds)
    return m, t, first, first_sd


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
        sig = np.array(run.sigma_image)
        if np.isfinite(sig).any():
            for v, style in enumerate(('-', '--')):
                ax[0].plot(np.arange(1, len(sig) + 1), sig[:, v].mean(axis=1), style, label=f'{name}, view {v}')
        k = np.arange(1, len(run.scores) + 1)
        ax[1].plot(k, run.series('median_relative'), label=name)
        ax[2].semilogy(k, np.array(run.volume) * 1e6, label=name)
        ax[3].plot(k, run.series('coverage'), label=name)
    ax[0].set_ylabel('sigma over the image (px, mean of x, y)')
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
    ap.add_argument('--seeds', type=int, default=3, help='realisations of the paper scene\'s sea (default 3)')
    args = ap.parse_args()
    metrics: dict[str, float] = {}
    targets: dict[str, tuple] = {}
    scenes = ('paper', 'growing_sea') if args.scene == 'all' else (args.scene,)
    for scene in scenes:
        if scene == 'paper':
            m, t, runs, truth_sd = static_scene(args.frames, args.size, args.workers, max(1, args.seeds))
        else:
            m, t, runs, truth_sd = growing_scene(args.frames, args.size, args.workers)
        plot(scene, runs, truth_sd)
        for key, value in m.items():
            print(f'{key}: {value:.4g}')
        metrics.update(m)
        targets.update(t)
    emit('online_distortion', metrics, targets)


if __name__ == '__main__':
    main()

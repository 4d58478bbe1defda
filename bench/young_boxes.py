"""Box coverage by track age: young tracks' boxes must be as honest as old ones' (issue 15, point 5).

Coverage is the share of published boxes (Alterman eq. 33, widened by the variance inflation of
temporally correlated distortion) that hold the true point, per n_frames bucket: 3, 4, 5, 6-10,
11-20, > 20. Nominal: 99 % (tau = 0.01); target: the smallest over the buckets of every case >= 0.9.

* Synthetic (no images, no tracker; a closed-form truth): exact flat projections ``x_flat(A)`` of
  the pool rig (``estimation.synthetic_tracks``) plus AR(1) distortion of known sigma (7 px, the
  paper's regime) and lag-1 (0.6: the paper's pool; 0.9: far more correlated than the default
  prior 0.7), a round of 60 births every 10 frames over 60 frames, fed to the track accumulator
  with the distortion model the pipeline uses (the long-tail mixture around the true Sigma_x).
  A third case has views whose distortions are correlated as in the lab tank (0.7 between the
  views, lag-1 0.37), given to the accumulator as ``distortion.cross_view`` would.
  Also printed: the mean squared error over the reported variance per bucket (1 when honest).
* Rendered (the whole pipeline): scenes rendered on the fly into bench/out/young_boxes/ (reused
  when their scenario is unchanged), replayed with config/pool_rig.yaml whose Sigma_x is set to
  the scene's own (the covariance of the sidecar's exact distorted minus flat pixels) and the
  default distortion.lag1, scored against the truth as ``report --truth`` does (each track's true
  point is what its birth pixel saw). Scenes: ``pool`` (the bundled one, sigma ~2.5 px, lag-1
  ~0.54), ``strong`` (pool with 7 cm peak to peak: sigma ~8 / 6 px) and, with ``--scenes ... slow``,
  ``slow`` (strong seen at 75 fps: lag-1 ~0.88).

Run: python bench/young_boxes.py [--frames 60] [--scenes pool strong slow] [--fresh]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from wavy_triangulation.cli import main as cli  # noqa: E402
from wavy_triangulation.estimation import DistortionModel  # noqa: E402
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points  # noqa: E402
from wavy_triangulation.estimation.track_accumulator import AccumulatorConfig, TrackAccumulator  # noqa: E402
from wavy_triangulation.param_file_edit import set_parameters  # noqa: E402
from wavy_triangulation.report.ground_truth import error_table, true_points  # noqa: E402
from wavy_triangulation.report.output_bag import read_output_bag  # noqa: E402
from wavy_triangulation.sim.scenario import SCENARIO_DIR  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / 'bench' / 'out' / 'young_boxes'
PARAMS = REPO / 'config' / 'pool_rig.yaml'
BUCKETS = (('3', 3, 3), ('4', 4, 4), ('5', 5, 5), ('6-10', 6, 10), ('11-20', 11, 20), ('>20', 21, 10 ** 9))
SCENES = {'pool': {}, 'strong': {'waves': {'peak_to_peak': 0.07}},
          'slow': {'waves': {'peak_to_peak': 0.07}, 'fps': 75}}


def buckets(n_frames: np.ndarray, values: np.ndarray) -> dict[str, tuple[float, int]]:
    """Mean of ``values`` and the count per n_frames bucket."""
    out = {}
    for name, lo, hi in BUCKETS:
        m = (n_frames >= lo) & (n_frames <= hi)
        out[name] = (float(values[m].mean()) if m.any() else float('nan'), int(m.sum()))
    return out


def synthetic(rho: float, *, cross_view: float = 0.0, sigma: float = 7.0, rounds: int = 6, per_round: int = 60,
              every: int = 10, frames: int = 60, seed: int = 0) -> tuple[dict, dict]:
    """Coverage and normalised squared error per bucket of the accumulator on AR(1) tracks."""
    cams = pool_rig()
    truth_models = [DistortionModel.isotropic(sigma)] * 2
    rng = np.random.default_rng(seed)
    pts = random_points(rng, cams, rounds * per_round, heights=(1.3, 1.9))
    tracks = make_tracks(rng, cams, pts, frames, truth_models, rho=rho, cross_view_correlation=cross_view)
    acc = TrackAccumulator(cams, [DistortionModel.isotropic(sigma, kind='mixture')] * 2,
                           AccumulatorConfig(cross_view=(cross_view, cross_view)))
    born = np.repeat(np.arange(rounds) * every, per_round)
    n, inside, z2 = [], [], []
    for f in range(frames):
        alive = np.flatnonzero(born <= f)
        b = acc.update(alive, tracks.pixels[alive, f - born[alive]])
        keep = b.usable & (b.n_frames >= 3)
        n.append(b.n_frames[keep])
        inside.append(((b.box_min <= pts[alive]) & (pts[alive] <= b.box_max)).all(axis=1)[keep])
        z2.append(((b.points - pts[alive]) ** 2 / np.einsum('mii->mi', b.covariance)).mean(axis=1)[keep])
    n_all = np.concatenate(n)
    return buckets(n_all, np.concatenate(inside).astype(float)), buckets(n_all, np.concatenate(z2))


def scene_bag(name: str, frames: int, fresh: bool) -> Path:
    """The scene's bag in bench/out/young_boxes/, rendered unless one of the same scenario is there."""
    spec = yaml.safe_load((SCENARIO_DIR / 'pool.yaml').read_text())
    for key, value in SCENES[name].items():
        spec[key] = {**spec[key], **value} if isinstance(value, dict) else value
    spec['name'], spec['frames'] = f'pool_{name}', frames
    OUT.mkdir(parents=True, exist_ok=True)
    scenario = OUT / f'{name}.yaml'
    bag = OUT / f'{name}_{frames}'
    sidecar = bag / 'ground_truth.json'
    if not fresh and sidecar.is_file() and json.loads(sidecar.read_text())['scenario'] == spec:
        return bag
    scenario.write_text(yaml.safe_dump(spec, sort_keys=False))
    assert cli(['simulate', str(scenario), '--output', str(bag), '--frames', str(frames), '--quiet',
                '--overwrite']) == 0
    return bag


def scene_sigma(sidecar: Path) -> list[np.ndarray]:
    """Per view, the covariance (2, 2) of the scene's exact distortions (distorted minus flat pixels)."""
    truth = json.loads(sidecar.read_text())
    d = np.array(truth['distorted_pixels'], dtype=float) - np.array(truth['flat_pixels'], dtype=float)
    d = d - np.nanmean(d, axis=0, keepdims=True)  # (F, V, P, 2)
    out = []
    for v in range(d.shape[1]):
        dv = d[:, v].reshape(-1, 2)
        out.append(np.cov(dv[np.isfinite(dv).all(axis=1)].T))
    return out


def rendered(name: str, frames: int, fresh: bool) -> tuple[dict, dict]:
    """Coverage and median relative error per bucket of the pipeline on a rendered scene."""
    bag = scene_bag(name, frames, fresh)
    sigma = scene_sigma(bag / 'ground_truth.json')
    params = OUT / f'{name}_params.yaml'
    values = {f'{cam}.distortion.covariance': [round(float(x), 4) for x in s.reshape(-1)]
              for cam, s in zip(('left', 'right'), sigma)}
    params.write_text(set_parameters(PARAMS.read_text(), values))
    out = OUT / f'{name}_{frames}_replay'
    assert cli(['replay', str(bag), '--params', str(params), '--output', str(out), '--quiet', '--overwrite']) == 0
    output = read_output_bag(out)
    table = error_table(output, true_points(output, bag / 'ground_truth.json'))
    errors = {}
    for bucket, lo, hi in BUCKETS:
        m = (table.n_frames >= lo) & (table.n_frames <= hi)
        errors[bucket] = (float(np.median(table.relative[m])) if m.any() else float('nan'), int(m.sum()))
    return buckets(table.n_frames, table.inside.astype(float)), errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--frames', type=int, default=60, help='frames of each rendered scene')
    parser.add_argument('--scenes', nargs='*', default=['pool', 'strong'], choices=sorted(SCENES))
    parser.add_argument('--fresh', action='store_true', help='render the scenes again')
    args = parser.parse_args()
    metrics: dict[str, float] = {}
    coverages = []
    for rho, cross in ((0.6, 0.0), (0.9, 0.0), (0.37, 0.7)):
        cov, z2 = synthetic(rho, cross_view=cross)
        case = f'synthetic_lag1_{rho:g}' + (f'_cross_view_{cross:g}' if cross else '')
        print(f'{case} (sigma 7 px, AR(1) lag-1 {rho}, prior 0.7, views correlated {cross}):')
        for bucket, (c, count) in cov.items():
            print(f'  n_frames {bucket:>5}: coverage {c:.3f}  squared error / variance {z2[bucket][0]:.2f}  '
                  f'({count} boxes)')
            metrics[f'{case}_coverage_{bucket}'] = c
            metrics[f'{case}_z2_{bucket}'] = z2[bucket][0]
            coverages.append(c)
    for name in args.scenes:
        cov, rel = rendered(name, args.frames, args.fresh)
        case = f'rendered_{name}'
        print(f'{case} ({args.frames} frames, replayed with its own Sigma_x):')
        for bucket, (c, count) in cov.items():
            print(f'  n_frames {bucket:>5}: coverage {c:.3f}  median relative error {100 * rel[bucket][0]:.2f} %  '
                  f'({count} boxes)')
            metrics[f'{case}_coverage_{bucket}'] = c
            metrics[f'{case}_boxes_{bucket}'] = float(count)
            if count:
                coverages.append(c)
    lowest = float(np.nanmin(coverages))
    metrics['min_coverage'] = lowest
    print(f'min coverage over the buckets n >= 3 of every case: {lowest:.3f}')
    emit('young_boxes', metrics, {'min_coverage': (lowest, '>=', 0.9)})


if __name__ == '__main__':
    main()

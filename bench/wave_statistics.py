"""Distortion statistics of the simulated pool waves against Alterman et al. 2017 §5.

The paper measured, on 40 tracked points of its stereo pool video (baseline
27.5 cm, cameras 15 cm deep, wind-driven waves of about 2 cm peak to peak), a
cross-view correlation of 0.12 (along the baseline) and 0.16 (across) and a lag-1
autocorrelation of about 0.6. Here the ``pool`` scenario's exact true pixels of
5x5 points per target are evaluated over 240 frames (8 s) for several wave seeds.
Targets: the seed-averaged lag-1 and cross-view correlation (mean over both image
axes) are of the paper's order, i.e. within a factor of about 2 of it:
0.45 <= lag-1 <= 0.75 and 0.06 <= cross-view <= 0.32. Also printed: sigma (px) and
the correlation times (to 1/e and to 0; the paper reports "about 9 frames").
A plot of the autocorrelation goes to bench/out/wave_statistics.png.

Run: python bench/wave_statistics.py [--frames N] [--seeds K]
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from wavy_triangulation.sim.distortion_statistics import measure  # noqa: E402
from wavy_triangulation.sim.scenario import load_scenario  # noqa: E402
from wavy_triangulation.sim.wave_surface import WaveSurface  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--frames', type=int, default=240)
    parser.add_argument('--seeds', type=int, default=3)
    args = parser.parse_args()
    base = load_scenario('pool')
    runs = []
    for seed in range(1, args.seeds + 1):
        params = dataclasses.replace(base.surface.parameters, seed=seed)
        sc = dataclasses.replace(base, surface=WaveSurface.from_parameters(params))
        st = measure(sc, frames=args.frames, show_progress=True)
        print(f'seed {seed}:\n{st.describe()}')
        runs.append(st)
    lag1 = np.array([r.lag1 for r in runs])
    cross = np.array([r.cross_view for r in runs])
    sigma = np.array([r.sigma_px for r in runs])
    acf = np.array([r.autocorrelation for r in runs])
    _plot(acf)
    metrics = {'lag1_mean': lag1.mean(), 'lag1_x': lag1[:, 0].mean(), 'lag1_y': lag1[:, 1].mean(),
               'cross_view_mean': cross.mean(), 'cross_view_x': cross[:, 0].mean(), 'cross_view_y': cross[:, 1].mean(),
               'sigma_px_x': sigma[..., 0].mean(), 'sigma_px_y': sigma[..., 1].mean(),
               'correlation_time_frames': np.mean([r.correlation_time_frames for r in runs]),
               'decorrelation_frames': np.mean([r.decorrelation_frames for r in runs]),
               'frames': args.frames, 'seeds': args.seeds}
    emit('wave_statistics', metrics, {
        'lag1_at_least': (metrics['lag1_mean'], '>=', 0.45), 'lag1_at_most': (metrics['lag1_mean'], '<=', 0.75),
        'cross_view_at_least': (metrics['cross_view_mean'], '>=', 0.06),
        'cross_view_at_most': (metrics['cross_view_mean'], '<=', 0.32)})


def _plot(acf: np.ndarray) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    out = Path(__file__).resolve().parent / 'out'
    out.mkdir(exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    lags = np.arange(acf.shape[1])
    for i, a in enumerate(acf):
        ax.plot(lags, a, lw=1, alpha=0.6, label=f'seed {i + 1}')
    ax.plot(lags, acf.mean(0), 'k', lw=2, label='mean')
    ax.axhline(np.exp(-1), color='grey', ls='--', lw=0.8)
    ax.axhline(0, color='grey', lw=0.8)
    ax.plot([1], [0.6], 'r*', ms=10, label='paper lag-1 ≈ 0.6')
    ax.set_xlabel('lag (frames at 30 fps)')
    ax.set_ylabel('autocorrelation of d(t)')
    ax.set_xlim(0, 30)
    ax.legend(fontsize=7)
    ax.set_title('pool: temporal autocorrelation of the true distortion')
    fig.tight_layout()
    fig.savefig(out / 'wave_statistics.png', dpi=120)
    plt.close(fig)


if __name__ == '__main__':
    main()

"""The report's figures (matplotlib, Agg): points with boxes, uncertainty over time, error vs frames."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .ground_truth import ErrorTable
from .output_bag import OutputFrames


def _plt():  # type: ignore[no-untyped-def]
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def points_with_boxes(frames: OutputFrames, path: Path, max_boxes: int = 150) -> None:
    """3D view of every track's last estimate, its box drawn as a wireframe, coloured by box size."""
    plt = _plt()
    last = frames.last_estimates()
    size = np.stack([last['x_max'] - last['x_min'], last['y_max'] - last['y_min'], last['z_max'] - last['z_min']], 1)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection='3d')
    sc = ax.scatter(last['x'], last['y'], last['z'], c=size.max(axis=1) * 100, cmap='RdYlGn_r', s=6)
    fig.colorbar(sc, ax=ax, shrink=0.6, label='largest box side (cm)')
    for row in last[np.argsort(size.max(axis=1))[:max_boxes]]:
        lo = np.array([row['x_min'], row['y_min'], row['z_min']])
        hi = np.array([row['x_max'], row['y_max'], row['z_max']])
        for axis in range(3):
            for a in (lo, hi):
                for b in (lo, hi):
                    p, q = a.copy(), a.copy()
                    o = [k for k in range(3) if k != axis]
                    p[o[1]] = q[o[1]] = b[o[1]]
                    p[axis], q[axis] = lo[axis], hi[axis]
                    ax.plot(*zip(p, q), color='grey', lw=0.3)
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_zlabel('z (m, up)')
    ax.set_title(f'{len(last)} tracks: last estimates and uncertainty boxes')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def uncertainty_over_time(frames: OutputFrames, path: Path) -> None:
    """Median box volume and published points per frame (cf. Alterman Fig. 18, bottom)."""
    plt = _plt()
    t = (frames.stamps_ns - frames.stamps_ns[0]) / 1e9
    vol = [np.median((c['x_max'] - c['x_min']) * (c['y_max'] - c['y_min']) * (c['z_max'] - c['z_min'])) * 1e6
           if len(c) else np.nan for c in frames.clouds]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(t, vol, 'b.-', label='median box volume')
    ax.set_xlabel('time (s)')
    ax.set_ylabel('box volume (cm$^3$)')
    ax2 = ax.twinx()
    ax2.plot(t, frames.n_points, 'g-', alpha=0.5, label='points published')
    ax2.set_ylabel('points published', color='g')
    ax.set_title('uncertainty volume over time')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def error_vs_frames(table: ErrorTable, path: Path) -> None:
    """Median and 10-90 % relative error, and box coverage, against frames accumulated."""
    plt = _plt()
    ns = np.unique(table.n_frames)
    med = np.array([np.median(table.relative[table.n_frames == n]) for n in ns]) * 100
    lo = np.array([np.percentile(table.relative[table.n_frames == n], 10) for n in ns]) * 100
    hi = np.array([np.percentile(table.relative[table.n_frames == n], 90) for n in ns]) * 100
    cov = np.array([table.inside[table.n_frames == n].mean() for n in ns]) * 100
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].fill_between(ns, lo, hi, alpha=0.3, label='10-90 %')
    ax[0].plot(ns, med, 'k.-', label='median')
    ax[0].set_xscale('log')
    ax[0].set_yscale('log')
    ax[0].set_xlabel('frames accumulated')
    ax[0].set_ylabel('relative 3D error (%)')
    ax[0].legend()
    ax[1].plot(ns, cov, 'g.-')
    ax[1].axhline(100 * (1 - 0.01), color='grey', ls='--', lw=0.8)
    ax[1].set_xscale('log')
    ax[1].set_ylim(0, 101)
    ax[1].set_xlabel('frames accumulated')
    ax[1].set_ylabel('truth inside the box (%)')
    from matplotlib.ticker import ScalarFormatter
    for a in ax:
        a.xaxis.set_major_formatter(ScalarFormatter())
        a.xaxis.set_minor_formatter(ScalarFormatter())
    ax[0].yaxis.set_major_formatter(ScalarFormatter())
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

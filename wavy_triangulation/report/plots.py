"""The report's figures (matplotlib, Agg): points with boxes, the rig's trajectory (with a pose source),
uncertainty over time, error vs frames, the online distortion statistics over time (with their statuses)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..estimation.autocorrelation import variance_inflation
from ..geometry.rotations import quaternion_to_matrix
from .distortion import DistortionSeries, TrueSigma, true_sigma, warn_intervals
from .ground_truth import ErrorTable
from .output_bag import OutputFrames
from .truth_file import GroundTruth


def _plt():  # type: ignore[no-untyped-def]
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The 12 edges of the axis-aligned box [lo, hi] as point pairs."""
    edges = []
    for axis in range(3):
        o = [k for k in range(3) if k != axis]
        for a in (lo, hi):
            for b in (lo, hi):
                p, q = a.copy(), a.copy()
                p[o[1]] = q[o[1]] = b[o[1]]
                p[axis], q[axis] = lo[axis], hi[axis]
                edges.append((p, q))
    return edges


def _target_outline(target: object) -> np.ndarray:
    """The 5 corners (closed) of a planar target's rectangle, (5, 3)."""
    c = np.asarray(target.center, dtype=np.float64)  # type: ignore[attr-defined]
    n = np.asarray(target.normal, dtype=np.float64)  # type: ignore[attr-defined]
    u = np.asarray(target.u_axis, dtype=np.float64)  # type: ignore[attr-defined]
    v = np.cross(n, u)
    w, h = (float(s) / 2 for s in target.size)  # type: ignore[attr-defined]
    corners = [c + su * w * u + sv * h * v for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))]
    return np.array(corners)


def _equal_scale(ax, points: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    """Axis limits with one scale on x, y and z (a cube around the points)."""
    lo, hi = np.nanmin(points, axis=0), np.nanmax(points, axis=0)
    mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-3) * 1.05
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))


def points_with_boxes(frames: OutputFrames, path: Path, name: str, truth: GroundTruth | None = None,
                      true_points: dict[int, np.ndarray] | None = None, max_boxes: int = 60) -> None:
    """3D view, one scale on every axis, of every track's last estimate coloured by box size, the boxes
    of ``max_boxes`` of them spread evenly over the box sizes, and (with a truth) the targets' outlines
    and the tracks' true points."""
    plt = _plt()
    last = frames.last_estimates()
    size = np.stack([last['x_max'] - last['x_min'], last['y_max'] - last['y_min'], last['z_max'] - last['z_min']], 1)
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection='3d')
    extent = [np.zeros((0, 3))]
    if len(last):
        est = np.stack([last['x'], last['y'], last['z']], axis=1).astype(np.float64)
        extent.append(est)
        sc = ax.scatter(*est.T, c=size.max(axis=1) * 100, cmap='RdYlGn_r', s=6, label='estimate (last of each track)')
        fig.colorbar(sc, ax=ax, shrink=0.55, pad=0.02, label='largest box side, full width (cm)')
        order = np.argsort(size.max(axis=1))
        shown = order[np.unique(np.linspace(0, len(order) - 1, min(max_boxes, len(order))).round().astype(int))]
        box_label = f'uncertainty box ({len(shown)} of {len(last)}, evenly spread in size)'
        for j, row in enumerate(last[shown]):
            lo = np.array([row['x_min'], row['y_min'], row['z_min']], dtype=np.float64)
            hi = np.array([row['x_max'], row['y_max'], row['z_max']], dtype=np.float64)
            for e, (p, q) in enumerate(_box_edges(lo, hi)):
                first = j == 0 and e == 0
                ax.plot(*zip(p, q), color='0.35', lw=0.5,
                        label=box_label if first else None)
    if truth is not None:
        frame = min(truth.frames - 1, int(round((frames.stamps_ns[-1] - truth.start_ns) * truth.fps / 1e9)))
        for i, target in enumerate(truth.scenario.scene_at(max(frame, 0)).targets):
            outline = _target_outline(target)
            ax.plot(*outline.T, color='tab:blue', lw=1.2, label='true target (ground truth)' if i == 0 else None)
        if true_points:
            tp = np.array(list(true_points.values()))
            ax.scatter(*tp.T, marker='x', color='k', s=8, lw=0.6, label='true point of each track')
            extent.append(tp)
    pts = np.concatenate(extent)
    if len(pts):
        _equal_scale(ax, pts)
    ax.set_xlabel('x (m)')
    ax.set_ylabel('y (m)')
    ax.set_zlabel('z (m, up)')
    ax.set_title(f'{name}: last estimates of {len(last)} tracks and their uncertainty boxes\n'
                 f'({frames.frame_id or "rig"} frame, equal scale on all axes)', fontsize=10)
    if len(last) or truth is not None:
        ax.legend(loc='upper left', fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def rig_trajectory(frames: OutputFrames, path: Path, name: str, max_arrows: int = 20) -> None:
    """The rig's poses of ``frames.trajectory`` (the output's rig_pose): a top view (x-y, one scale, the
    rig's heading -- its x axis -- drawn at ``max_arrows`` poses spread evenly) and z over time."""
    traj = frames.trajectory
    if traj is None or not len(traj):
        raise ValueError('rig_trajectory: the output has no rig poses')
    plt = _plt()
    t = (traj.stamps_ns - traj.stamps_ns[0]) / 1e9
    p = traj.positions
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.4), gridspec_kw={'width_ratios': [1, 1.3]})
    ax[0].plot(p[:, 0], p[:, 1], '-', color='0.6', lw=0.8)
    sc = ax[0].scatter(p[:, 0], p[:, 1], c=t, cmap='viridis', s=6, zorder=3)
    fig.colorbar(sc, ax=ax[0], shrink=0.8, label='time since the first pose (s)')
    ax[0].plot(*p[0, :2], 'go', ms=6, label='first pose')
    ax[0].plot(*p[-1, :2], 'rs', ms=6, label='last pose')
    shown = np.unique(np.linspace(0, len(traj) - 1, min(max_arrows, len(traj))).round().astype(int))
    heading = quaternion_to_matrix(traj.quaternions[shown])[:, :, 0]  # the rig's x axis in the world
    mid = (p[:, :2].min(axis=0) + p[:, :2].max(axis=0)) / 2
    half = max(float(np.ptp(p[:, :2], axis=0).max()) / 2 * 1.15, 0.05)  # a still rig: a 10 cm square
    ax[0].quiver(p[shown, 0], p[shown, 1], heading[:, 0], heading[:, 1], angles='xy', scale_units='xy',
                 scale=1 / (0.15 * half), width=0.004, color='tab:orange', label="rig's x axis (heading)")
    ax[0].set_xlim(mid[0] - half, mid[0] + half)
    ax[0].set_ylim(mid[1] - half, mid[1] + half)
    ax[0].set_aspect('equal')
    ax[0].set_xlabel('x (m)')
    ax[0].set_ylabel('y (m)')
    ax[0].set_title('top view', fontsize=10)
    ax[0].legend(fontsize=8, loc='best')
    ax[1].plot(t, p[:, 2], 'b.-', ms=3, lw=0.8)
    z_mid, z_half = (p[:, 2].min() + p[:, 2].max()) / 2, max(float(np.ptp(p[:, 2])) / 2 * 1.15, 0.01)
    ax[1].set_ylim(z_mid - z_half, z_mid + z_half)
    ax[1].ticklabel_format(axis='y', useOffset=False)
    ax[1].set_xlabel('time since the first pose (s)')
    ax[1].set_ylabel('z (m, up)')
    ax[1].set_title('rig origin height', fontsize=10)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(f'{name}: the rig in the world frame {traj.frame_id!r} ({len(traj)} poses)', fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def uncertainty_over_time(frames: OutputFrames, path: Path, name: str) -> None:
    """Median box volume and published points per frame (cf. Alterman Fig. 18, bottom)."""
    plt = _plt()
    t = (frames.stamps_ns - frames.stamps_ns[0]) / 1e9
    vol = np.array([np.median((c['x_max'] - c['x_min']) * (c['y_max'] - c['y_min']) * (c['z_max'] - c['z_min']))
                    * 1e6 if len(c) else np.nan for c in frames.clouds])
    fig, ax = plt.subplots(figsize=(8, 3.8))
    h1 = ax.semilogy(t, vol, 'b.-', label='median box volume over the points of the frame')
    ax.set_xlabel('time since the first frame (s)')
    ax.set_ylabel('box volume (cm$^3$, full box)', color='b')
    ax2 = ax.twinx()
    h2 = ax2.plot(t, frames.n_points, 'g-', alpha=0.6, label='points published')
    ax2.set_ylabel('points published', color='g')
    ax2.set_ylim(0, max(1, int(frames.n_points.max())) * 1.1)
    ax.legend(h1 + h2, [h.get_label() for h in h1 + h2], loc='upper right', fontsize=8)
    ax.set_title(f'{name}: uncertainty volume over time', fontsize=10)
    ax.grid(alpha=0.3, which='both')
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def reference_curve(ns: np.ndarray, medians: np.ndarray, autocorrelation: tuple[float, ...] = ()) -> \
        tuple[np.ndarray, str]:
    """``c / sqrt(N_eff(N))`` scaled to ``medians`` (geometric mean ratio) and its label; ``N_eff = N / VIF(N)``
    from the truth's autocorrelation of the distortion (its initial positive lags), else ``N``."""
    ns = np.asarray(ns, dtype=np.float64)
    rho = np.asarray(autocorrelation, dtype=np.float64)
    if rho.size > 1:
        cut = np.nonzero(rho[1:] <= 0)[0]
        rho = rho[:1 + cut[0]] if cut.size else rho
        n_eff = ns / variance_inflation(rho, ns)
        label = r'$\propto 1/\sqrt{N_\mathrm{eff}}$' + " (N_eff from the truth's wave autocorrelation)"
    else:
        n_eff, label = ns, r'$\propto 1/\sqrt{N}$'
    shape = 1 / np.sqrt(n_eff)
    ok = np.isfinite(medians) & (medians > 0)
    scale = float(np.exp(np.mean(np.log(medians[ok] / shape[ok])))) if ok.any() else 1.0
    return scale * shape, label


def error_vs_frames(table: ErrorTable, path: Path, name: str, autocorrelation: tuple[float, ...] = (),
                    nominal: float = 0.99) -> None:
    """Median and 10-90 % relative error with a 1/sqrt(N_eff) reference, and box coverage with its nominal
    level, against frames accumulated."""
    plt = _plt()
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter, ScalarFormatter
    ns = np.unique(table.n_frames)
    med = np.array([np.median(table.relative[table.n_frames == n]) for n in ns]) * 100
    lo = np.array([np.percentile(table.relative[table.n_frames == n], 10) for n in ns]) * 100
    hi = np.array([np.percentile(table.relative[table.n_frames == n], 90) for n in ns]) * 100
    cov = np.array([table.inside[table.n_frames == n].mean() for n in ns]) * 100
    count = np.array([(table.n_frames == n).sum() for n in ns])
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].fill_between(ns, lo, hi, alpha=0.3, label='10-90 % of estimates')
    ax[0].plot(ns, med, 'k.-', label='median')
    ref, ref_label = reference_curve(ns, med, autocorrelation)
    ax[0].plot(ns, ref, 'r--', lw=1, label=ref_label + ',\nscaled to the medians')
    ax[0].set_xscale('log')
    ax[0].set_yscale('log')
    ax[0].set_xlabel('frames accumulated N')
    ax[0].set_ylabel('relative 3D error (% of range)')
    ax[0].set_title('error of the estimates', fontsize=10)
    ax[0].legend(fontsize=8)
    ax[1].plot(ns, cov, 'g.-', label='truth inside the box')
    ax[1].axhline(100 * nominal, color='r', ls='--', lw=1, label=f'nominal {100 * nominal:.0f} %')
    ax[1].set_xscale('log')
    bottom = min(float(np.min(cov)), 100 * nominal) if len(cov) else 100 * nominal
    pad = max(1.0, (100 - bottom) * 0.1)
    ax[1].set_ylim(max(0.0, bottom - pad), 100 + pad / 2)
    ax[1].set_xlabel('frames accumulated N')
    ax[1].set_ylabel('estimates whose box holds the truth (%)')
    ax[1].set_title(f'box coverage ({int(count.sum())} estimates, {int(count.min())}-{int(count.max())} per N)'
                    if len(count) else 'box coverage', fontsize=10)
    ax[1].legend(fontsize=8, loc='lower right')
    for a in ax:
        a.xaxis.set_major_formatter(ScalarFormatter())
        a.xaxis.set_minor_formatter(ScalarFormatter())
        a.grid(alpha=0.3, which='both')
    ax[0].yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax[0].yaxis.set_major_formatter(FormatStrFormatter('%g'))
    ax[0].yaxis.set_minor_formatter(NullFormatter())
    fig.suptitle(f'{name}: against the ground truth', fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


WARN_COLOR = 'tab:red'  # the cameras are C0, C1, ...: not one of theirs


def _shade_warn(axes, intervals: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    """Shade the WARN ``intervals`` (S, 2) (s) on every axis; the first one's first labelled for the legend."""
    for a, ax in enumerate(axes):
        for k, (start, end) in enumerate(intervals):
            ax.axvspan(start, end, color=WARN_COLOR, alpha=0.15, lw=0,
                       label='WARN: a sudden change being followed' if a == 0 and k == 0 else None)


def _plot_sigma(ax, series: DistortionSeries, truth: TrueSigma | None) -> None:  # type: ignore[no-untyped-def]
    """Each camera's sigma x (solid) and y (dashed) over time, one colour per camera; the true sigma thin."""
    t = series.seconds
    for c, cam in enumerate(series.cameras):
        color = f'C{c}'
        ax.plot(t, cam.sigma_px[:, 0], '-', color=color, lw=1.3, label=f'{cam.name}: sigma x')
        ax.plot(t, cam.sigma_px[:, 1], '--', color=color, lw=1.3, label=f'{cam.name}: sigma y')
        if truth is not None:
            ax.plot(truth.seconds, truth.sigma_px[:, c, 0], '-', color=color, lw=0.7, alpha=0.5,
                    label=f'{cam.name}: true sigma x')
            ax.plot(truth.seconds, truth.sigma_px[:, c, 1], '--', color=color, lw=0.7, alpha=0.5,
                    label=f'{cam.name}: true sigma y')
    ax.set_ylabel('distortion sigma (px)')
    ax.set_ylim(bottom=0)
    ax.set_title('Sigma_x: standard deviation along image x and y' +
                 (' (thin: the ground truth per frame)' if truth is not None else ''), fontsize=10)


def _plot_correlations(ax, series: DistortionSeries) -> None:  # type: ignore[no-untyped-def]
    """Each camera's lag-1 temporal correlation (solid) and x-y correlation (dotted) over time."""
    t = series.seconds
    for c, cam in enumerate(series.cameras):
        ax.plot(t, cam.lag1, '-', color=f'C{c}', lw=1.3, label=f'{cam.name}: lag-1')
        ax.plot(t, cam.xy_correlation, ':', color=f'C{c}', lw=1.0, label=f'{cam.name}: x-y correlation')
    ax.axhline(0.0, color='0.5', lw=0.6)
    ax.set_xlabel('time since the first frame (s)')
    ax.set_ylabel('correlation')
    ax.set_title('lag-1 temporal correlation (and x-y correlation, dotted)', fontsize=10)


def distortion_over_time(series: DistortionSeries, path: Path, name: str, truth: GroundTruth | None = None) -> None:
    """The online distortion statistics per camera over time: sigma x and y (with the truth's per-frame sigma
    when the sidecar has it), the lag-1 and x-y correlations below; the WARN stretches shaded."""
    if not len(series):
        raise ValueError('distortion_over_time: the output has no distortion statuses')
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(9, 6.4), sharex=True, gridspec_kw={'height_ratios': [1.4, 1]})
    _plot_sigma(ax[0], series, true_sigma(truth, series))
    _plot_correlations(ax[1], series)
    _shade_warn(list(ax), warn_intervals(series))
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc='best', ncol=2)
    fig.suptitle(f'{name}: the distortion statistics in use, estimated online ({len(series)} frames, '
                 f'{int(series.warn.sum())} in WARN)', fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

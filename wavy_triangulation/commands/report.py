"""Summarise an output bag of wavy-triangulation (replay, or a recording of the node).

Prints a summary table (frames, points per frame, tracks, box sizes, frames per
track) and writes PNG plots: the tracks' last estimates with their uncertainty
boxes in 3D, and the uncertainty volume over time (Alterman Fig. 18, bottom). With
--truth (a simulated bag's ground_truth.json) also the 3D error and box coverage
against frames accumulated, in a table and a plot.

example:
  wavy-triangulation report /tmp/pool_out --truth bags/pool/ground_truth.json --output /tmp/pool_report
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ..report import plots
from ..report.ground_truth import error_table, true_points
from ..report.output_bag import read_output_bag


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='output bag (rosbag2 directory or .mcap) with /wavy_triangulation/points')
    parser.add_argument('--truth', default=None, help='ground_truth.json of the simulated input bag')
    parser.add_argument('--output', default=None, help='directory for summary.md, summary.json and the plots')


def _summary(frames, table) -> tuple[list[str], dict[str, float]]:  # type: ignore[no-untyped-def]
    last = frames.last_estimates()
    size = np.stack([last['x_max'] - last['x_min'], last['y_max'] - last['y_min'],
                     last['z_max'] - last['z_min']], axis=1) * 100
    nums = {'frames': float(len(frames.clouds)), 'points_per_frame_mean': float(frames.n_points.mean()),
            'points_per_frame_max': float(frames.n_points.max()), 'tracks': float(len(last)),
            'frames_per_track_median': float(np.median(last['n_frames'])) if len(last) else 0.0}
    for k, axis in enumerate('xyz'):
        nums[f'box_{axis}_cm_median'] = float(np.median(size[:, k])) if len(last) else float('nan')
    rows = ['| quantity | value |', '|---|---|'] + [f'| {k} | {v:.4g} |' for k, v in nums.items()]
    if table is not None:
        rows += ['', '| frames accumulated | estimates | median error (cm) | median relative error (%) | '
                 'truth in box (%) |', '|---|---|---|---|---|']
        for n in (1, 2, 4, 8, 16, 24, 32, 64):
            t = table.at_frames(n)
            if len(t.ids):
                rows.append(f'| {n} | {len(t.ids)} | {100 * np.median(t.error_m):.2f} | '
                            f'{100 * np.median(t.relative):.2f} | {100 * t.inside.mean():.1f} |')
                nums[f'relative_error_median_at_{n}'] = float(np.median(t.relative))
                nums[f'coverage_at_{n}'] = float(t.inside.mean())
        nums['coverage_all'] = float(table.inside.mean())
    return rows, nums


def run(args: argparse.Namespace) -> int:
    frames = read_output_bag(args.bag)
    table = None
    if args.truth:
        truth = true_points(frames, args.truth)
        table = error_table(frames, truth)
    rows, nums = _summary(frames, table)
    print('\n'.join(rows))
    if args.output:
        out = Path(args.output)
        out.mkdir(parents=True, exist_ok=True)
        (out / 'summary.md').write_text('\n'.join(rows) + '\n')
        (out / 'summary.json').write_text(json.dumps(nums, indent=1))
        plots.points_with_boxes(frames, out / 'points_and_boxes.png')
        plots.uncertainty_over_time(frames, out / 'uncertainty_over_time.png')
        if table is not None:
            plots.error_vs_frames(table, out / 'error_vs_frames.png')
        print(f'wrote {out}/summary.md, summary.json and plots')
    return 0

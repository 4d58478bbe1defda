"""Summarise an output bag of wavy-triangulation (replay, or a recording of the node).

Prints a summary table (frames, points per frame, tracks, box sizes, frames per
track) and writes PNG plots: the tracks' last estimates with their uncertainty
boxes in 3D, the rig's trajectory when the output has its poses (a pose source:
wavy_triangulation/rig_pose; top view and height over time), and the uncertainty volume
over time (Alterman Fig. 18, bottom). With
--truth (a simulated bag's ground_truth.json, checked to be the truth of this
output: stamps, cameras, scene) also the 3D error and box coverage against frames
accumulated, in a table and a plot.

example:
  wavy-triangulation report /tmp/pool_out --truth bags/pool/ground_truth.json --output /tmp/pool_report
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from ..errors import OutputError
from ..report import plots
from ..report.ground_truth import ErrorTable, birth_truth, error_table
from ..report.output_bag import OutputFrames, read_output_bag
from ..report.summary import NOMINAL_COVERAGE, Report, Sources, build_report, stdout_text, summary_markdown
from ..report.truth_file import GroundTruth, load_truth
from ..report.truth_match import camera_info_topics, check_truth_matches


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='output bag (rosbag2 directory or .mcap) with /wavy_triangulation/points')
    parser.add_argument('--truth', default=None,
                        help='ground_truth.json of the simulated input bag (refused if it does not match the output)')
    parser.add_argument('--params', default=None,
                        help='parameter file the output was made with (only named in summary.md)')
    parser.add_argument('--output', default=None, help='directory for summary.md, summary.json and the plots')


def run(args: argparse.Namespace) -> int:
    truth = load_truth(args.truth) if args.truth else None
    frames = read_output_bag(args.bag, camera_info_topics(truth) if truth else ())
    table = match = truth_points = None
    if truth is not None:
        births = birth_truth(frames, truth)
        match = check_truth_matches(frames, truth, births, args.bag)
        truth_points = {int(i): p for i, p in zip(births.ids, births.points) if (p == p).all()}
        table = error_table(frames, truth_points, ground=truth)
        for note in match.notes:
            print(f'wavy-triangulation report: note: {note}', file=sys.stderr)
    report = build_report(frames, table)
    print(stdout_text(report))
    if args.output:
        src = Sources.of(frames, str(args.bag), args.params, truth, match)
        out = Path(args.output)
        try:
            _write_report(out, frames, report, table, src, truth, truth_points)
        except OSError as exc:
            raise OutputError(f'--output {out}: cannot write the report there ({exc.strerror or exc})') from None
    return 0


def _write_report(out: Path, frames: OutputFrames, report: Report, table: ErrorTable | None, src: Sources,
                  truth: GroundTruth | None, truth_points: dict[int, np.ndarray] | None) -> None:
    """The plots, ``summary.md`` and ``summary.json`` into ``out`` (made if missing)."""
    out.mkdir(parents=True, exist_ok=True)
    plots.points_with_boxes(frames, out / 'points_and_boxes.png', src.name, truth, truth_points)
    written = ['points_and_boxes.png']
    if frames.trajectory is not None:
        plots.rig_trajectory(frames, out / 'rig_trajectory.png', src.name)
        written.append('rig_trajectory.png')
    plots.uncertainty_over_time(frames, out / 'uncertainty_over_time.png', src.name)
    written.append('uncertainty_over_time.png')
    if frames.distortion is not None:
        plots.distortion_over_time(frames.distortion, out / 'distortion_sigma.png', src.name, truth)
        written.append('distortion_sigma.png')
    if table is not None:
        plots.error_vs_frames(table, out / 'error_vs_frames.png', src.name,
                              truth.autocorrelation if truth else (), NOMINAL_COVERAGE)
        written.append('error_vs_frames.png')
    (out / 'summary.md').write_text(summary_markdown(report, src, frames, written), encoding='utf-8')
    (out / 'summary.json').write_text(json.dumps(report.numbers, indent=1))
    print(f'wrote {out}/summary.md, summary.json and {", ".join(written)}')

"""The report's numbers and its text: the tables (stdout), ``summary.md`` and ``summary.json``."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..outputs.topics import INPUT_BAG_KEY, PARAMS_KEY
from .distortion import DistortionSeries, runs
from .ground_truth import ErrorTable
from .output_bag import OutputFrames
from .truth_file import GroundTruth
from .truth_match import TruthMatch

FRAME_ROWS = (1, 2, 4, 8, 16, 24, 32, 64)
NOMINAL_COVERAGE = 0.99  # the box bounds {X : likelihood >= tau x its maximum}, tau = 0.01 (eq. 33)
PLOTS = (('points_and_boxes.png', 'every track\'s last estimate and its uncertainty box in 3D'),
         ('rig_trajectory.png', "the rig's trajectory in the world frame: top view and height over time "
          '(with a pose source)'),
         ('uncertainty_over_time.png', 'median box volume and points published per frame'),
         ('error_vs_frames.png', 'error and box coverage against the frames accumulated (with --truth)'),
         ('distortion_sigma.png', 'the distortion statistics estimated online over time: sigma x, y and the lag-1 '
          'per camera, WARN stretches shaded (with distortion statuses in /diagnostics)'))


@dataclass
class Sources:
    """What the report is about: the output ``bag``, and where known the ``input_bag`` it was made
    from, the ``params`` file, the ``truth`` and how it matched."""

    bag: str
    input_bag: str | None = None
    params: str | None = None
    truth: GroundTruth | None = None
    match: TruthMatch | None = None

    @staticmethod
    def of(frames: OutputFrames, bag: str, params: str | None, truth: GroundTruth | None,
           match: TruthMatch | None) -> 'Sources':
        """``params`` given on the command line wins over the one the output bag records."""
        return Sources(bag, frames.custom_data.get(INPUT_BAG_KEY),
                       params or frames.custom_data.get(PARAMS_KEY), truth, match)

    @property
    def name(self) -> str:
        """The output bag's name (its directory or file stem), for titles."""
        return Path(self.bag.rstrip('/')).stem or self.bag


@dataclass
class Report:
    """The report's tables as markdown lines (``output_rows``, ``truth_rows``) and ``numbers``."""

    output_rows: list[str]
    truth_rows: list[str] = field(default_factory=list)
    numbers: dict[str, float] = field(default_factory=dict)


OUTPUT_SENTENCE = ('Counts are over the whole output bag. Box sides are full widths (max − min, not half widths) '
                   'of each track\'s last published box, in cm, median over the tracks; frames per track is the '
                   'number of frames in each track\'s last estimate, median over the tracks.')
TRUTH_SENTENCE = ('Each row takes the estimates published when their track had accumulated that many frames '
                  '(about one per track). Error is the 3D distance from the estimate to the true point its first '
                  'left-view pixel saw; relative error is that distance over the true point\'s range from the rig '
                  'origin; both are medians over the row\'s estimates. Truth in box is the share of them whose box '
                  f'contains the true point (nominal {100 * NOMINAL_COVERAGE:.0f} %).')


def build_report(frames: OutputFrames, table: ErrorTable | None) -> Report:
    """The tables and numbers of the output bag (and of its errors against the truth, when given)."""
    last = frames.last_estimates()
    size = np.stack([last['x_max'] - last['x_min'], last['y_max'] - last['y_min'],
                     last['z_max'] - last['z_min']], axis=1) * 100
    nums = {'frames': float(len(frames.clouds)), 'points_per_frame_mean': float(frames.n_points.mean()),
            'points_per_frame_max': float(frames.n_points.max()), 'tracks': float(len(last)),
            'frames_per_track_median': float(np.median(last['n_frames'])) if len(last) else 0.0}
    labels = {'frames': 'frames (point clouds)', 'points_per_frame_mean': 'points per frame, mean',
              'points_per_frame_max': 'points per frame, max', 'tracks': 'tracks (distinct ids)',
              'frames_per_track_median': 'frames per track, median'}
    for k, axis in enumerate('xyz'):
        nums[f'box_{axis}_cm_median'] = float(np.median(size[:, k])) if len(last) else float('nan')
        labels[f'box_{axis}_cm_median'] = f'box side {axis}, full width (cm), median'
    report = Report(['| quantity | value |', '|---|---|'] + [f'| {labels[k]} | {v:.4g} |' for k, v in nums.items()],
                    numbers=nums)
    if table is None:
        return report
    rows = ['| frames accumulated | estimates | median error (cm) | median relative error (%) | truth in box (%) |',
            '|---|---|---|---|---|']
    for n in FRAME_ROWS:
        t = table.at_frames(n)
        if len(t.ids):
            rows.append(f'| {n} | {len(t.ids)} | {100 * np.median(t.error_m):.2f} | '
                        f'{100 * np.median(t.relative):.2f} | {100 * t.inside.mean():.1f} |')
            nums[f'relative_error_median_at_{n}'] = float(np.median(t.relative))
            nums[f'coverage_at_{n}'] = float(t.inside.mean())
    nums['coverage_all'] = float(table.inside.mean())
    rows += ['', f'Over all {len(table.ids)} estimates with a known true point: truth in box '
                 f'{100 * table.inside.mean():.1f} %.']
    report.truth_rows = rows
    return report


def stdout_text(report: Report) -> str:
    """What ``report`` prints: the tables, each after its sentence."""
    parts = [OUTPUT_SENTENCE, '', *report.output_rows]
    if report.truth_rows:
        parts += ['', TRUTH_SENTENCE, '', *report.truth_rows]
    return '\n'.join(parts)


def _sources_lines(src: Sources, n_estimates: int, frames: OutputFrames) -> list[str]:
    span = (frames.stamps_ns[-1] - frames.stamps_ns[0]) / 1e9 if len(frames.stamps_ns) else 0.0
    lines = [f'- output bag: `{src.bag}` ({len(frames.clouds)} frames over {span:.2f} s, {n_estimates} estimates)',
             f'- input bag: `{src.input_bag}`' if src.input_bag else
             '- input bag: not recorded in the output bag',
             f'- parameter file: `{src.params}`' if src.params else
             '- parameter file: not recorded (pass `--params` to name it)']
    if src.truth is not None:
        t = src.truth
        lines.append(f'- ground truth: `{t.path}` (scenario {t.name}, {t.frames} frames at {t.fps:g} fps)')
        if src.match is not None:
            m = src.match
            cams = f'cameras from {", ".join(f"`{c}`" for c in m.cameras_checked)}' if m.cameras_checked else \
                'cameras not checked (the output bag has no CameraInfo: `replay --with-inputs` copies it)'
            lines.append(f'- checked against the output: stamps ({m.frames} frames), scene '
                         f'({m.births_checked} track births), {cams}')
            lines += [f'- note: {n}' for n in m.notes]
    else:
        lines.append('- ground truth: none given (`--truth`), so no errors or coverage')
    return lines


DISTORTION_SENTENCE = ('The distortion statistics the estimators used, as the output\'s /diagnostics status '
                       '"wavy_triangulation: distortion" logged them each frame (4 significant digits): per camera the '
                       'standard deviation of the distortion along image x and y (px) at the first and the last frame, '
                       'the lag-1 temporal correlation at the last frame, and the frames in WARN (a sudden change of '
                       'the distortion in that camera, e.g. a boat wake, being followed).')


def distortion_rows(series: DistortionSeries) -> list[str]:
    """The distortion section's table (one row per camera) and a line on the WARN stretches."""
    rows = ['| camera | sigma x, first (px) | sigma y, first (px) | sigma x, last (px) | sigma y, last (px) '
            '| lag-1, last | frames in WARN |', '|---|---|---|---|---|---|---|']
    for cam in series.cameras:
        first, last = cam.sigma_px[0], cam.sigma_px[-1]
        rows.append(f'| {cam.name} | {first[0]:.4g} | {first[1]:.4g} | {last[0]:.4g} | {last[1]:.4g} | '
                    f'{cam.lag1[-1]:.4g} | {int(cam.sudden.sum())} |')
    stretches = len(runs(series.warn))
    warn = f'{int(series.warn.sum())} in WARN, in {stretches} stretch{"es" if stretches > 1 else ""}' \
        if stretches else 'none in WARN'
    rows += ['', f'Over {len(series)} frames ({float(series.seconds[-1]):.2f} s): {warn}.']
    return rows


def summary_markdown(report: Report, src: Sources, frames: OutputFrames, plots: list[str]) -> str:
    """``summary.md``: title, what it is about, each table after its sentence, links to the plots."""
    n_est = int(frames.n_points.sum())
    md = [f'# wavy-triangulation report: {src.name}', '', *_sources_lines(src, n_est, frames), '',
          '## Output', '', OUTPUT_SENTENCE, '', *report.output_rows, '']
    if report.truth_rows:
        md += ['## Against the ground truth', '', TRUTH_SENTENCE, '', *report.truth_rows, '']
    if frames.distortion is not None:
        md += ['## Distortion statistics (online)', '', DISTORTION_SENTENCE, '', *distortion_rows(frames.distortion),
               '']
    md += ['## Plots', '']
    md += [f'- [{desc}]({name})' for name, desc in PLOTS if name in plots]
    return '\n'.join(md) + '\n'

"""Render a simulation scenario into a recorded rosbag2 (MCAP) bag with its ground truth.

SCENARIO is a bundled name (pool, calm, buoy, drift, ...) or a path to a scenario YAML. The
bag directory gets the camera topics of docs/architecture.md, the rig's sensors (pressure
and IMU; a moving rig, rig.motion in the YAML, the Imu, FluidPressure and Odometry its
motion gives) and a ground_truth.json sidecar (rig, waves, the rig's poses, true
distorted pixels of sample target points in every view and frame). With --stats the distortion statistics of the
scenario's waves are printed: sigma in px per view, cross-view correlation,
lag-1 autocorrelation, correlation time and the single-frame ML triangulation
error (eps_A of Alterman eq. 39 with one frame), from the exact true pixels of the
sample points over --stats-frames frames (default 240, 8 s at 30 fps: the
statistics need many wave periods, more than a short bag holds).

The output is checked before anything is rendered: an existing directory is replaced
only if it is a bag written by wavy-triangulation and --overwrite is given. The bag is
written into OUTPUT.partial and renamed to OUTPUT when complete. Ctrl-C or SIGTERM
finishes the frame in hand, closes the bag (readable, with the ground truth of the
frames rendered) and exits 130 / 143; such a bag replaces no earlier output (it stays in
OUTPUT.partial if OUTPUT exists).

example:
  wavy-triangulation simulate pool --output /tmp/pool_bag --frames 10 --stats
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from ..bag.output_dir import plan_output
from ..errors import ParameterError
from ..sim.distortion_statistics import distortion_statistics, true_pixels
from ..sim.renderer import RenderSettings
from ..sim.scenario import Scenario, load_scenario
from ..sim.simulate import SimulatedBag, simulate_bag, view_names
from ..sim.single_frame_error import single_frame_error
from ..stop import GracefulStop


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('scenario', help='bundled scenario name or path to a scenario YAML')
    parser.add_argument('--output', required=True,
                        help='bag directory to write (an earlier output is replaced only with --overwrite)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace OUTPUT if it is an earlier bag written by wavy-triangulation')
    parser.add_argument('--quiet', action='store_true', help='no progress bars')
    parser.add_argument('--frames', type=int, default=None, help='override the scenario frame count')
    parser.add_argument('--raw', action='store_true', help='raw sensor_msgs/Image instead of png CompressedImage')
    parser.add_argument('--supersample', type=int, default=2, help='rays per pixel side (default %(default)s)')
    parser.add_argument('--noise', type=float, default=0.01, help='sensor noise sigma, fraction of full scale')
    parser.add_argument('--seed', type=int, default=0, help='sensor noise seed (waves are seeded by the scenario)')
    parser.add_argument('--stats', action='store_true', help='print the distortion statistics of the waves')
    parser.add_argument('--stats-frames', type=int, default=240,
                        help='frames the statistics are measured over (default %(default)s; nothing is rendered)')


def _render(args: argparse.Namespace, stop: GracefulStop) -> tuple[Scenario, SimulatedBag | None]:
    """Check every argument and the output, then render (None when stopped before the first frame)."""
    scenario = load_scenario(args.scenario)  # size, UTF-8 and YAML checked by yaml_io.read_checked
    if args.frames is not None:
        if args.frames < 1:
            raise ParameterError(f'--frames must be >= 1, got {args.frames}')
        scenario = dataclasses.replace(scenario, frames=args.frames)
    if args.stats and args.stats_frames < 3:
        raise ParameterError(f'--stats-frames must be >= 3, got {args.stats_frames}')
    if args.supersample < 1:
        raise ParameterError(f'--supersample must be >= 1, got {args.supersample}')
    settings = RenderSettings(supersample=args.supersample, noise_sigma=args.noise)
    plan_output(args.output, overwrite=args.overwrite)  # refused before the scene is even set up
    if stop.requested:
        return scenario, None
    bag, _ = simulate_bag(scenario, args.output, raw_images=args.raw, settings=settings, seed=args.seed,
                          show_progress=not args.quiet, overwrite=args.overwrite, should_stop=lambda: stop.requested)
    return scenario, bag


def run(args: argparse.Namespace) -> int:
    with GracefulStop() as stop:  # a signal finishes the frame in hand and closes the bag
        scenario, bag = _render(args, stop)
    if bag is None:
        print(f'simulate: stopped by {stop.name} before the first frame; nothing written', file=sys.stderr)
        return stop.exit_code
    out = bag.path
    print(f'wrote {out} ({bag.frames} frames, {len(scenario.cameras)} cameras) and {out / "ground_truth.json"}',
          flush=True)
    if stop.requested:
        final = Path(args.output).expanduser().resolve()
        kept = '' if out == final else f' (the earlier output in {final} is kept)'
        print(f'simulate: stopped by {stop.name} after {bag.frames} of {scenario.frames} frames; the bag in {out} '
              f'is closed and readable{kept}', file=sys.stderr, flush=True)
        return stop.exit_code
    if args.stats:  # not under GracefulStop: Ctrl-C stops the statistics at once
        points, flat, distorted = true_pixels(scenario, frames=args.stats_frames, show_progress=not args.quiet)
        stats = distortion_statistics(flat, distorted)
        print(f'distortion statistics of the {scenario.name} waves at the sample target points:')
        print(stats.describe(view_names(len(scenario.cameras))))
        if len(scenario.cameras) >= 2:  # a triangulation needs two views
            print(single_frame_error(scenario.cameras, points, distorted, stats.sigma_px).describe())
    return 0

"""Render a simulation scenario into a recorded rosbag2 (MCAP) bag with its ground truth.

SCENARIO is a bundled name (pool, calm, ...) or a path to a scenario YAML. The
bag directory gets the camera topics of DESIGN.md, pressure and IMU, and a
ground_truth.json sidecar (rig, waves, true distorted pixels of sample target
points in every view and frame). With --stats the distortion statistics of the
scenario's waves are printed: sigma in px per view, cross-view correlation,
lag-1 autocorrelation and correlation time, from the exact true pixels of the
sample points over --stats-frames frames (default 240, 8 s at 30 fps: the
statistics need many wave periods, more than a short bag holds).

example:
  wavy-triangulation simulate pool --output /tmp/pool_bag --frames 10 --stats
"""
from __future__ import annotations

import argparse
import dataclasses

from ..sim.distortion_statistics import measure
from ..sim.renderer import RenderSettings
from ..sim.scenario import load_scenario
from ..sim.simulate import simulate


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('scenario', help='bundled scenario name or path to a scenario YAML')
    parser.add_argument('--output', required=True, help='bag directory to write (replaced if it exists)')
    parser.add_argument('--frames', type=int, default=None, help='override the scenario frame count')
    parser.add_argument('--raw', action='store_true', help='raw sensor_msgs/Image instead of png CompressedImage')
    parser.add_argument('--supersample', type=int, default=2, help='rays per pixel side (default %(default)s)')
    parser.add_argument('--noise', type=float, default=0.01, help='sensor noise sigma, fraction of full scale')
    parser.add_argument('--seed', type=int, default=0, help='sensor noise seed (waves are seeded by the scenario)')
    parser.add_argument('--stats', action='store_true', help='print the distortion statistics of the waves')
    parser.add_argument('--stats-frames', type=int, default=240,
                        help='frames the statistics are measured over (default %(default)s; nothing is rendered)')


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if args.frames is not None:
        if args.frames < 1:
            raise ValueError(f'--frames must be >= 1, got {args.frames}')
        scenario = dataclasses.replace(scenario, frames=args.frames)
    if args.stats and args.stats_frames < 3:
        raise ValueError(f'--stats-frames must be >= 3, got {args.stats_frames}')
    settings = RenderSettings(supersample=args.supersample, noise_sigma=args.noise)
    out, _ = simulate(scenario, args.output, raw_images=args.raw, settings=settings, seed=args.seed)
    print(f'wrote {out} ({scenario.frames} frames, {len(scenario.cameras)} cameras) and {out / "ground_truth.json"}')
    if args.stats:
        stats = measure(scenario, frames=args.stats_frames, show_progress=True)
        print(f'distortion statistics of the {scenario.name} waves at the sample target points:')
        print(stats.describe())
    return 0

"""Calibrate a submerged rig from a bag of checkerboard views: each camera's flat port, then the rig.

Corners are detected in every image (OpenCV, sub-pixel, with a progress bar). Per camera,
from its in-air intrinsics, the port axis and layer thicknesses are estimated linearly per
view (Agrawal et al. 2012 §6.1, §4) and refined with every board pose by the reprojection
error (§5); the rig is the varifocal model's 16-point linear solve refined by the refractive
reprojection error, scaled by the board (``--extrinsics varifocal``), or by default composed
from the refined board poses of the views both cameras saw and refined with both ports. Each
port is printed with its standard errors (a thickness the views leave undetermined gets a
warning: hold it at its stated value or add close board poses that fill the image), then the
per-image reprojection errors, and the result is written as a parameter file the
triangulation node loads as is (rig frame on the first camera, see ``calibration.rig_file``).
With every index 1 (no refraction, e.g. an in-air rig) the cameras are treated as pinholes
and the rig comes from OpenCV's stereoCalibrate with the intrinsics fixed.

--board counts squares (10x8 has 9x7 inner corners). The port layers are given by their
indices, camera side first (default air gap, acrylic, water: 1.0 1.49 1.333); --distances
gives their nominal thicknesses as a further start and a weak prior (recommended for thin
ports, whose refractive signature is faint).

The in-air intrinsics come from --intrinsics files, one per camera; without it, from the
first CameraInfo the bag holds for each camera (<image topic's namespace>/camera_info, e.g.
/stereo/left/camera_info): right when the cameras were calibrated in air beforehand and
their driver publishes that calibration, as bags/checkerboard's simulated cameras do.

examples:
  wavy-triangulation calibrate bags/checkerboard --board 10x8 --square 0.03 \\
      --distances 0.005 0.008 --fix-layers 1 --refine-index --output /tmp/rig.yaml
  wavy-triangulation calibrate my_bag --board 10x8 --square 0.03 --intrinsics left.yaml right.yaml \\
      --distances 0.005 0.008 --fix-layers 1 --output rig.yaml
"""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..calibration.bag_intrinsics import intrinsics_from_bag
from ..calibration.board import Board
from ..calibration.board_views import board_views, camera_topic_candidates
from ..calibration.intrinsics_io import read_intrinsics
from ..calibration.rig_calibration import calibrate_rig
from ..calibration.rig_file import CalibratedCamera, write_rig_file
from ..calibration.uncertainty import PortUncertainty
from ..errors import GeometryError, ParameterError
from ..geometry import FlatPortHousing
from ..settings.settings import check_value
from ..settings.table import BY_NAME, default

_UNDETERMINED_REL = 0.1  # a thickness standard error above 10 % is worth a warning


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='rosbag2 directory or .mcap file with one image topic per camera')
    parser.add_argument('--board', required=True, help='COLSxROWS squares of the checkerboard, e.g. 10x8')
    parser.add_argument('--square', required=True, type=float, help='side of a square (m)')
    parser.add_argument('--intrinsics', nargs='+', metavar='YAML', default=None,
                        help='in-air intrinsics per camera (ROS camera_calibration YAML, OpenCV or CamOdoCal); '
                             "default: each camera's first CameraInfo in the bag")
    parser.add_argument('--cameras', nargs='+', default=['left', 'right'], help='camera names (default left right)')
    parser.add_argument('--topics', nargs='+', default=None,
                        help='image topic per camera (default /stereo/<camera>/image_raw[/compressed])')
    parser.add_argument('--indices', nargs='+', type=float, default=[1.0, 1.49, default('water.index')],
                        help='refractive indices of the port, camera medium first, outside last')
    parser.add_argument('--distances', nargs='+', type=float, default=None,
                        help='nominal layer thicknesses (m), camera side first: a start for the refinement')
    parser.add_argument('--fix-layers', nargs='+', type=int, default=[], metavar='LAYER',
                        help='layer numbers (0 = camera side) kept at their --distances (e.g. 1: the glass, '
                             'whose stated thickness trades off against the air gap)')
    parser.add_argument('--refine-index', action='store_true', help="also estimate the outside (water) index")
    parser.add_argument('--extrinsics', choices=['board-poses', 'varifocal'], default='board-poses',
                        help='rig extrinsics from the refined board poses (default), or the varifocal 16-point '
                             'linear method refined by the refractive reprojection error (~35 s for 12 shared poses)')
    parser.add_argument('--max-poses', type=int, default=None, help='use only the first N board poses')
    parser.add_argument('--surface-height', type=float, default=default('water.surface_height'),
                        help='water surface above the rig origin for the parameter file (m; pressure replaces it)')
    parser.add_argument('--output', required=True, help='parameter file to write')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')


def _check_port_arguments(args: argparse.Namespace) -> None:
    """--indices, --distances, --fix-layers and --surface-height checked before the bag is read (a mistake
    must not end a calibration of minutes), in the words of the parameters they become."""
    if args.distances is not None and len(args.distances) != len(args.indices) - 1:
        raise ParameterError(f'--distances needs {len(args.indices) - 1} thicknesses for {len(args.indices)} indices')
    try:
        FlatPortHousing(distances=tuple(args.distances or [0.01] * (len(args.indices) - 1)),
                        indices=tuple(args.indices))
    except GeometryError as exc:
        raise ParameterError(f'--indices / --distances: {exc}') from None
    check_value(BY_NAME['water.index'], '--indices (the last, the water)', args.indices[-1])
    check_value(BY_NAME['water.surface_height'], '--surface-height', args.surface_height)
    if args.fix_layers and args.distances is None:
        raise ParameterError('--fix-layers needs --distances (the thicknesses to keep)')
    bad = [n for n in args.fix_layers if not 0 <= n < len(args.indices) - 1]
    if bad:
        raise ParameterError(f'--fix-layers {" ".join(map(str, bad))}: the port has layers 0 to '
                             f'{len(args.indices) - 2} (0 = camera side)')


def run(args: argparse.Namespace) -> int:
    board = Board.parse(args.board, args.square)
    _check_port_arguments(args)
    if args.intrinsics is not None and len(args.intrinsics) != len(args.cameras):
        raise ParameterError(f'{len(args.intrinsics)} intrinsics files for {len(args.cameras)} cameras '
                             f'({", ".join(args.cameras)})')
    candidates = [[t] for t in args.topics] if args.topics else [camera_topic_candidates(n) for n in args.cameras]
    if len(candidates) != len(args.cameras):
        raise ParameterError(f'{len(candidates)} --topics for {len(args.cameras)} cameras')
    topics = [c[0].removesuffix('/compressed') for c in candidates]  # the node subscribes raw and /compressed
    if args.intrinsics is not None:
        lenses = [read_intrinsics(p) for p in args.intrinsics]
    else:
        lenses = intrinsics_from_bag(args.bag, [_info_topic(t) for t in topics])
        print('calibrate: in-air intrinsics from the bag\'s CameraInfo on '
              + ', '.join(_info_topic(t) for t in topics), file=sys.stderr)
    if args.max_poses is not None and args.max_poses < 1:
        raise ParameterError(f'--max-poses must be >= 1, got {args.max_poses}')
    views = board_views(Path(args.bag), candidates, board, progress=not args.quiet, max_views=args.max_poses)
    for problem in (p for v in views for p in v.problems):
        print(f'calibrate: {problem}', file=sys.stderr)
    found = np.array([[c is not None for c in v.corners] for v in views])
    print(f'calibrate: {len(views)} board poses; board found in ' +
          ', '.join(f'{n} {int(found[:, i].sum())}' for i, n in enumerate(args.cameras)), file=sys.stderr)
    rig = calibrate_rig([v.corners for v in views], board, lenses, [tuple(args.indices)] * len(lenses),
                        nominal_distances=[args.distances] * len(lenses), refine_index=args.refine_index,
                        fixed_layers=tuple(args.fix_layers), extrinsics=args.extrinsics)
    for name, cam in zip(args.cameras, rig.cameras):
        print(_port_line(name, cam.housing, cam.uncertainty, fixed=args.fix_layers))
        for view, rms in zip(cam.views, cam.rms_px):
            print(f'  image {view:3d} ({views[view].stamp_ns / 1e9:.3f} s): reprojection RMS {rms:.3f} px')
        print(f'  mean {float(np.mean(cam.rms_px)):.3f} px over {len(cam.views)} images')
        if cam.uncertainty is not None:
            for layer in cam.uncertainty.undetermined_layers(_UNDETERMINED_REL):
                d, sd = cam.housing.distances[layer] * 1e3, cam.uncertainty.distances_m[layer] * 1e3
                print(f'calibrate: warning: {name}: these views leave layer {layer}\'s thickness undetermined '
                      f'({d:.2f} +- {sd:.2f} mm, {100 * cam.uncertainty.distances_rel[layer]:.0f} %): hold it at a '
                      f'stated value (--fix-layers {layer}) or add board poses close to the port that fill the '
                      'image (the wide ray angles at its edges are what tell the thickness, Agrawal et al. §7)',
                      file=sys.stderr)
    # one water for the rig: each camera's estimate of its index (with --refine-index) averaged
    water = float(np.mean([c.housing.indices[-1] for c in rig.cameras]))

    def port(h: object) -> tuple:  # the housing's indices with the rig's water outside
        return tuple(h.indices[:-1]) + (water,)  # type: ignore[attr-defined]

    cams = [CalibratedCamera(args.cameras[0], topics[0], _info_topic(topics[0]), np.eye(3), np.zeros(3),
                             rig.cameras[0].housing.normal, rig.cameras[0].housing.distances,
                             port(rig.cameras[0].housing))]
    for c, pose in enumerate(rig.extrinsics, start=1):
        h = rig.cameras[c].housing
        sd = '' if pose.translation_std_m is None else (f' (+- {np.round(pose.translation_std_m * 1e3, 3).tolist()} mm,'
                                                        f' rotation +- {pose.rotation_std_deg:.4f} deg)')
        print(f'{args.cameras[c]} in {args.cameras[0]} ({pose.method}): baseline {np.linalg.norm(pose.T) * 1e3:.2f} mm,'
              f' T {np.round(pose.T * 1e3, 3).tolist()} mm{sd}, RMS {np.round(pose.rms_px, 3).tolist()} px')
        cams.append(CalibratedCamera(args.cameras[c], topics[c], _info_topic(topics[c]), pose.R, pose.T, h.normal,
                                     h.distances, port(h)))
    out = write_rig_file(args.output, cams, water_index=water, surface_height=args.surface_height,
                         header=f'calibrated by wavy-triangulation calibrate from {args.bag} '
                                f'({len(views)} poses, board {args.board} x {args.square} m); +- 1 sigma:\n'
                                + '\n'.join(_port_line(n, c.housing, c.uncertainty, fixed=args.fix_layers)
                                             for n, c in zip(args.cameras, rig.cameras)))
    print(f'wrote {out}')
    return 0


def _port_line(name: str, h: FlatPortHousing, unc: PortUncertainty | None, *, fixed: Sequence[int]) -> str:
    """One camera's port with its standard errors (+- 1 sigma)."""
    tilt = np.degrees(np.arccos(np.clip(abs(h.normal[2]), -1.0, 1.0)))
    if unc is None:  # a central camera: no port
        return f'{name}: no refraction (pinhole), indices {list(h.indices)}'
    dists = []
    for i, d in enumerate(h.distances):
        sd = unc.distances_m[i]
        dists.append(f'{d * 1e3:.3f} (held)' if i in fixed else
                     f'{d * 1e3:.3f}' + ('' if np.isnan(sd) else f' +- {sd * 1e3:.3f}'))
    water = '' if np.isnan(unc.outer_index) else f' (outside +- {unc.outer_index:.5f})'
    return (f'{name}: port normal {np.round(h.normal, 5).tolist()} ({tilt:.2f} +- {unc.axis_deg:.3f} deg off the '
            f'optical axis), distances [{", ".join(dists)}] mm, indices {[round(i, 5) for i in h.indices]}{water}')


def _info_topic(image_topic: str) -> str:
    base = image_topic.removesuffix('/compressed')
    return base.rsplit('/', 1)[0] + '/camera_info'

"""Build a rig's refractive cameras from a bag's CameraInfo and a parameter file,
and report what they see of the air through the flat water surface.

For every camera: the share of its pixels inside Snell's window (those whose
line of sight leaves the water), the widest zenith angle it sees in air, the
airborne footprint and ground resolution at a few heights, the stereo overlap
with the next camera, and the pixel -> ray -> pixel round-trip error of the
model. The water-surface height comes from the bag's first FluidPressure
message when there is one, otherwise from the parameters.

example:
  wavy-triangulation describe-rig bags/pool_rig_info --params config/pool_rig.yaml
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

import cv2
import numpy as np

from ..bag import read_messages
from ..errors import InputError, ParameterError
from ..frames import FrameAssembler
from ..geometry import LensModel, RefractiveCamera
from ..rig import RigConfig
from ..settings.settings import load_settings

_GRID = (64, 48)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='rosbag2 directory or .mcap file with the CameraInfo topics')
    parser.add_argument('--params', required=True, help='ROS 2 parameter file describing the rig')
    parser.add_argument('--node', default=None, help='node name in the parameter file (default: the only one)')
    parser.add_argument('--pressure-topic', default=None,
                        help="FluidPressure topic (default: the parameter file's pressure_topic, if use_pressure)")
    parser.add_argument('--heights', type=float, nargs='+', default=[1.0, 1.5, 2.0],
                        help='heights above the rig origin (m) for footprints (default %(default)s)')


def _first_messages(bag: str, rig: RigConfig, pressure_topic: str | None,
                    ) -> tuple[dict[str, LensModel], float | None]:
    """Every camera's first valid CameraInfo and the first valid water height (None without pressure),
    through the frame assembler (the node's and replay's reading of them)."""
    frames = FrameAssembler(rig, hold_frames=False, pressure_topic=pressure_topic)
    infos = [cam.camera_info_topic for cam in rig.cameras]
    for item in read_messages(bag, topics=[*infos, *([pressure_topic] if pressure_topic else [])]):
        frames.add(item.topic, item.message)
        if len(frames.lenses) == len(infos) and (frames.surface_height is not None or pressure_topic is None):
            break
    lenses, refused = frames.lenses, frames.refused
    missing = [f'{c.name} ({c.camera_info_topic}' + (f': refused, {refused[c.name]})' if c.name in refused else ')')
               for c in rig.cameras if c.name not in lenses]
    if missing:
        raise InputError(f'{bag}: no valid CameraInfo for camera(s) {", ".join(missing)}')
    return lenses, frames.surface_height


def _grid(lens: LensModel) -> np.ndarray:
    u = np.linspace(0.0, lens.width - 1.0, _GRID[0])
    v = np.linspace(0.0, lens.height - 1.0, _GRID[1])
    return np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)


def describe_camera(cam: RefractiveCamera, other: RefractiveCamera | None, heights: list[float]) -> dict[str, Any]:
    """Numbers reported for one camera (see the module docstring)."""
    pixels = _grid(cam.lens)
    rays = cam.backproject(pixels)
    ok = rays.valid
    zenith = np.degrees(np.arccos(np.clip(rays.directions[ok, 2], -1.0, 1.0)))
    out: dict[str, Any] = {
        'depth_m': cam.depth,
        'snell_window_fraction': float(ok.mean()),
        'max_air_zenith_deg': float(zenith.max()) if zenith.size else float('nan'),
    }
    centre = np.array([[cam.lens.K[0, 2], cam.lens.K[1, 2]], [cam.lens.K[0, 2] + 1.0, cam.lens.K[1, 2]]])
    centre_rays = cam.backproject(centre)
    normal = cam.interface.normal
    per_height = []
    for h in heights:
        pts = rays.point_at_height(h, normal)[ok]
        proj = cam.project(pts)
        roundtrip = float(np.nanmax(np.linalg.norm(proj.pixels - pixels[ok], axis=-1))) if len(pts) else np.nan
        hull = cv2.convexHull(pts[:, :2].astype(np.float32)) if len(pts) >= 3 else None
        area = float(cv2.contourArea(hull)) if hull is not None else 0.0
        c = centre_rays.point_at_height(h, normal)
        overlap = float('nan')
        if other is not None and len(pts):
            overlap = float(other.project(pts).in_image.mean())
        per_height.append({
            'height_m': h, 'footprint_m2': area,
            'mm_per_px_at_centre': float(np.linalg.norm(c[1] - c[0]) * 1e3),
            'stereo_overlap': overlap, 'roundtrip_px': roundtrip,
        })
    out['heights'] = per_height
    return out


def run(args: argparse.Namespace) -> int:
    settings = load_settings(args.params, node_name=args.node)
    rig = settings.rig
    pressure_topic = args.pressure_topic or settings.pressure_topic
    for h in args.heights:
        if not np.isfinite(h) or h <= rig.water.surface_height:
            raise ParameterError(f'--heights: {h} m is not above the water surface ({rig.water.surface_height} m)')
    lenses, surface = _first_messages(args.bag, rig, pressure_topic)
    if surface is None and settings.inputs.pose_source == 'odometry':
        print('describe-rig: note: with pose_source odometry water.surface_height is a world z; without a '
              'pressure reading it is taken here as the rig frame\'s', file=sys.stderr)
    cameras = rig.build_cameras(lenses, surface_height=surface)
    source = f'from {pressure_topic}' if surface is not None else 'from the parameters'
    height = cameras[rig.cameras[0].name].interface.offset
    print(f'rig frame {rig.frame_id!r}: {len(cameras)} cameras, water surface at z = {height:.4f} m ({source}), '
          f'water index {rig.water.index}')
    names = [c.name for c in rig.cameras]
    for i, name in enumerate(names):
        cam = cameras[name]
        other = cameras[names[(i + 1) % len(names)]] if len(names) > 1 else None
        info = describe_camera(cam, other, args.heights)
        lens = cam.lens
        print(f'\n[{name}] {lens.width}x{lens.height} {lens.model}, fx={lens.K[0, 0]:.1f}, '
              f'{cam.housing.num_layers}-layer port, depth {info["depth_m"] * 100:.1f} cm')
        print(f'  pixels inside Snell\'s window: {info["snell_window_fraction"] * 100:.1f}%   '
              f'widest zenith angle seen in air: {info["max_air_zenith_deg"]:.1f} deg')
        print('  height [m]  footprint [m^2]  mm/px (centre)  seen by ' +
              (names[(i + 1) % len(names)] if other else '-') + '  round trip [px]')
        for row in info['heights']:
            print(f'  {row["height_m"]:10.2f}  {row["footprint_m2"]:15.3f}  {row["mm_per_px_at_centre"]:14.2f}  '
                  f'{row["stereo_overlap"] * 100:6.1f}%  {row["roundtrip_px"]:15.2e}')
    return 0

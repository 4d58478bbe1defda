"""Scenario -> recorded bag: rendered stereo frames, CameraInfo, pressure, IMU, and ground truth.

Topics follow the input topic contract of ``docs/architecture.md``:
``/stereo/<view>/image_raw/compressed`` (png) or ``/stereo/<view>/image_raw`` (mono8, ``raw_images``), ``/stereo/<view>/camera_info``
with every image, and for a rig at rest ``/rig/pressure`` (FluidPressure, 10 Hz) and ``/rig/imu``
(Imu orientation, 50 Hz, the identity). A moving rig (``rig.motion``) writes the sensors its
motion names instead (``rig_sensors``: Imu, FluidPressure, Odometry at their rates, with noise).
Views are ``left``/``right`` for two cameras, else ``cam0..``; the right camera fires 3 ms after
the left, and a moving rig is rendered where it is at each camera's own stamp (the waves are
those of the frame time in every view). The ground-truth sidecar ``ground_truth.json`` in the bag
directory holds the rig, the waves, and for a grid of sample points on every target (world
frame ``odom``; per frame: targets may move) their flat pixel ``x_flat`` and true distorted
pixel ``x(t)`` in every view and frame (eq. 12) through that frame's cameras, every target's
pose per frame, per frame and camera the rig pose used (``rig_poses``), and per frame and view the
true distortion sigma in px (x, y) over a denser grid of target points (``distortion_sigma_px``,
frames x views x 2; ``distortion_sigma``: its definition, and its reader).
"""
from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..bag.writer import BagWriter, camera_info, compressed_image, fluid_pressure, imu, raw_image
from ..progress import ProgressBar
from ..rig import GRAVITY
from .distorted_projection import project_through_surface
from .distortion_sigma import scenario_frame_sigma, sigma_json
from .distortion_statistics import DistortionStatistics, distortion_statistics
from .radiance_frames import RadianceFrames
from .renderer import RenderSettings, sensor_image
from .rig_sensors import P_ATM, RHO, WORLD_FRAME, sensor_messages
from .scenario import RIGHT_DELAY_NS, Scenario, camera_delays_ns, sample_points

START_NS = 1_700_000_000_000_000_000
__all__ = ['P_ATM', 'RHO', 'RIGHT_DELAY_NS', 'START_NS', 'SimulatedBag', 'simulate', 'simulate_bag', 'view_names']


def view_names(n: int) -> list[str]:
    return ['left', 'right'] if n == 2 else [f'cam{i}' for i in range(n)]


@dataclass(frozen=True)
class SimulatedBag:
    """Where the bag is (``path``), how many frames were rendered, and whether it is complete."""

    path: Path
    frames: int
    complete: bool


def simulate(scenario: Scenario, output: str | Path, *, raw_images: bool = False, points_per_side: int = 4,
             settings: RenderSettings = RenderSettings(), seed: int = 0, show_progress: bool = True,
             overwrite: bool = False, should_stop: Callable[[], bool] | None = None, workers: int = 1,
             ) -> tuple[Path, DistortionStatistics]:
    """Render the scenario into a rosbag2 MCAP directory with its ground-truth sidecar.

    The output is checked before anything is rendered and is replaced only if it is a bag of
    ours and ``overwrite`` (see :class:`~wavy_triangulation.bag.writer.BagWriter`). When
    ``should_stop()`` turns true the frame in hand is finished and the bag (and its truth, for
    the frames rendered) is closed early. ``workers`` > 1 renders the frames in that many
    processes (``radiance_frames``); the bag is the same byte for byte. ``seed`` seeds the image
    noise and, unless ``rig.motion.seed`` is given, the sensors' noise of a moving rig. Returns
    the bag's path and the statistics; see :func:`simulate_bag` for whether it completed."""
    bag, stats = simulate_bag(scenario, output, raw_images=raw_images, points_per_side=points_per_side,
                              settings=settings, seed=seed, show_progress=show_progress, overwrite=overwrite,
                              should_stop=should_stop, workers=workers)
    return bag.path, stats


def simulate_bag(scenario: Scenario, output: str | Path, *, raw_images: bool = False, points_per_side: int = 4,
                 settings: RenderSettings = RenderSettings(), seed: int = 0, show_progress: bool = True,
                 overwrite: bool = False, should_stop: Callable[[], bool] | None = None, workers: int = 1,
                 ) -> tuple[SimulatedBag, DistortionStatistics]:
    """:func:`simulate`, also saying how many frames were rendered and whether the bag is complete."""
    writer = BagWriter(output, overwrite=overwrite, command='simulate')
    rng = np.random.default_rng(seed)
    cams = scenario.cameras
    names = view_names(len(cams))
    delays = camera_delays_ns(len(cams))
    pts = np.stack([sample_points(scenario, points_per_side, f) for f in range(scenario.frames)])  # (F, P, 3)
    proj = [[cam.project(p) for cam in scenario.frame_cameras(f)] for f, p in enumerate(pts)]
    flat = np.stack([np.stack([q.pixels for q in row]) for row in proj])  # (F, V, P, 2), each camera at its stamp
    inside = np.stack([np.stack([q.in_image for q in row]) for row in proj])  # (F, V, P)
    distorted = np.full(flat.shape, np.nan)
    sigma = np.full((scenario.frames, len(cams), 2), np.nan)  # the true distortion sigma per frame and view
    period_ns = 1e9 / scenario.fps
    end_ns = START_NS + int(round(scenario.frames * period_ns))
    if scenario.motion.moving:
        pending: list[tuple[int, str, Any]] = sensor_messages(scenario.motion, scenario.mean_level, START_NS,
                                                              end_ns, seed)
    else:
        depth_origin = scenario.mean_level  # the rig origin is at the cameras' height
        p_rig = P_ATM + RHO * GRAVITY * depth_origin
        pending = \
            [(s, '/rig/pressure', fluid_pressure(p_rig, s, 'rig')) for s in range(START_NS, end_ns, 100_000_000)] + \
            [(s, '/rig/imu', imu(np.array([0.0, 0.0, 0.0, 1.0]), s, 'rig')) for s in range(START_NS, end_ns, 20_000_000)]
    rendered = 0
    with writer as bag, ProgressBar(scenario.frames, f'simulate {scenario.name}', enabled=show_progress) as bar, \
            RadianceFrames(scenario, settings, workers=workers) as radiance:
        images = iter(radiance)  # workers = 1: each frame is rendered when asked for, after the stop check
        for f in range(scenario.frames):
            if should_stop is not None and should_stop():
                break
            clean = next(images)
            t = scenario.frame_time(f)
            stamp = START_NS + int(round(f * period_ns))
            for i, (cam, name) in enumerate(zip(scenario.frame_cameras(f), names)):
                s = stamp + delays[i]
                image = sensor_image(clean[i], settings, rng)  # the noise in frame and camera order, always
                frame_id = f'{name}_optical'
                msg = raw_image(image, s, frame_id) if raw_images else compressed_image(image, s, frame_id)
                topic = f'/stereo/{name}/image_raw' + ('' if raw_images else '/compressed')
                pending.append((s, topic, msg))
                pending.append((s, f'/stereo/{name}/camera_info', camera_info(cam.lens, s, frame_id)))
                distorted[f, i] = project_through_surface(cam, scenario.surface, t, pts[f])[0]
            sigma[f] = scenario_frame_sigma(scenario, f)
            bar.update()
            # the log stays in stamp order: write everything stamped before the next frame (after the last: all,
            # the sensors' samples up to the first at or after the bag's end)
            horizon = START_NS + int(round((f + 1) * period_ns)) if f + 1 < scenario.frames else \
                max(end_ns, max((e[0] for e in pending), default=end_ns)) + 1
            pending.sort(key=lambda e: e[0])
            ready = [e for e in pending if e[0] < horizon]
            pending = [e for e in pending if e[0] >= horizon]
            for stamp_ns, topic, msg in ready:
                bag.write(topic, stamp_ns, msg)
            bag.flush()  # a killed run leaves the frames so far readable
            rendered = f + 1
        if rendered < scenario.frames:
            bag.incomplete()
        n = rendered
        pts, flat, distorted = pts[:n], flat[:n], distorted[:n]
        # a moving rig's samples come and go (a drifting rig's field of boards is mostly out of view): its
        # statistics are over the samples in the image; a rig at rest keeps every sample, as ever
        stats = distortion_statistics(flat, np.where(inside[:n, ..., None], distorted, np.nan)
                                      if scenario.motion.moving else distorted)
        truth = _truth(scenario, names, pts, flat, distorted, stats, sigma[:n])
        (bag.directory / 'ground_truth.json').write_text(json.dumps(truth, allow_nan=False, default=float))
    return SimulatedBag(writer.location, rendered, rendered == scenario.frames), stats


def _truth(scenario: Scenario, names: list[str], pts: np.ndarray, flat: np.ndarray, distorted: np.ndarray,
           stats: DistortionStatistics, sigma: np.ndarray) -> dict[str, Any]:
    """The ground-truth sidecar of the ``len(pts)`` frames rendered (world frame ``odom``: the rig
    frame at rest; ``cameras`` are posed in the rig, ``rig_poses`` carry them per frame; ``sigma``
    (F, V, 2) the true distortion sigma per frame and view, ``distortion_sigma``)."""
    cams = scenario.cameras
    frames = len(pts)
    period_ns = 1e9 / scenario.fps
    delays = camera_delays_ns(len(cams))
    rot, trans = scenario.motion.pose(np.array([scenario.camera_times(f) for f in range(frames)]).reshape(frames,
                                                                                                          len(cams)))
    poses = [[{'stamp_ns': START_NS + int(round(f * period_ns)) + delays[i], 'R_world_rig': rot[f, i].tolist(),
               't_world_rig': trans[f, i].tolist()} for i in range(len(cams))] for f in range(frames)]
    return {
        'scenario': scenario.spec, 'fps': scenario.fps, 'frames': frames, 'start_ns': START_NS,
        'right_delay_ns': RIGHT_DELAY_NS, 'views': names, 'mean_water_level': scenario.mean_level,
        'world_frame': WORLD_FRAME,
        'cameras': [{'K': cam.lens.K.tolist(), 'D': cam.lens.D.tolist(), 'size': [cam.lens.width, cam.lens.height],
                     'R_rig_cam': cam.R_rig_cam.tolist(), 't_rig_cam': cam.t_rig_cam.tolist(),
                     'housing': {'normal': cam.housing.normal.tolist(), 'distances': list(cam.housing.distances),
                                 'indices': list(cam.housing.indices)}} for cam in cams],
        'points': pts.tolist(), 'flat_pixels': flat.tolist(),
        'targets': [[{'center': tg.center.tolist(), 'normal': tg.normal.tolist(), 'u_axis': tg.u_axis.tolist(),
                      'size': list(tg.size)} for tg in scenario.scene_at(f).targets] for f in range(frames)],
        'distorted_pixels': np.where(np.isfinite(distorted), distorted, None).tolist(),
        'rig_poses': poses,
        'statistics': stats.as_dict(),
        'distortion_sigma_px': sigma_json(sigma),
    }

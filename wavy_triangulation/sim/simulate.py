"""Scenario -> recorded bag: rendered stereo frames, CameraInfo, pressure, IMU, and ground truth.

Topics follow ``DESIGN.md``: ``/stereo/<view>/image_raw/compressed`` (png) or
``/stereo/<view>/image_raw`` (mono8, ``raw_images``), ``/stereo/<view>/camera_info``
with every image, ``/rig/pressure`` (FluidPressure, 10 Hz) and ``/rig/imu``
(Imu orientation, 50 Hz). Views are ``left``/``right`` for two cameras, else
``cam0..``; the right camera fires 3 ms after the left. The ground-truth sidecar
``ground_truth.json`` in the bag directory holds the rig, the waves, and for a
grid of sample points on every target (per frame: targets may move) their
flat pixel ``x_flat`` and true distorted pixel ``x(t)`` in every view and
frame (eq. 12), and every target's pose per frame.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..bag.writer import BagWriter, camera_info, compressed_image, fluid_pressure, imu, raw_image
from ..rig import GRAVITY
from .distorted_projection import project_through_surface
from .renderer import RayCache, RenderSettings, render
from .scenario import Scenario

START_NS = 1_700_000_000_000_000_000
RIGHT_DELAY_NS = 3_000_000
P_ATM, RHO = 101325.0, 1000.0


@dataclass(frozen=True)
class DistortionStatistics:
    """Of ``d = x(t) - x_flat`` over sample points: ``sigma_px`` (V, 2), ``cross_view`` (2,)
    correlation between views 0 and 1, ``lag1`` (2,), ``correlation_time_frames``."""

    sigma_px: np.ndarray
    cross_view: np.ndarray
    lag1: np.ndarray
    correlation_time_frames: float

    def describe(self) -> str:
        rows = [f'  view {i}: sigma = {s[0]:.2f} px (x), {s[1]:.2f} px (y)' for i, s in enumerate(self.sigma_px)]
        rows.append(f'  cross-view correlation: {self.cross_view[0]:.3f} (x), {self.cross_view[1]:.3f} (y)')
        rows.append(f'  lag-1 autocorrelation: {self.lag1[0]:.3f} (x), {self.lag1[1]:.3f} (y)')
        rows.append(f'  correlation time: {self.correlation_time_frames:.1f} frames')
        return '\n'.join(rows)


def distortion_statistics(flat: np.ndarray, distorted: np.ndarray) -> DistortionStatistics:
    """Statistics of distortions ``distorted (F, V, P, 2) - flat`` ((V, P, 2) or (F, V, P, 2); NaN = not seen)."""
    d = distorted - (flat[None] if flat.ndim == 3 else flat)
    d = d - np.nanmean(d, axis=0, keepdims=True)  # per point and view: remove the static offset
    sigma = np.sqrt(np.nanmean(d * d, axis=(0, 2)))
    cross = np.full(2, np.nan)
    if d.shape[1] >= 2:
        a, b = d[:, 0], d[:, 1]
        norm = np.sqrt(np.nanmean(a * a, axis=(0, 1)) * np.nanmean(b * b, axis=(0, 1)))
        cross = np.nanmean(a * b, axis=(0, 1)) / norm
    var = np.nanmean(d * d, axis=(0, 1, 2))
    acf = [np.ones(2)]
    for k in range(1, d.shape[0]):
        acf.append(np.nanmean(d[k:] * d[:-k], axis=(0, 1, 2)) / var)
    acf_arr = np.array(acf)  # (K, 2)
    mean_acf = acf_arr.mean(axis=1)
    below = np.nonzero(mean_acf < np.exp(-1.0))[0]
    tau = float(below[0]) if below.size else float(len(mean_acf))
    lag1 = acf_arr[1] if len(acf_arr) > 1 else np.full(2, np.nan)
    return DistortionStatistics(sigma, cross, lag1, tau)


def sample_points(scenario: Scenario, per_side: int, frame: int = 0) -> np.ndarray:
    """A ``per_side`` x ``per_side`` grid on each target of frame ``frame`` (inner 80 %), (P, 3)."""
    pts = []
    grid = (np.arange(per_side) + 0.5) / per_side - 0.5
    for target in scenario.scene_at(frame).targets:
        for a in grid:
            for b in grid:  # a handful of points per target
                offset = a * target.size[0] * target.u_axis + b * target.size[1] * target.v_axis
                pts.append(target.center + 0.8 * offset)
    return np.array(pts)


def view_names(n: int) -> list[str]:
    return ['left', 'right'] if n == 2 else [f'cam{i}' for i in range(n)]


def _progress(done: int, total: int, label: str) -> None:
    width = 30
    filled = int(width * done / max(total, 1))
    sys.stderr.write(f'\r{label} [{"#" * filled}{"." * (width - filled)}] {done}/{total}')
    if done == total:
        sys.stderr.write('\n')
    sys.stderr.flush()


def simulate(scenario: Scenario, output: str | Path, *, raw_images: bool = False, points_per_side: int = 4,
             settings: RenderSettings = RenderSettings(), seed: int = 0, show_progress: bool = True,
             ) -> tuple[Path, DistortionStatistics]:
    """Render the scenario into a rosbag2 MCAP directory with its ground-truth sidecar."""
    out = Path(output)
    rng = np.random.default_rng(seed)
    cams = scenario.cameras
    names = view_names(len(cams))
    pts = np.stack([sample_points(scenario, points_per_side, f) for f in range(scenario.frames)])  # (F, P, 3)
    flat = np.stack([np.stack([cam.project(p).pixels for cam in cams]) for p in pts])  # (F, V, P, 2)
    distorted = np.full(flat.shape, np.nan)
    period_ns = 1e9 / scenario.fps
    end_ns = START_NS + int(round(scenario.frames * period_ns))
    caches = [RayCache() for _ in cams]
    with BagWriter(out) as bag:
        events: list[tuple[int, str, Any]] = []
        for f in range(scenario.frames):
            t = scenario.frame_time(f)
            stamp = START_NS + int(round(f * period_ns))
            scene = scenario.scene_at(f)
            for i, (cam, name) in enumerate(zip(cams, names)):
                s = stamp + (RIGHT_DELAY_NS if name == 'right' else 0)
                image = render(cam, scenario.surface, t, scene, settings, rng, caches[i])
                frame_id = f'{name}_optical'
                msg = raw_image(image, s, frame_id) if raw_images else compressed_image(image, s, frame_id)
                topic = f'/stereo/{name}/image_raw' + ('' if raw_images else '/compressed')
                events.append((s, topic, msg))
                events.append((s, f'/stereo/{name}/camera_info', camera_info(cam.lens, s, frame_id)))
                distorted[f, i] = project_through_surface(cam, scenario.surface, t, pts[f])[0]
            if show_progress:
                _progress(f + 1, scenario.frames, f'simulate {scenario.name}')
            # write in time order as frames complete (pressure/IMU up to this frame)
            events.sort(key=lambda e: e[0])
            for e in events:
                bag.write(e[1], e[0], e[2])
            events.clear()
        depth_origin = scenario.mean_level  # the rig origin is at the cameras' height
        for k in range(int((end_ns - START_NS) / 1e8)):
            s = START_NS + k * 100_000_000
            bag.write('/rig/pressure', s, fluid_pressure(P_ATM + RHO * GRAVITY * depth_origin, s, 'rig'))
        for k in range(int((end_ns - START_NS) / 2e7)):
            s = START_NS + k * 20_000_000
            bag.write('/rig/imu', s, imu(np.array([0.0, 0.0, 0.0, 1.0]), s, 'rig'))
    stats = distortion_statistics(flat, distorted)
    truth = {
        'scenario': scenario.spec, 'fps': scenario.fps, 'frames': scenario.frames, 'start_ns': START_NS,
        'right_delay_ns': RIGHT_DELAY_NS, 'views': names, 'mean_water_level': scenario.mean_level,
        'cameras': [{'K': cam.lens.K.tolist(), 'D': cam.lens.D.tolist(), 'size': [cam.lens.width, cam.lens.height],
                     'R_rig_cam': cam.R_rig_cam.tolist(), 't_rig_cam': cam.t_rig_cam.tolist(),
                     'housing': {'normal': cam.housing.normal.tolist(), 'distances': list(cam.housing.distances),
                                 'indices': list(cam.housing.indices)}} for cam in cams],
        'points': pts.tolist(), 'flat_pixels': flat.tolist(),
        'targets': [[{'center': tg.center.tolist(), 'normal': tg.normal.tolist(), 'u_axis': tg.u_axis.tolist(),
                      'size': list(tg.size)} for tg in scenario.scene_at(f).targets] for f in range(scenario.frames)],
        'distorted_pixels': np.where(np.isfinite(distorted), distorted, None).tolist(),
        'statistics': {'sigma_px': stats.sigma_px.tolist(), 'cross_view': stats.cross_view.tolist(),
                       'lag1': stats.lag1.tolist(), 'correlation_time_frames': stats.correlation_time_frames},
    }
    (out / 'ground_truth.json').write_text(json.dumps(truth, allow_nan=False, default=float))
    return out, stats

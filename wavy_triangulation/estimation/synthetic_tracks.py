"""Synthetic pixel tracks with known truth, for tests and benchmarks.

Tracks are made from the exact flat projection ``x_flat(A)`` of known airborne
points plus random distortion (Alterman eq. 12): independent Gaussian, AR(1)
correlated in time (``d(t) = rho d(t-1) + sqrt(1 - rho^2) e(t)``, stationary
with covariance ``Sigma_x``), optionally correlated across views, and with a
fraction of gross outliers (as a lost or confused tracker would produce).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..geometry import FlatInterface, FlatPortHousing, LensModel, RefractiveCamera
from .distortion_model import DistortionModel


def pool_rig(*, baseline: float = 0.275, depth: float = 0.15, focal_px: float = 800.0,
             size: tuple[int, int] = (640, 480), tilt_deg: float = 0.0,
             housing: FlatPortHousing | None = None) -> list[RefractiveCamera]:
    """The pool stereo rig of Alterman §6/§7.2 (two cameras looking up, flat ports).

    ``tilt_deg`` tilts both cameras towards each other about the rig y axis.
    """
    housing = housing or FlatPortHousing(distances=(0.005, 0.008), indices=(1.0, 1.49, 1.333))
    lens = LensModel.pinhole(fx=focal_px, fy=focal_px, cx=size[0] / 2.0, cy=size[1] / 2.0,
                             width=size[0], height=size[1])
    cams = []
    for sign in (-1.0, 1.0):
        a = np.radians(-sign * tilt_deg)
        rot = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
        cams.append(RefractiveCamera(lens=lens, housing=housing, R_rig_cam=rot,
                                     t_rig_cam=np.array([sign * baseline / 2.0, 0.0, 0.0]),
                                     interface=FlatInterface.water_surface(height=depth)))
    return cams


def random_points(rng: np.random.Generator, cameras: Sequence[RefractiveCamera], n: int, *,
                  heights: tuple[float, float] = (0.8, 2.0), margin_px: float = 40.0) -> np.ndarray:
    """``n`` airborne points (n, 3) whose flat projections fall inside every image."""
    out: list[np.ndarray] = []
    for _ in range(200):
        if sum(len(o) for o in out) >= n:
            break
        cand = np.column_stack([rng.uniform(-0.6, 0.6, 4 * n), rng.uniform(-0.45, 0.45, 4 * n),
                                rng.uniform(*heights, 4 * n)])
        ok = np.ones(len(cand), dtype=bool)
        for cam in cameras:
            proj = cam.project(cand)
            px = proj.pixels
            ok &= proj.valid & (px[:, 0] > margin_px) & (px[:, 1] > margin_px)
            ok &= (px[:, 0] < cam.lens.width - margin_px) & (px[:, 1] < cam.lens.height - margin_px)
        out.append(cand[ok])
    else:
        raise ValueError(f'random_points: fewer than {n} points seen by every camera in that volume')
    return np.concatenate(out)[:n]


@dataclass(frozen=True)
class SyntheticTracks:
    """``points`` (T, 3) truth, ``flat`` (T, V, 2) their flat pixels,
    ``pixels`` (T, F, V, 2) distorted measurements, ``outliers`` (T, F, V) mask."""

    points: np.ndarray
    flat: np.ndarray
    pixels: np.ndarray
    outliers: np.ndarray


def make_tracks(
    rng: np.random.Generator,
    cameras: Sequence[RefractiveCamera],
    points: np.ndarray,
    n_frames: int,
    models: Sequence[DistortionModel],
    *,
    rho: float = 0.0,
    cross_view_correlation: float = 0.0,
    outlier_fraction: float = 0.0,
    outlier_sigmas: tuple[float, float] = (10.0, 30.0),
) -> SyntheticTracks:
    """Distorted tracks of ``points`` seen by ``cameras`` over ``n_frames`` frames."""
    pts = np.asarray(points, dtype=np.float64)
    n_views = len(cameras)
    flat = np.stack([cam.project(pts).pixels for cam in cameras], axis=1)  # (T, V, 2)
    if not np.all(np.isfinite(flat)):
        raise ValueError('make_tracks: some points are not visible in every camera')
    chol = np.stack([np.linalg.cholesky(m.covariance) for m in models])  # (V, 2, 2)
    t_count = len(pts)
    # white noise correlated across views with coefficient c
    c = float(cross_view_correlation)
    common = rng.standard_normal((t_count, n_frames, 1, 2))
    own = rng.standard_normal((t_count, n_frames, n_views, 2))
    white = np.sqrt(c) * common + np.sqrt(1.0 - c) * own
    unit = np.empty_like(white)
    unit[:, 0] = white[:, 0]
    innov = np.sqrt(1.0 - rho * rho)
    for f in range(1, n_frames):  # AR(1) in time (loop over frames, vectorised over tracks)
        unit[:, f] = rho * unit[:, f - 1] + innov * white[:, f]
    dist = np.einsum('vij,tfvj->tfvi', chol, unit)
    outliers = rng.random((t_count, n_frames, n_views)) < outlier_fraction
    if outliers.any():
        sig = np.stack([m.sigma for m in models])  # (V, 2)
        mag = rng.uniform(*outlier_sigmas, outliers.shape)[..., None]
        ang = rng.uniform(0.0, 2.0 * np.pi, outliers.shape)
        jump = np.stack([np.cos(ang), np.sin(ang)], axis=-1) * mag * sig[None, None]
        dist = np.where(outliers[..., None], jump, dist)
    pixels = flat[:, None] + dist
    return SyntheticTracks(pts, flat, pixels, outliers)

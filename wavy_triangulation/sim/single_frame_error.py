"""The single-frame triangulation error of a scene's waves (Alterman et al. 2017 §6, eq. 39, N = 1).

Per frame and sample point, the ML point of that frame's true distorted pixels alone in every
view (the Gaussian of eq. 13 with each view's measured per-axis variance: eq. 30 with one
frame), by the package's continuous estimator; its 3D distance from the true point is the
error. The paper reports the mean, eps_A = 0.34 m, for its simulated pool (a plane 1.65 m
above the water); this is that number for a scenario, a measure of how strong its distortion
is that does not depend on the camera's pixel size.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..estimation.continuous_ml import ContinuousConfig, solve
from ..estimation.distortion_model import DistortionKind, DistortionModel
from ..geometry import RefractiveCamera


@dataclass(frozen=True)
class SingleFrameError:
    """Over every (frame, point) seen in every view: ``mean_m`` (eps_A) and ``median_m`` of the
    3D error, ``mean_relative`` (error over the point's range from the rig origin), the points'
    ``range_m`` (min, max) and the ``samples`` count."""

    mean_m: float
    median_m: float
    mean_relative: float
    range_m: tuple[float, float]
    samples: int

    def describe(self) -> str:
        return (f'  single-frame ML error (eps_A, N = 1): mean {self.mean_m:.3f} m ({100 * self.mean_relative:.1f} % '
                f'of the range), median {self.median_m:.3f} m, points {self.range_m[0]:.2f}-{self.range_m[1]:.2f} m '
                f'away, {self.samples} samples')


def single_frame_error(cameras: Sequence[RefractiveCamera], points: np.ndarray, distorted: np.ndarray,
                       sigma_px: np.ndarray) -> SingleFrameError:
    """``points`` (P, 3) true, ``distorted`` (F, V, P, 2) their true pixels (NaN: not seen),
    ``sigma_px`` (V, 2) per-view rms distortion per axis (the Gaussian's weights)."""
    points, distorted = np.asarray(points, dtype=float), np.asarray(distorted, dtype=float)
    n_frames, n_views, n_points, _ = distorted.shape
    if points.shape != (n_points, 3) or len(cameras) != n_views or np.shape(sigma_px) != (n_views, 2):
        raise ValueError(f'points (P, 3), distorted (F, V, P, 2), sigma_px (V, 2) and V cameras expected, got '
                         f'{points.shape}, {distorted.shape}, {np.shape(sigma_px)} and {len(cameras)}')
    models = [DistortionModel(covariance=np.diag(np.square(s)), kind=DistortionKind.GAUSSIAN) for s in sigma_px]
    pixels = distorted.transpose(0, 2, 1, 3).reshape(n_frames * n_points, 1, n_views, 2)  # one-frame tracks
    truth = np.tile(points, (n_frames, 1))
    seen = np.isfinite(pixels).all(axis=(1, 2, 3))
    sol, _ = solve(cameras, models, pixels[seen], ContinuousConfig())
    err = np.linalg.norm(sol.points - truth[seen], axis=1)
    ok = np.isfinite(err)
    ranges = np.linalg.norm(truth[seen][ok], axis=1)
    if not ok.any():
        return SingleFrameError(float('nan'), float('nan'), float('nan'), (float('nan'), float('nan')), 0)
    return SingleFrameError(float(err[ok].mean()), float(np.median(err[ok])), float(np.mean(err[ok] / ranges)),
                            (float(ranges.min()), float(ranges.max())), int(ok.sum()))

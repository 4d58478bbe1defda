"""Statistics of the true refractive distortion ``d(t) = x(t) - x_flat`` (Alterman et al. 2017 §5).

The paper measured them on 40 tracked points of a stereo pool video: per-view spread,
the correlation between corresponding pixels of the two views along and across the
baseline (0.12 / 0.16), the lag-1 temporal autocorrelation (about 0.6) and an
"effective correlation time" of about 9 frames. Here they come from exact true pixels
(``distorted_projection``), so they describe the simulated waves, not a tracker.

As in the paper the static part of each track is removed first (per point and view,
the mean over the sequence), so a sequence must be long compared with the waves'
periods; ``measure`` therefore evaluates the true pixels over a horizon independent of
the frames rendered into a bag (it renders nothing). Two correlation times are
reported, because the paper does not define its own: the e-folding time (first lag
whose autocorrelation is below 1/e) and the decorrelation time (first lag whose
autocorrelation is <= 0).
"""
from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

from ..progress import ProgressBar
from .distorted_projection import project_through_surface
from .scenario import Scenario, held_still, sample_points


@dataclass(frozen=True)
class DistortionStatistics:
    """Of ``d = x(t) - x_flat`` over sample points and frames.

    ``sigma_px`` (V, 2) rms per view and image axis; ``cross_view`` (2,) correlation
    between views 0 and 1 per axis (x is along the baseline); ``lag1`` (2,) per axis;
    ``autocorrelation`` (K,) over lags 0..K-1, averaged over the two axes;
    ``correlation_time_frames`` (e-folding) and ``decorrelation_frames`` (first lag <= 0)
    are taken from it; ``frames`` and ``points`` give the sample size."""

    sigma_px: np.ndarray
    cross_view: np.ndarray
    lag1: np.ndarray
    autocorrelation: np.ndarray
    correlation_time_frames: float
    decorrelation_frames: float
    frames: int
    points: int

    def describe(self, names: Sequence[str] | None = None) -> str:
        """Readable lines; ``names`` are the views' camera names (default ``view 0``, ``view 1``, ...)."""
        labels = list(names) if names is not None else [f'view {i}' for i in range(len(self.sigma_px))]
        rows = [f'  over {self.frames} frames x {self.points} points']
        rows += [f'  {label}: sigma = {s[0]:.2f} px (x), {s[1]:.2f} px (y)' for label, s in zip(labels, self.sigma_px)]
        pair = f' ({labels[0]}-{labels[1]})' if names is not None and len(labels) >= 2 else ''
        rows.append(f'  cross-view correlation{pair}: {self.cross_view[0]:.3f} (x, along the baseline), '
                    f'{self.cross_view[1]:.3f} (y)')
        rows.append(f'  lag-1 autocorrelation: {self.lag1[0]:.3f} (x), {self.lag1[1]:.3f} (y)')
        rows.append(f'  correlation time: {self.correlation_time_frames:.0f} frames to 1/e, '
                    f'{self.decorrelation_frames:.0f} frames to 0')
        return '\n'.join(rows)

    def as_dict(self) -> dict[str, object]:
        """JSON-ready: arrays as lists, anything undefined (NaN, inf: too few frames) as None."""
        def clean(v: np.ndarray | float) -> object:
            a = np.asarray(v, dtype=np.float64)
            return np.where(np.isfinite(a), a, None).tolist()

        return {'sigma_px': clean(self.sigma_px), 'cross_view': clean(self.cross_view), 'lag1': clean(self.lag1),
                'autocorrelation': clean(self.autocorrelation),
                'correlation_time_frames': clean(self.correlation_time_frames),
                'decorrelation_frames': clean(self.decorrelation_frames), 'frames': self.frames, 'points': self.points}


def distortion_statistics(flat: np.ndarray, distorted: np.ndarray, max_lag: int = 60) -> DistortionStatistics:
    """Statistics of ``distorted`` (F, V, P, 2) minus ``flat`` ((V, P, 2) or (F, V, P, 2)); NaN = not seen.

    Correlations are pooled: sum of products over all samples / sqrt(product of sums of squares)."""
    distorted = np.asarray(distorted, dtype=np.float64)
    flat = np.asarray(flat, dtype=np.float64)
    if distorted.ndim != 4 or distorted.shape[-1] != 2 or flat.shape[-3:] != distorted.shape[-3:]:
        raise ValueError(f'distorted must be (F, V, P, 2) and flat (V, P, 2) or (F, V, P, 2), '
                         f'got {distorted.shape} and {flat.shape}')
    d = distorted - (flat[None] if flat.ndim == 3 else flat)
    with np.errstate(invalid='ignore'), warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)  # 'mean of empty slice' for never-seen points: NaN is right
        d = d - np.nanmean(d, axis=0, keepdims=True)  # per point and view: remove the static offset
        sigma = np.sqrt(np.nanmean(d * d, axis=(0, 2)))
        cross = np.full(2, np.nan)
        if d.shape[1] >= 2:
            a, b = d[:, 0], d[:, 1]
            both = np.isfinite(a) & np.isfinite(b)
            a, b = np.where(both, a, 0.0), np.where(both, b, 0.0)
            cross = (a * b).sum(axis=(0, 1)) / np.sqrt((a * a).sum(axis=(0, 1)) * (b * b).sum(axis=(0, 1)))
        var = np.nanmean(d * d, axis=(0, 1, 2))
        lags = min(d.shape[0], max_lag + 1)
        acf = np.array([np.ones(2)] + [np.nanmean(d[k:] * d[:-k], axis=(0, 1, 2)) / var for k in range(1, lags)])
    mean_acf = acf.mean(axis=1)
    lag1 = acf[1] if len(acf) > 1 else np.full(2, np.nan)
    return DistortionStatistics(sigma, cross, lag1, mean_acf, _first(mean_acf < np.exp(-1.0)),
                                _first(mean_acf <= 0.0), frames=d.shape[0], points=d.shape[2])


def measure(scenario: Scenario, *, frames: int, points_per_side: int = 5,
            show_progress: bool = False) -> DistortionStatistics:
    """Distortion statistics of the scenario's waves over ``frames`` frames of its sample points (no rendering).

    Targets are held at their frame-0 pose and the rig still, so only the waves move the pixels."""
    _, flat, distorted = true_pixels(scenario, frames=frames, points_per_side=points_per_side,
                                     show_progress=show_progress)
    return distortion_statistics(flat, distorted)


def true_pixels(scenario: Scenario, *, frames: int, points_per_side: int = 5, show_progress: bool = False
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The scenario's frame-0 sample ``points`` (P, 3), their ``flat`` pixels (V, P, 2) and true
    ``distorted`` pixels (F, V, P, 2) over ``frames`` frames (targets and a moving rig held still
    (:func:`~.scenario.held_still`): the statistics are the waves'; NaN = not seen). The scene of
    a moving rig reaches beyond the view at rest, so there a sample whose flat pixel is outside
    the image is not seen either (near the edge of Snell's window its distortion blows up)."""
    if frames < 3:
        raise ParameterError(f'statistics need at least 3 frames, got {frames}')
    moving = scenario.motion.moving
    scenario = held_still(scenario)
    pts = sample_points(scenario, points_per_side)
    proj = [cam.project(pts) for cam in scenario.cameras]
    flat = np.stack([q.pixels for q in proj])
    unseen = ~np.stack([q.in_image for q in proj]) if moving else np.zeros(flat.shape[:-1], dtype=bool)
    distorted = np.empty((frames,) + flat.shape)
    with ProgressBar(frames, 'distortion statistics', enabled=show_progress) as bar:
        for f in range(frames):
            t = f / scenario.fps
            distorted[f] = np.stack([project_through_surface(cam, scenario.surface, t, pts)[0]
                                     for cam in scenario.cameras])
            distorted[f][unseen] = np.nan
            bar.update()
    return pts, flat, distorted


def _first(mask: np.ndarray) -> float:
    idx = np.nonzero(mask)[0]
    return float(idx[0]) if idx.size else float('inf')

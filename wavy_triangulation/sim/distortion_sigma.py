"""The true distortion sigma of every frame and view (the ``distortion_sigma_px`` of the ground-truth sidecar).

Per frame ``f`` and view ``v``, over the points ``X_p`` of a fixed grid on the targets
(:func:`sigma_points`, about 256 points in all) whose flat pixel lies in that view's image,

    sigma_{f,v,c} = sqrt( mean_p (x_c(X_p, t_f) - x_flat,c(X_p))^2 ),   c in {x, y},

the root mean square of the true refractive distortion ``d = x(t) - x_flat`` (Alterman eq. 12;
``distorted_projection``) about zero: the spread of the model's zero-mean ``d ~ N(0, sigma^2)``.
It is taken about zero rather than about the frame's mean over the points because the patch of
water a view looks through is small next to the long waves, whose tilt shifts every point of a
frame alike: that shift is distortion too (in ``paper`` the rms is 7.7 / 6.8 px, as the
sequence statistics' sigma 7.6 / 6.9 px, while the spread about the frame mean is 5.9 / 5.3 px).
A point whose light does not reach the camera that frame is left out; NaN (JSON null) when no
point is. Frame ``f``'s waves are those of the frame time in every view, its cameras and targets
those of the frame (:meth:`Scenario.frame_cameras`, :meth:`Scenario.scene_at`), as for the
sidecar's ``distorted_pixels``.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import RefractiveCamera
from .distorted_projection import project_through_surface
from .ray_tracer import HeightField
from .scenario import Scenario, sample_points

SIDECAR_KEY = 'distortion_sigma_px'
SIGMA_POINTS = 256  # about this many points over all targets


def points_per_side(targets: int, total: int = SIGMA_POINTS) -> int:
    """Grid points per side on each of ``targets`` boards for ~``total`` in all: ``ceil(sqrt(total / targets))``."""
    return max(2, math.ceil(math.sqrt(total / max(targets, 1))))


def sigma_points(scenario: Scenario, frame: int) -> np.ndarray:
    """The (P, 3) points the sigma of frame ``frame`` is taken over: a grid on every target of the frame."""
    return sample_points(scenario, points_per_side(len(scenario.scene.targets)), frame)


def rms_distortion(flat: np.ndarray, distorted: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """``sqrt(mean_p (distorted - flat)^2)`` per axis (..., 2) over the points axis -2 of (..., P, 2) pixels,
    counting the points ``seen`` (..., P) whose ``distorted`` pixel is finite; NaN where none is."""
    d = np.asarray(distorted, dtype=np.float64) - np.asarray(flat, dtype=np.float64)
    ok = np.asarray(seen, dtype=bool)[..., None] & np.isfinite(d)
    n = ok.sum(axis=-2)
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.sqrt(np.where(ok, d * d, 0.0).sum(axis=-2) / np.where(n > 0, n, np.nan))


def frame_sigma(cameras: tuple[RefractiveCamera, ...], surface: HeightField, t: float,
                points: np.ndarray) -> np.ndarray:
    """The true distortion sigma (V, 2) in px (x, y) of ``points`` (P, 3) in each of ``cameras`` through
    ``surface`` at time ``t`` (module docstring): over the points whose flat pixel is in the view's image."""
    out = np.empty((len(cameras), 2))
    for v, cam in enumerate(cameras):  # one vectorised projection of all points per view
        flat = cam.project(points)
        distorted, _ = project_through_surface(cam, surface, t, points)
        out[v] = rms_distortion(flat.pixels, distorted, flat.in_image)
    return out


def scenario_frame_sigma(scenario: Scenario, frame: int) -> np.ndarray:
    """:func:`frame_sigma` of frame ``frame`` of ``scenario`` (its cameras, targets and waves of that frame)."""
    return frame_sigma(scenario.frame_cameras(frame), scenario.surface, scenario.frame_time(frame),
                       sigma_points(scenario, frame))


def sigma_json(sigma: np.ndarray) -> list:
    """(F, V, 2) sigmas as nested lists for the sidecar, NaN as None (JSON null)."""
    a = np.asarray(sigma, dtype=np.float64)
    return np.where(np.isfinite(a), a, None).tolist()


def distortion_sigma(truth: str | Path | Mapping[str, Any]) -> np.ndarray:
    """The sidecar's ``distortion_sigma_px`` as an (F, V, 2) float array (px; NaN where no point was seen).

    ``truth``: the path of a ``ground_truth.json`` (or of the bag directory holding it), or the parsed
    mapping. InputError if the sidecar has no such key (a bag simulated before it existed) or it is not
    ``frames`` x ``views`` x 2 numbers."""
    data = truth if isinstance(truth, Mapping) else _read(Path(truth))
    if SIDECAR_KEY not in data:
        raise InputError(f'the ground-truth sidecar has no {SIDECAR_KEY!r} (simulated before it was written: '
                         'simulate the bag again)')
    raw = data[SIDECAR_KEY]
    try:
        arr = np.array(raw, dtype=np.float64)  # None -> NaN; a ragged list: ValueError
    except (TypeError, ValueError):
        raise InputError(f'{SIDECAR_KEY!r} must be frames x views x 2 numbers') from None
    frames, views = data.get('frames'), data.get('views')
    want = (frames if isinstance(frames, int) else None, len(views) if isinstance(views, list) else None, 2)
    if arr.ndim != 3 or any(w is not None and w != n for w, n in zip(want, arr.shape)) or np.isinf(arr).any():
        raise InputError(f'{SIDECAR_KEY!r} must be frames x views x 2 numbers '
                         f'({want[0]} x {want[1]} x 2), got shape {arr.shape}')
    return arr


def _read(path: Path) -> Mapping[str, Any]:
    """The parsed JSON object of ``path`` (a ``ground_truth.json``, or a bag directory holding one)."""
    if path.is_dir():
        path = path / 'ground_truth.json'
    try:
        data = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f'{path}: cannot be read as a ground-truth sidecar ({exc})') from None
    if not isinstance(data, Mapping):
        raise InputError(f'{path}: not a ground-truth sidecar (not a JSON object)')
    return data

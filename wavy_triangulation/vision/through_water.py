"""Evaluation of :mod:`.lk_tracker` on real video seen through a wavy water surface.

The CMU / ILIM sequences (Tian & Narasimhan 2009) and the James & Pouya (ICCV 2019)
composites have no per-point ground truth, so the evaluation measures what can be
measured without it: how long tracks seeded at frame 0 survive (never respawned), the
forward-backward error of every attempted step, and the reasons for every loss.

Composite mp4s stack the real distorted input (rows 0-511, with red/blue markers and
black "sigma" labels drawn on it) over the authors' restored output (rows 512+):
:func:`load_composite` keeps the input half and :func:`marker_mask` flags the drawings.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .lk_tracker import Reason, TrackerParams, extract_templates, refresh_templates, track

COMPOSITE_INPUT_ROWS = 512


def load_video(path: str | Path, rows: int | None = None) -> np.ndarray:
    """All frames (F, H, W) uint8 grey of a video file (``rows``: keep only the top rows).

    Raises FileNotFoundError / ValueError when the file is missing or decodes no frame.
    """
    return _read(path, rows)[0]


def load_composite(path: str | Path, dilate_px: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The distorted-input half of a James & Pouya composite: grey frames (F, 512, W) and
    per-frame marker masks (F, 512, W) bool (True on drawn markers, see :func:`marker_mask`)."""
    grey, colour = _read(path, COMPOSITE_INPUT_ROWS, keep_colour=True)
    return grey, np.stack([marker_mask(c, dilate_px) for c in colour])


def _read(path: str | Path, rows: int | None, keep_colour: bool = False) -> tuple[np.ndarray, list]:
    if not Path(path).is_file():
        raise FileNotFoundError(f'no video at {path}')
    cap = cv2.VideoCapture(str(path))
    grey, colour = [], []
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            frame = frame[:rows] if rows is not None else frame
            grey.append(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame)
            if keep_colour:
                colour.append(frame)
    finally:
        cap.release()
    if not grey:
        raise ValueError(f'{path}: no frame could be decoded')
    return np.stack(grey), colour


def marker_mask(frame_bgr: np.ndarray, dilate_px: int = 4) -> np.ndarray:
    """(H, W) bool, True on the drawn overlays of a composite's input half.

    Markers are pure red/blue strokes; labels are black boxes with white text (the filmed
    scenes are never that dark). Both are dilated by ``dilate_px``
    so that text inside a box and anti-aliased fringes are covered. Rows 512+ (the
    restored output) must be cut off by the caller (:func:`load_composite` does).
    """
    b, g, r = (frame_bgr[..., i].astype(np.int16) for i in range(3))
    # Pure red / pure blue strokes: the filmed blue tiles keep green near 130, markers near 0.
    red = (r > 150) & (g < 80) & (b < 80)
    blue = (b > 150) & (g < 80) & (r < 80)
    drawn = red | blue | (np.maximum(np.maximum(r, g), b) < 35)
    k = 2 * int(dilate_px) + 1
    return cv2.dilate(drawn.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))) > 0


@dataclass(frozen=True)
class TrackingEvaluation:
    """Outcome of :func:`evaluate_tracking` over F frames and N seeded tracks.

    ``survival_fraction`` (N,): frames a track was alive (frame 0 included) / F.
    ``fb_median/p90/p95``: forward-backward error (px) over every attempted step of a live
    track (steps where LK itself failed excluded). ``alive`` (F,): live tracks per frame.
    ``losses``: count per :class:`Reason` name (``MASKED``: entered an overlay).
    ``tracks`` (F, N, 2): positions, NaN once lost.
    """

    n_tracks: int
    survival_fraction: np.ndarray
    median_survival: float
    fb_median: float
    fb_p90: float
    fb_p95: float
    alive: np.ndarray
    losses: dict[str, int]
    tracks: np.ndarray


def saddle_points(img: np.ndarray, max_points: int = 200, min_distance: int = 7, sigma: float = 2.0,
                  quality: float = 0.05, mask: np.ndarray | None = None) -> np.ndarray:
    """Checkerboard-corner-like points (M, 2): local maxima of ``-det(Hessian)`` (X-junctions
    are saddles of the smoothed intensity), refined with ``cv2.cornerSubPix``."""
    g = cv2.GaussianBlur(img.astype(np.float32), (0, 0), sigma)
    dxx, dyy, dxy = cv2.Sobel(g, -1, 2, 0), cv2.Sobel(g, -1, 0, 2), cv2.Sobel(g, -1, 1, 1)
    response = np.maximum(dxy * dxy - dxx * dyy, 0.0)
    peak = cv2.dilate(response, np.ones((2 * min_distance + 1,) * 2, np.uint8))
    keep = (response >= peak) & (response > quality * response.max())
    if mask is not None:
        keep &= mask.astype(bool)
    ys, xs = np.nonzero(keep)
    order = np.argsort(-response[ys, xs])[:max_points]
    pts = np.stack([xs[order], ys[order]], axis=1).astype(np.float32)
    if len(pts):
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        pts = cv2.cornerSubPix(img, pts.reshape(-1, 1, 2), (5, 5), (-1, -1), crit).reshape(-1, 2)
    return pts.astype(np.float64)


def seed_points(frame: np.ndarray, mask: np.ndarray | None = None, max_corners: int = 200,
                min_distance: int = 7, saddles: bool = False, border: int = 12) -> np.ndarray:
    """Seeds (N, 2): ``cv2.goodFeaturesToTrack`` corners (plus :func:`saddle_points` when
    ``saddles``) inside ``mask`` (True = usable) and ``border`` px from the edge."""
    usable = np.zeros(frame.shape, np.uint8)
    usable[border:-border, border:-border] = 1
    if mask is not None:
        usable &= mask.astype(np.uint8)
    pts = cv2.goodFeaturesToTrack(frame, max_corners, 0.01, min_distance, mask=usable, blockSize=7)
    pts = np.zeros((0, 2)) if pts is None else pts.reshape(-1, 2).astype(np.float64)
    if saddles:
        extra = saddle_points(frame, max_corners, min_distance, mask=usable)
        if len(pts) and len(extra):  # drop saddles already covered by a corner
            d = np.linalg.norm(extra[:, None] - pts[None], axis=-1).min(axis=1)
            extra = extra[d >= min_distance]
        pts = np.concatenate([pts, extra])
    return pts


def evaluate_tracking(frames: np.ndarray, params: TrackerParams = TrackerParams(), mask: np.ndarray | None = None,
                      max_corners: int = 200, saddles: bool = False, use_templates: bool = True
                      ) -> TrackingEvaluation:
    """Seed tracks at frame 0 and follow them through ``frames`` (F, H, W) uint8, never respawning.

    ``mask``: (H, W) or (F, H, W), True where the image shows the scene (False on overlays).
    Seeds avoid every pixel ever masked; a track that lands in a masked pixel is lost
    (``MASKED``). With ``use_templates`` the birth patches are passed to :func:`track`.
    """
    frames = np.asarray(frames)
    n_frames = len(frames)
    valid = None if mask is None else np.broadcast_to(np.asarray(mask, bool), frames.shape)
    seeds = seed_points(frames[0], None if valid is None else valid.all(axis=0), max_corners, saddles=saddles)
    n = len(seeds)
    templates = extract_templates(frames[0], seeds, params.patch_size) if use_templates else None
    tracks = np.full((n_frames, n, 2), np.nan)
    tracks[0] = seeds
    alive = np.ones(n, bool)
    life = np.ones(n, int)
    fb_all: list[np.ndarray] = []
    losses = {r.name: 0 for r in Reason if r is not Reason.OK}
    losses['MASKED'] = 0
    for f in range(1, n_frames):
        res = track(frames[f - 1], frames[f], tracks[f - 1], params, templates)
        fb_all.append(res.fb_error[alive & np.isfinite(res.fb_error)])
        ok = res.ok & alive
        for r in Reason:
            if r is not Reason.OK:
                losses[r.name] += int(np.sum(alive & (res.reason == int(r))))
        if valid is not None and ok.any():
            xy = np.rint(res.points[ok]).astype(int)
            inside = valid[f][xy[:, 1].clip(0, frames.shape[1] - 1), xy[:, 0].clip(0, frames.shape[2] - 1)]
            losses['MASKED'] += int(np.sum(~inside))
            ok[np.flatnonzero(ok)[~inside]] = False
        alive = ok
        life += alive
        tracks[f, alive] = res.points[alive]
        if templates is not None:
            templates = refresh_templates(templates, frames[f], tracks[f], np.where(alive, life - 1, 0),
                                          params.template_refresh)
    fb = np.concatenate(fb_all) if fb_all else np.zeros(0)
    pct = np.percentile(fb, [50, 90, 95]) if len(fb) else np.full(3, np.nan)
    survival = life / n_frames
    counts = np.isfinite(tracks[..., 0]).sum(axis=1)
    return TrackingEvaluation(n, survival, float(np.median(survival)) if n else 0.0, float(pct[0]), float(pct[1]),
                              float(pct[2]), counts, losses, tracks)

"""Frame-to-frame point tracking with explicit loss detection (pyramidal Lucas-Kanade).

Under a wavy surface a pixel can jump 10-20 px between frames, and a lost track that
goes unnoticed ruins the triangulation far more than one that is dropped (Alterman et
al. 2017, §7, Figs. 11-12). So every call returns, per point, whether it is still
trusted and *why not*:

* ``LOST_FLOW``    LK itself failed (status 0: flat patch or left the image);
* ``FB``           forward-backward error ``|LK_back(LK_fwd(p)) - p|`` above threshold;
* ``APPEARANCE``   the NCC of the new patch against the previous patch (and, when given,
                   the track's birth template) is below threshold;
* ``OUT_OF_IMAGE`` the new point is too near the border for a full patch;
* ``STEP``         the jump is implausibly large;
* ``BAD_INPUT``    the frames are not equal-size, non-empty grey uint8 images.

Two measurements refine a tracked pixel: :func:`refine_to_templates` aligns it to a
fixed template (the track's birth patch: LK from the last frame alone drifts, its errors
add up), and :func:`align` finds one image's patch in another image (across views).

The pyramids are built inside ``cv2.calcOpticalFlowPyrLK``: its Python binding does not
accept pre-built ``cv2.buildOpticalFlowPyramid`` output (opencv/opencv#4777, #7236), and
building them costs ~0.3 ms per image, under a tenth of the per-point LK work at 300 tracks.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import cv2
import numpy as np

from .. import compiled
from ..compiled import patch_kernels


class Reason(IntEnum):
    """Why a track is not OK (``TrackResult.reason``)."""

    OK = 0
    LOST_FLOW = 1
    FB = 2
    APPEARANCE = 3
    OUT_OF_IMAGE = 4
    STEP = 5
    BAD_INPUT = 6


@dataclass(frozen=True)
class TrackerParams:
    """Lucas-Kanade and loss-detection settings.

    Tuned on the simulated ``pool`` scenario (truth) and the real CMU checkerboard: a
    21 px window on 3 levels sees a 20 px jump as 2.5 px on the coarsest level, while a
    smaller window is more accurate but ambiguous on large uniform regions. Correct
    tracks under non-rigid refraction often show 1-3 px forward-backward disagreement,
    whereas a true loss (jump onto other texture) shows many px, hence 3 px. The birth
    template deforms with the waves, so its threshold is low (0.3) and callers renew it
    every ``template_refresh`` frames (:func:`refresh_templates`): it still flags ~97 % of
    tracks teleported 15 px onto different texture in the pool scenario, and corner tracks
    on the strongly distorted real checkerboard survive 0.57 of the sequence (0.42 with the
    birth template kept for ever).
    """

    win_size: int = 21            # LK window side (px, odd)
    max_level: int = 3            # pyramid levels above the base image
    # the backward pass starts at the track's previous pixel (a correct track comes back to it,
    # within the FB threshold), so it needs far fewer levels than the forward search; -1: as forward
    backward_max_level: int = 1
    max_iterations: int = 15      # LK termination: iterations ...
    epsilon: float = 0.02         # ... or an update below this (px)
    min_eig_threshold: float = 1e-4  # LK status 0 below this gradient-matrix eigenvalue
    fb_threshold_px: float = 3.0  # largest accepted forward-backward error
    min_ncc: float = 0.5          # smallest accepted NCC against the previous patch
    min_template_ncc: float = 0.3  # ... and against the birth template (when given)
    patch_size: int = 11          # NCC patch side (px, odd)
    max_step_px: float = 40.0     # largest accepted displacement per frame
    template_refresh: int = 10    # callers renew a track's template every this many frames (0 = never):
    # waves and perspective slowly change a patch; a jump changes it at once

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise ValueError(f'TrackerParams.{name} {why}, got {getattr(self, name)!r}')

        for name in ('win_size', 'patch_size'):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 3 or v % 2 == 0:
                bad(name, 'must be an odd integer >= 3')
        if not isinstance(self.template_refresh, (int, np.integer)) or self.template_refresh < 0:
            bad('template_refresh', 'must be a non-negative integer')
        if not isinstance(self.backward_max_level, (int, np.integer)) or self.backward_max_level < -1:
            bad('backward_max_level', 'must be an integer >= -1')
        for name in ('max_level', 'max_iterations'):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < (0 if name == 'max_level' else 1):
                bad(name, 'must be a non-negative integer' if name == 'max_level' else 'must be an integer >= 1')
        for name in ('epsilon', 'fb_threshold_px', 'max_step_px', 'min_eig_threshold'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v > 0):
                bad(name, 'must be a positive finite number')
        for name in ('min_ncc', 'min_template_ncc'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and -1.0 <= v <= 1.0):
                bad(name, 'must be in [-1, 1]')

    @property
    def criteria(self) -> tuple[int, int, float]:
        return (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, int(self.max_iterations), float(self.epsilon))


@dataclass(frozen=True)
class TrackResult:
    """Per-point outcome of :func:`track`: ``points`` (N, 2) new positions (x, y) (NaN where
    lost), ``ok`` (N,) bool, ``fb_error`` (N,) px (inf where unknown), ``ncc`` (N,) the
    lowest appearance similarity checked (-1 where unknown), ``reason`` (N,) uint8 :class:`Reason`,
    ``patches`` (N, s, s) the appearance patches at the new positions (flat where not inside):
    the next call's ``previous_patches``."""

    points: np.ndarray
    ok: np.ndarray
    fb_error: np.ndarray
    ncc: np.ndarray
    reason: np.ndarray
    patches: np.ndarray | None = None  # (N, s, s) the new patches (at ``points`` in the next image)


def _valid_image(img: object) -> bool:
    return isinstance(img, np.ndarray) and img.dtype == np.uint8 and img.ndim == 2 and min(img.shape) >= 8


def sample_patches(img: np.ndarray, points: np.ndarray, size: int) -> np.ndarray:
    """Bilinear patches (N, size, size) float32 of grey ``img`` centred on ``points`` (N, 2):
    :func:`sample_patches_numpy`, by its compiled kernel (``compiled.patch_kernels``, the same bits) where
    that runs and ``img`` is uint8."""
    if compiled.enabled() and isinstance(img, np.ndarray) and img.dtype == np.uint8 and img.ndim == 2 \
            and 0 < size <= patch_kernels.MAX_SIZE:
        return patch_kernels.sample_patches(img, points, int(size))
    return sample_patches_numpy(img, points, size)


def sample_patches_numpy(img: np.ndarray, points: np.ndarray, size: int) -> np.ndarray:
    """Bilinear patches (N, size, size) float32 of grey ``img`` centred on ``points`` (N, 2) (the reference).

    All samples of one patch share the centre's sub-pixel fraction, so each patch is the
    fraction-weighted sum of four integer-shifted crops of one (size+1)^2 gather: a single
    ``take`` over all points, no Python loop (~0.4 ms for 300 patches of 11x11).
    Outside the image the border is replicated; a non-finite coordinate is moved far outside (-1e6): both
    non-finite give a flat patch of the corner pixel, one a patch of the border row or column.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    pts = np.where(np.isfinite(pts), pts, -1e6)
    h, w = img.shape[:2]
    corner = pts - (size - 1) / 2
    base = np.floor(corner)
    frac = (corner - base).astype(np.float32)
    base = np.clip(base, -size - 2, max(h, w) + 2).astype(np.int32)
    off = np.arange(size + 1, dtype=np.int32)
    cols = np.clip(base[:, 0, None] + off, 0, w - 1)
    rows = np.clip(base[:, 1, None] + off, 0, h - 1) * w
    crop = np.ascontiguousarray(img).ravel().take(rows[:, :, None] + cols[:, None, :]).astype(np.float32)
    fx, fy = frac[:, 0, None, None], frac[:, 1, None, None]
    across = crop[:, :, :-1] + fx * (crop[:, :, 1:] - crop[:, :, :-1])
    return across[:, :-1] + fy * (across[:, 1:] - across[:, :-1])


def extract_templates(img: np.ndarray, points: np.ndarray, size: int = 11) -> np.ndarray:
    """Birth templates (N, size, size) float32 of ``points`` (N, 2) in grey ``img``."""
    return sample_patches(img, points, size)


def refresh_templates(templates: np.ndarray, image: np.ndarray, points: np.ndarray, age: np.ndarray,
                      every: int) -> np.ndarray:
    """Templates (N, s, s) with those of tracks whose ``age`` (N,) (frames tracked) is a positive
    multiple of ``every`` replaced by their current patch at ``points`` (N, 2) in ``image``.

    The appearance check then compares against the track's look of at most ``every`` frames
    ago: slow change (waves, perspective) is followed, a sudden jump still is not."""
    if every <= 0 or not len(templates):
        return templates
    due = (age > 0) & (age % every == 0) & np.isfinite(points).all(axis=1)
    if due.any():
        templates = templates.copy()
        templates[due] = sample_patches(image, points[due], templates.shape[-1])
    return templates


def ncc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Zero-mean normalised cross-correlation (N,) of patch stacks (N, s, s); 0 where a patch is flat:
    :func:`ncc_numpy`, by its compiled kernel where that runs."""
    if compiled.enabled():
        k = int(np.prod(np.shape(a)[1:]))
        a2 = np.ascontiguousarray(np.asarray(a, np.float32).reshape(len(a), k))
        b2 = np.ascontiguousarray(np.asarray(b, np.float32).reshape(len(b), k))
        if a2.shape != b2.shape:
            raise ValueError(f'patch stacks of different shapes: {np.shape(a)} and {np.shape(b)}')
        return patch_kernels.ncc(a2, b2)
    return ncc_numpy(a, b)


def ncc_numpy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Zero-mean normalised cross-correlation (N,) of patch stacks (N, s, s); 0 where a patch is flat (the
    reference)."""
    a = a.reshape(len(a), int(np.prod(a.shape[1:]))).astype(np.float32)  # (no -1: a stack may be empty)
    b = b.reshape(len(b), int(np.prod(b.shape[1:]))).astype(np.float32)
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean(axis=1, keepdims=True)
    den = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
    num = (a * b).sum(axis=1)
    return np.where(den > 1e-3 * a.shape[1], num / np.maximum(den, 1e-12), 0.0).astype(np.float32)


def _standardised(patches: np.ndarray) -> np.ndarray:
    a = patches - patches.mean(axis=(1, 2), keepdims=True)
    return a / np.maximum(a.std(axis=(1, 2), keepdims=True), 1e-3)


@dataclass(frozen=True)
class AlignmentOperator:
    """What inverse-compositional alignment to templates (N, s, s) needs of them, computed once per template:
    ``standardised`` (N, s*s) (zero mean, unit variance), ``steps`` (N, 2, s*s) the rows of ``H^-1 g^T``
    (``g`` the template's gradient, ``H = g^T g``) and ``textured`` (N,) (``H`` well conditioned)."""

    standardised: np.ndarray
    steps: np.ndarray
    textured: np.ndarray

    @classmethod
    def of(cls, templates: np.ndarray) -> 'AlignmentOperator':
        tpl = np.asarray(templates, dtype=np.float32)
        if tpl.ndim != 3 or tpl.shape[1] != tpl.shape[2]:
            raise ValueError(f'templates must have shape (N, s, s), got {tpl.shape}')
        n, size = len(tpl), tpl.shape[-1]
        t = _standardised(tpl)
        gy, gx = np.gradient(t, axis=(1, 2))
        grad = np.stack([gx.reshape(n, size * size), gy.reshape(n, size * size)], axis=1)  # (N, 2, s*s)
        h = np.einsum('nck,ndk->ncd', grad, grad)
        det = h[:, 0, 0] * h[:, 1, 1] - h[:, 0, 1] ** 2
        textured = det > 1e-6 * np.maximum(h[:, 0, 0] + h[:, 1, 1], 1e-12) ** 2
        inv = np.linalg.inv(np.where(textured[:, None, None], h, np.eye(2, dtype=np.float32)))
        return cls(t.reshape(n, size * size), np.einsum('ncd,ndk->nck', inv, grad).astype(np.float32), textured)

    def take(self, rows: np.ndarray) -> 'AlignmentOperator':
        return AlignmentOperator(self.standardised[rows], self.steps[rows], self.textured[rows])


def refine_to_templates(image: np.ndarray, points: np.ndarray, templates: np.ndarray | AlignmentOperator, *,
                        iterations: int = 5, max_shift_px: float = 3.0, tolerance_px: float = 0.05
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixels (N, 2) where ``templates`` (N, s, s), or their :class:`AlignmentOperator`, best match grey
    ``image`` near ``points`` (N, 2); ok (N,); and the NCC (N,) of the match (-1 where not ok).

    Translation-only inverse-compositional Lucas-Kanade (Baker & Matthews 2004, §3.2) on standardised
    patches (zero mean, unit variance: gain and offset do not move the result): with ``g`` the gradient of
    the template, ``dp = H^-1 sum g (I(x + p) - T)``, ``H = sum g g^T`` (fixed: computed once), ``p <- p - dp``,
    all points at once; the NCC of standardised patches is ``1 - mean((I - T)^2) / 2``. Aligning every
    frame to the track's birth template, not only to the last frame, is what keeps a track from drifting
    (Matthews, Ishikawa & Baker 2004, "The template update problem").
    ``ok``: converged (last step below ``tolerance_px``, within ``iterations``; ~98 % of tracks take <= 5
    after LK) within ``max_shift_px`` of ``points``; elsewhere the input point is returned."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    op = templates if isinstance(templates, AlignmentOperator) else AlignmentOperator.of(templates)
    n = len(pts)
    if len(op.textured) != n:
        raise ValueError(f'{len(op.textured)} templates for {n} points')
    if not n or not _valid_image(image) or not np.isfinite(pts).all(axis=1).any():
        return pts.copy(), np.zeros(n, bool), np.full(n, -1.0, np.float32)
    if compiled.enabled() and op.standardised.shape[1] <= patch_kernels.MAX_SIZE ** 2:
        return patch_kernels.refine_to_templates(image, pts, op.standardised, op.steps, op.textured, iterations,
                                                 max_shift_px, tolerance_px)
    return _refine_to_templates_numpy(image, pts, op, iterations, max_shift_px, tolerance_px)


def _refine_to_templates_numpy(image: np.ndarray, pts: np.ndarray, op: AlignmentOperator, iterations: int,
                               max_shift_px: float, tolerance_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`refine_to_templates` in numpy, all points at once (the reference of its kernel)."""
    n = len(pts)
    size = int(round(np.sqrt(op.standardised.shape[1])))
    similarity = np.full(n, -1.0, np.float32)
    finite = np.isfinite(pts).all(axis=1)
    textured = finite & op.textured
    p = np.where(finite[:, None], pts, 0.0)
    step = np.full(n, np.inf)
    active = np.flatnonzero(textured)
    for _ in range(iterations):
        if not len(active):
            break
        e = _standardised(sample_patches_numpy(image, p[active], size)).reshape(len(active), -1) - op.standardised[active]
        dp = np.einsum('nck,nk->nc', op.steps[active], e)
        p[active] -= dp
        step[active] = np.hypot(dp[:, 0], dp[:, 1])
        similarity[active] = 1.0 - 0.5 * np.einsum('nk,nk->n', e, e) / e.shape[1]
        active = active[step[active] >= tolerance_px]
    ok = textured & (step < tolerance_px) & (np.hypot(*(p - pts).T) <= max_shift_px)
    return np.where(ok[:, None], p, pts), ok, np.where(ok, similarity, -1.0).astype(np.float32)


def align(src_img: np.ndarray, dst_img: np.ndarray, src_points: np.ndarray, dst_guess: np.ndarray,
          params: TrackerParams = TrackerParams(), *, max_level: int = 1, max_shift_px: float = 3.0,
          win_size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Where the patches at ``src_points`` (N, 2) of ``src_img`` are in ``dst_img``, near ``dst_guess`` (N, 2).

    Lucas-Kanade from one view's image into another's (same size), started at the guess with
    ``max_level`` pyramid levels and a ``win_size`` window (default the tracker's). Returns ``points``
    (N, 2) and ``ok`` (N,): LK converged, finite, and moved at most ``max_shift_px`` from the guess
    (elsewhere ``points`` is the guess). Invalid images: nothing is ok."""
    src = np.asarray(src_points, dtype=np.float64).reshape(-1, 2)
    guess = np.asarray(dst_guess, dtype=np.float64).reshape(-1, 2)
    if src.shape != guess.shape:
        raise ValueError(f'src_points and dst_guess must have the same shape (N, 2), got {src.shape} and {guess.shape}')
    n = len(src)
    finite = np.isfinite(src).all(axis=1) & np.isfinite(guess).all(axis=1)
    if not n or not finite.any() or not (_valid_image(src_img) and _valid_image(dst_img)) \
            or src_img.shape != dst_img.shape:
        return guess.copy(), np.zeros(n, bool)
    p0 = np.where(finite[:, None], src, 0.0).astype(np.float32).reshape(-1, 1, 2)
    g0 = np.where(finite[:, None], guess, 0.0).astype(np.float32).reshape(-1, 1, 2)
    win = int(params.win_size if win_size is None else win_size)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(src_img, dst_img, p0, g0, winSize=(win, win),
                                         maxLevel=max_level, criteria=params.criteria,
                                         minEigThreshold=params.min_eig_threshold,
                                         flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    p1 = p1.reshape(-1, 2).astype(np.float64)
    ok = finite & (st.ravel() == 1) & np.isfinite(p1).all(axis=1)
    ok &= np.linalg.norm(np.where(ok[:, None], p1, guess) - guess, axis=1) <= max_shift_px
    return np.where(ok[:, None], p1, guess), ok


def _lost(n: int, reason: Reason) -> TrackResult:
    return TrackResult(np.full((n, 2), np.nan), np.zeros(n, bool), np.full(n, np.inf), np.full(n, -1.0, np.float32),
                       np.full(n, int(reason), np.uint8))


def track(prev_img: np.ndarray, next_img: np.ndarray, points: np.ndarray, params: TrackerParams = TrackerParams(),
          templates: np.ndarray | None = None, previous_patches: np.ndarray | None = None,
          guess: np.ndarray | None = None, max_step_px: float | None = None,
          fb_threshold_px: float | None = None) -> TrackResult:
    """Track ``points`` (N, 2) (x, y) from ``prev_img`` to ``next_img`` (grey uint8, same size).

    ``guess`` (N, 2), optional: where each point is expected in ``next_img`` (the forward search
    starts there; NaN rows start at their point), e.g. a static point's prediction from its
    estimate and the distortion statistics. The ``STEP`` check then measures the jump from the
    guess, against ``max_step_px`` (default ``params.max_step_px``). ``fb_threshold_px``: the
    forward-backward limit of this call (default ``params.fb_threshold_px``).

    Forward LK, backward LK from the result, then NCC of ``params.patch_size`` patches
    (new vs previous, and vs ``templates`` (N, s, s) from :func:`extract_templates` when
    given). ``previous_patches`` (N, s, s), optional: the patches at ``points`` in ``prev_img``
    (the last call's ``patches``), which are then not sampled again. Invalid images mark every
    track ``BAD_INPUT``; malformed ``points`` raise ValueError. The first failed check in the
    order of :class:`Reason` is reported.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f'points must have shape (N, 2), got {pts.shape}')
    n = len(pts)
    if previous_patches is not None and np.shape(previous_patches) != (n, params.patch_size, params.patch_size):
        raise ValueError(f'previous_patches must have shape {(n, params.patch_size, params.patch_size)}, '
                         f'got {np.shape(previous_patches)}')
    if templates is not None and np.shape(templates) != (n, params.patch_size, params.patch_size):
        raise ValueError(f'templates must have shape {(n, params.patch_size, params.patch_size)}, '
                         f'got {np.shape(templates)}')
    if not (_valid_image(prev_img) and _valid_image(next_img)) or prev_img.shape != next_img.shape:
        return _lost(n, Reason.BAD_INPUT)
    if n == 0:
        return _lost(0, Reason.OK)
    win = (params.win_size, params.win_size)
    finite = np.isfinite(pts).all(axis=1)
    p0 = np.where(finite[:, None], pts, 0.0).astype(np.float32).reshape(-1, 1, 2)
    lk = dict(winSize=win, maxLevel=params.max_level, criteria=params.criteria,
              minEigThreshold=params.min_eig_threshold)
    start = pts
    if guess is not None:
        g = np.asarray(guess, dtype=np.float64)
        if g.shape != pts.shape:
            raise ValueError(f'guess must have shape {pts.shape}, got {g.shape}')
        start = np.where(np.isfinite(g).all(axis=1)[:, None], g, pts)
        g0 = np.where(finite[:, None], start, 0.0).astype(np.float32).reshape(-1, 1, 2)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev_img, next_img, p0, g0, **lk, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    else:
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev_img, next_img, p0, None, **lk)
    if params.backward_max_level < 0:
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(next_img, prev_img, p1, None, **lk)
    else:
        back = {**lk, 'maxLevel': params.backward_max_level, 'flags': cv2.OPTFLOW_USE_INITIAL_FLOW}
        p0b, st2, _ = cv2.calcOpticalFlowPyrLK(next_img, prev_img, p1, p0.copy(), **back)
    p1, p0b = p1.reshape(-1, 2).astype(np.float64), p0b.reshape(-1, 2).astype(np.float64)
    fb = np.linalg.norm(p0b - pts, axis=1)
    flow_ok = finite & (st1.ravel() == 1) & (st2.ravel() == 1) & np.isfinite(p1).all(axis=1)
    fb = np.where(flow_ok, fb, np.inf)

    h, w = next_img.shape
    r = params.patch_size // 2
    inside = flow_ok & (p1[:, 0] >= r) & (p1[:, 1] >= r) & (p1[:, 0] <= w - 1 - r) & (p1[:, 1] <= h - 1 - r)
    step = np.linalg.norm(p1 - start, axis=1)
    limit = params.max_step_px if max_step_px is None else float(max_step_px)

    similarity = np.full(n, -1.0, np.float32)
    appearance_ok = np.zeros(n, bool)
    size = params.patch_size
    patches = np.zeros((n, size, size), np.float32)
    if inside.any():
        new = sample_patches(next_img, p1[inside], size)
        patches[inside] = new
        old = sample_patches(prev_img, pts[inside], size) if previous_patches is None \
            else np.asarray(previous_patches, np.float32)[inside]
        s = ncc(new, old)
        good = s >= params.min_ncc
        if templates is not None:
            st = ncc(new, np.asarray(templates, np.float32)[inside])
            good &= st >= params.min_template_ncc
            s = np.minimum(s, st)
        similarity[inside] = s
        appearance_ok[inside] = good

    reason = np.full(n, int(Reason.OK), np.uint8)
    checks = [(~flow_ok, Reason.LOST_FLOW), (fb > (params.fb_threshold_px if fb_threshold_px is None else fb_threshold_px), Reason.FB),
              (~appearance_ok & inside, Reason.APPEARANCE), (~inside, Reason.OUT_OF_IMAGE),
              (step > limit, Reason.STEP)]
    for failed, why in reversed(checks):  # reversed: the earliest failed check wins
        reason[failed] = int(why)
    ok = reason == int(Reason.OK)
    out = np.where(flow_ok[:, None], p1, np.nan)
    return TrackResult(out, ok, fb, similarity, reason, patches)

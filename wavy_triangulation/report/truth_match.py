"""Is this ground truth the one of the bag the output was made from?

A report against another scene's truth would print confident nonsense (0 % coverage,
errors of decimetres), so three things are checked before any error is computed:

* the stamps: every point cloud lies on the truth's frame grid ``start_ns + k / fps``
  (up to the right camera's delay and 1 ms), ``k`` within the truth's frames, one cloud a frame;
* the cameras, where the output bag carries their CameraInfo (``replay --with-inputs``):
  size, K and D as the truth states them;
* the scene: at its birth, a track's right-view pixel must lie where the truth's waves and
  targets put the point its left-view pixel sees (they do to a pixel or two on the right truth;
  tens of pixels off on another scene's, several on the same scene under other waves).

A mismatch is one ``InputError`` line saying what differs.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .ground_truth import BirthTruth
from .output_bag import OutputFrames
from .truth_file import GroundTruth

STAMP_TOLERANCE_NS = 1_000_000
MATCH_RADIUS_PX = 3.0       # a right-view birth pixel this close to the truth's is "explained" (90 % are < 1.7 px)
MIN_EXPLAINED = 0.5         # the right truth explains > 95 % of births on the shipped bags; another scene's, or
                            # the pool's with other waves (another seed, calm), 0-40 %
MIN_BIRTHS = 10             # fewer births than this say nothing either way


@dataclass(frozen=True)
class TruthMatch:
    """The truth fits the output: ``frames`` of its frames are in the output; ``notes`` are worth
    saying (e.g. an output that covers only part of the truth's frames)."""

    frames: int
    notes: tuple[str, ...]
    cameras_checked: tuple[str, ...] = ()  # the CameraInfo topics compared with the truth's cameras
    births_checked: int = 0                # track births whose right-view pixel was compared


def camera_info_topics(truth: GroundTruth) -> list[str]:
    """The simulator's CameraInfo topic of each view (what ``replay --with-inputs`` copies)."""
    return [f'/stereo/{v}/camera_info' for v in truth.views]


def _seconds(ns: int) -> str:
    return f'{ns / 1e9:.3f} s'


def _check_stamps(frames: OutputFrames, truth: GroundTruth) -> tuple[int, list[str]]:
    stamps = frames.stamps_ns.astype(np.int64)
    k = np.round((stamps - truth.start_ns) * truth.fps / 1e9).astype(np.int64)
    off = stamps - truth.frame_stamp_ns(k)
    bad = (off < -STAMP_TOLERANCE_NS) | (off > truth.right_delay_ns + STAMP_TOLERANCE_NS)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f'point-cloud stamp {_seconds(int(stamps[i]))} is {abs(int(off[i])) / 1e6:.1f} ms off the '
                         f'truth\'s frame times (start {_seconds(truth.start_ns)}, {truth.fps:g} fps): '
                         f'another bag, or stamped anew when recorded live')
    outside = (k < 0) | (k >= truth.frames)
    if outside.any():
        i = int(np.argmax(outside))
        raise InputError(f'the output has {len(np.unique(k))} frames, up to {_seconds(int(stamps[-1]))} '
                         f'(frame {int(k.max())}), but the truth of scenario {truth.name} has {truth.frames} '
                         f'({_seconds(truth.start_ns)} .. {_seconds(int(truth.frame_stamp_ns(truth.frames - 1)))})'
                         if k[i] >= 0 else
                         f'point-cloud stamp {_seconds(int(stamps[i]))} is before the truth\'s first frame '
                         f'({_seconds(truth.start_ns)})')
    distinct = len(np.unique(k))
    if distinct != len(k):
        raise InputError(f'the output has {len(k)} point clouds on {distinct} of the truth\'s frames '
                         f'(two clouds on one frame: two runs in one bag?)')
    notes = [] if distinct == truth.frames else \
        [f'the output covers {distinct} of the {truth.frames} frames of the truth']
    return distinct, notes


def _camera_mismatch(msg: object, truth: GroundTruth, view: int) -> str | None:
    cam = truth.cameras[view]
    size = (int(msg.width), int(msg.height))  # type: ignore[attr-defined]
    if size != cam.size:
        return f'size {size[0]}x{size[1]}, the truth\'s {cam.size[0]}x{cam.size[1]}'
    k = np.asarray(msg.k, dtype=np.float64).reshape(3, 3)  # type: ignore[attr-defined]
    if not np.allclose(k, cam.K, rtol=1e-6, atol=1e-6):
        return (f'fx {k[0, 0]:g} fy {k[1, 1]:g} cx {k[0, 2]:g} cy {k[1, 2]:g}, the truth\'s '
                f'{cam.K[0, 0]:g} {cam.K[1, 1]:g} {cam.K[0, 2]:g} {cam.K[1, 2]:g}')
    d = np.asarray(msg.d, dtype=np.float64)  # type: ignore[attr-defined]
    n = max(len(d), len(cam.D))
    if not np.allclose(np.pad(d, (0, n - len(d))), np.pad(cam.D, (0, n - len(cam.D))), rtol=1e-6, atol=1e-9):
        return (f'distortion [{", ".join(f"{x:g}" for x in d)}], the truth\'s '
                f'[{", ".join(f"{x:g}" for x in cam.D)}]')
    return None


def _check_cameras(frames: OutputFrames, truth: GroundTruth) -> tuple[str, ...]:
    checked = []
    for view, topic in enumerate(camera_info_topics(truth)):
        msg = frames.camera_infos.get(topic)
        if msg is None:
            continue
        if (why := _camera_mismatch(msg, truth, view)) is not None:
            raise InputError(f'the output bag\'s {topic} has {why} ({truth.views[view]} camera of scenario '
                             f'{truth.name})')
        checked.append(topic)
    return tuple(checked)


def _check_scene(births: BirthTruth, truth: GroundTruth) -> int:
    res = births.right_residual_px[np.isfinite(births.right_residual_px)]
    n_targets = int(np.isfinite(births.points).all(axis=1).sum())
    if len(births.ids) >= MIN_BIRTHS and n_targets < MIN_EXPLAINED * len(births.ids):
        raise InputError(f'in the truth\'s scene ({truth.name}) only {n_targets} of the output\'s {len(births.ids)} '
                         f'track births see a target: another scene\'s ground truth?')
    if len(res) < MIN_BIRTHS:
        return 0
    explained = float(np.mean(res <= MATCH_RADIUS_PX))
    if explained < MIN_EXPLAINED:
        raise InputError(f'the truth\'s scene ({truth.name}) explains only {100 * explained:.0f} % of the '
                         f'output\'s {len(res)} track births (right-view pixel within {MATCH_RADIUS_PX:g} px of the '
                         f'true one; median {float(np.median(res)):.1f} px off): the truth of another scene '
                         f'or other waves?')
    return len(res)


def check_truth_matches(frames: OutputFrames, truth: GroundTruth, births: BirthTruth,
                        bag: str | Path) -> TruthMatch:
    """TruthMatch if ``truth`` is the ground truth of the bag behind ``frames``, else InputError (one line)."""
    try:
        n, notes = _check_stamps(frames, truth)
        cameras = _check_cameras(frames, truth)
        n_births = _check_scene(births, truth)
    except InputError as exc:
        raise InputError(f'{truth.path} does not match {bag}: {exc}') from None
    return TruthMatch(n, tuple(notes), cameras, n_births)

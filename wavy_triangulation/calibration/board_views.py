"""Checkerboard views of a calibration bag: per board pose, each camera's corners.

A calibration bag holds one image topic per camera (raw ``Image`` or ``.../compressed``), the
cameras triggered together or nearly so. Images of the cameras are grouped by header stamp
(within ``slop_ns`` of the first camera's), decoded, and the board's inner corners detected
(:func:`board.detect_corners`), with a progress bar. A pose where a camera misses the board
keeps ``None`` for it: per-camera calibration can still use the others' corners, the rig
extrinsics only poses seen by both.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bag.image_decode import ImageDecodeError, decode_image
from ..bag.reader import read_messages
from ..progress import ProgressBar
from .board import Board, detect_corners


@dataclass(frozen=True)
class BoardView:
    """One board pose: its ``stamp_ns`` and per camera the corners (N, 2) px, or None."""

    stamp_ns: int
    corners: tuple[np.ndarray | None, ...]


def board_views(bag: str | Path, topics: Sequence[str | Sequence[str]], board: Board, *, slop_ns: int = 20_000_000,
                progress: bool = True) -> list[BoardView]:
    """The board poses of ``bag`` seen on ``topics`` (one per camera), in stamp order.

    A camera's entry may list candidate topics (e.g. raw and ``/compressed``): the first of
    them found in the bag is used (:func:`camera_topic_candidates`)."""
    options = [[t] if isinstance(t, str) else list(t) for t in topics]
    owner = {t: i for i, cands in enumerate(options) for t in cands}
    chosen: list[str | None] = [None] * len(options)
    images: list[dict[int, np.ndarray | None]] = [{} for _ in options]
    for item in read_messages(Path(bag), topics=set(owner)):
        cam = owner[item.topic]
        if chosen[cam] is None:
            chosen[cam] = item.topic
        elif chosen[cam] != item.topic:
            continue  # both transports recorded: keep the first one seen
        stamp = item.message.header.stamp
        ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        try:
            images[cam][ns] = decode_image(item.message)
        except ImageDecodeError:
            images[cam][ns] = None
    missing = [' or '.join(o) for o, c in zip(options, chosen) if c is None]
    if missing:
        raise ValueError(f'{bag}: no images on {"; ".join(missing)}')
    first = sorted(images[0])
    views = []
    with ProgressBar(len(first), 'corners', enabled=progress and len(first) > 0) as bar:
        for ns in first:
            corners = []
            for cam in images:
                near = min(cam, key=lambda s: abs(s - ns)) if cam else None
                img = cam[near] if near is not None and abs(near - ns) <= slop_ns else None
                corners.append(detect_corners(img, board) if img is not None else None)
            views.append(BoardView(ns, tuple(corners)))
            bar.update()
    return views


def camera_topic_candidates(name: str) -> tuple[str, str]:
    """``/stereo/<name>/image_raw`` and its ``/compressed``: the rig's default image topics."""
    return f'/stereo/{name}/image_raw', f'/stereo/{name}/image_raw/compressed'

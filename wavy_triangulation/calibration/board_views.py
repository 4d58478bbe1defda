"""Checkerboard views of a calibration bag: per board pose, each camera's corners.

A calibration bag holds one image topic per camera (raw ``Image`` or ``.../compressed``), the
cameras triggered together or nearly so. Images of the cameras are grouped by header stamp
(within ``slop_ns`` of the first camera's), decoded, and the board's inner corners detected
(:func:`board.detect_corners`, in threads), with a progress bar. A pose where a camera misses the board
keeps ``None`` for it: per-camera calibration can still use the others' corners, the rig
extrinsics only poses seen by both.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..frames.image_decode import ImageDecodeError, decode_image
from ..bag.reader import read_messages
from ..errors import InputError
from ..progress import ProgressBar
from .board import Board, detect_corners


@dataclass(frozen=True)
class BoardView:
    """One board pose: its ``stamp_ns``, per camera the corners (N, 2) px or None, and one line
    per image that could not be read (``problems``: topic, stamp and why)."""

    stamp_ns: int
    corners: tuple[np.ndarray | None, ...]
    problems: tuple[str, ...] = ()


def board_views(bag: str | Path, topics: Sequence[str | Sequence[str]], board: Board, *, slop_ns: int = 20_000_000,
                progress: bool = True, max_views: int | None = None, workers: int | None = None) -> list[BoardView]:
    """The board poses of ``bag`` seen on ``topics`` (one per camera), in stamp order.

    A camera's entry may list candidate topics (e.g. raw and ``/compressed``): the first of
    them found in the bag is used (:func:`camera_topic_candidates`). ``max_views`` keeps only
    the first poses (nothing later is decoded). Images are decoded and searched for the board
    by ``workers`` threads (default one per CPU: OpenCV releases the GIL); a corrupt image
    counts as a camera that missed the board."""
    if max_views is not None and max_views < 1:
        raise ValueError(f'max_views must be >= 1, got {max_views}')
    options = [[t] if isinstance(t, str) else list(t) for t in topics]
    owner = {t: i for i, cands in enumerate(options) for t in cands}
    chosen: list[str | None] = [None] * len(options)
    messages: list[dict[int, object]] = [{} for _ in options]
    for item in read_messages(Path(bag), topics=set(owner)):
        cam = owner[item.topic]
        if chosen[cam] is None:
            chosen[cam] = item.topic
        elif chosen[cam] != item.topic:
            continue  # both transports recorded: keep the first one seen
        stamp = item.message.header.stamp
        messages[cam][int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)] = item.message
    missing = [' or '.join(o) for o, c in zip(options, chosen) if c is None]
    if missing:
        raise InputError(f'{bag}: no images on {"; ".join(missing)}')
    first = sorted(messages[0])[:max_views]
    jobs: list[list[object | None]] = []
    for ns in first:
        row = []
        for cam in messages:
            near = min(cam, key=lambda s: abs(s - ns)) if cam else None
            row.append(cam[near] if near is not None and abs(near - ns) <= slop_ns else None)
        jobs.append(row)

    def corners_of(job: tuple[int, object | None]) -> tuple[np.ndarray | None, str | None]:
        cam, msg = job
        if msg is None:
            return None, None
        try:
            return detect_corners(decode_image(msg), board), None
        except ImageDecodeError as exc:
            stamp = msg.header.stamp  # type: ignore[attr-defined]
            return None, f'{chosen[cam]} image at {stamp.sec}.{stamp.nanosec:09d} s skipped: {exc}'

    flat = [(c, m) for row in jobs for c, m in enumerate(row)]
    found: list[tuple[np.ndarray | None, str | None]] = []
    with ProgressBar(len(flat), 'corners', enabled=progress and len(flat) > 0) as bar, \
            ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        for result in pool.map(corners_of, flat):
            found.append(result)
            bar.update()
    n = len(options)
    views = []
    for i, ns in enumerate(first):
        row = found[i * n:(i + 1) * n]
        views.append(BoardView(ns, tuple(c for c, _ in row), tuple(p for _, p in row if p)))
    return views


def camera_topic_candidates(name: str) -> tuple[str, str]:
    """``/stereo/<name>/image_raw`` and its ``/compressed``: the rig's default image topics."""
    return f'/stereo/{name}/image_raw', f'/stereo/{name}/image_raw/compressed'

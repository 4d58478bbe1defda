"""Read a replay's (or a recording of the node's) output bag back into arrays."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bag.reader import read_messages
from ..output_layout import CLOUD_DTYPE, TRACK_DTYPE, decode_cloud

POINTS, TRACKS = '/wavy_triangulation/points', '/wavy_triangulation/track_pixels'


@dataclass
class OutputFrames:
    """Per frame (stamp order): ``stamps_ns`` (F,), ``clouds`` list of CLOUD_DTYPE arrays and,
    where the bag has them, ``tracks`` list of TRACK_DTYPE arrays (stamp -> array)."""

    stamps_ns: np.ndarray
    clouds: list[np.ndarray]
    tracks: dict[int, np.ndarray]

    @property
    def n_points(self) -> np.ndarray:
        return np.array([len(c) for c in self.clouds])

    def last_estimates(self) -> np.ndarray:
        """The last estimate of every track id seen (CLOUD_DTYPE, one row per id)."""
        latest: dict[int, np.ndarray] = {}
        for cloud in self.clouds:
            for row in cloud:
                latest[int(row['id'])] = row
        return np.array(list(latest.values()), dtype=CLOUD_DTYPE)


def _stamp(msg: object) -> int:
    st = msg.header.stamp  # type: ignore[attr-defined]
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def read_output_bag(path: str | Path) -> OutputFrames:
    """The estimate clouds (and track pixels) of an output bag; ValueError if it has no estimates."""
    stamps, clouds, tracks = [], [], {}
    for item in read_messages(path, topics=[POINTS, TRACKS]):
        m = item.message
        if item.topic == POINTS:
            stamps.append(_stamp(m))
            clouds.append(decode_cloud(m.data, int(m.point_step), int(m.width), CLOUD_DTYPE))
        else:
            tracks[_stamp(m)] = decode_cloud(m.data, int(m.point_step), int(m.width), TRACK_DTYPE)
    if not clouds:
        raise ValueError(f'{path}: no {POINTS} messages (not an output bag of wavy-triangulation?)')
    order = np.argsort(stamps, kind='stable')
    return OutputFrames(np.asarray(stamps)[order], [clouds[i] for i in order], tracks)

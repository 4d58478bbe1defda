"""Read a replay's (or a recording of the node's) output bag back into arrays."""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from .. import yaml_io
from ..bag.reader import read_messages
from ..errors import InputError
from ..outputs.layout import CLOUD_DTYPE, TRACK_DTYPE, decode_cloud
from ..outputs.topics import POINTS, TRACK_PIXELS


@dataclass
class OutputFrames:
    """Per frame (stamp order): ``stamps_ns`` (F,), ``clouds`` list of CLOUD_DTYPE arrays and,
    where the bag has them, ``tracks`` (stamp -> TRACK_DTYPE array), ``camera_infos`` (topic -> the
    first CameraInfo of each camera-info topic asked for and present, e.g. with ``replay --with-inputs``)
    and ``custom_data`` (metadata.yaml's ``custom_data``, string keys and values)."""

    stamps_ns: np.ndarray
    clouds: list[np.ndarray]
    tracks: dict[int, np.ndarray]
    camera_infos: dict[str, object] = field(default_factory=dict)
    custom_data: dict[str, str] = field(default_factory=dict)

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


def custom_data(path: str | Path) -> dict[str, str]:
    """``custom_data`` of a rosbag2 directory's metadata.yaml ({} for a bare file or none)."""
    meta = Path(path) / 'metadata.yaml'
    try:
        info = yaml_io.read_checked(meta, yaml_io.METADATA_LIMITS)['rosbag2_bagfile_information']
        data = info.get('custom_data') or {}
    except (OSError, KeyError, TypeError, AttributeError, ValueError, InputError, yaml.YAMLError):
        return {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def read_output_bag(path: str | Path, camera_info_topics: Iterable[str] = ()) -> OutputFrames:
    """The estimate clouds (and track pixels, and the first message of each of ``camera_info_topics``
    present) of an output bag; InputError if it has no estimates."""
    infos = set(camera_info_topics)
    stamps, clouds, tracks, cams = [], [], {}, {}
    for item in read_messages(path, topics=[POINTS.bag_name, TRACK_PIXELS.bag_name, *infos]):
        m = item.message
        if item.topic == POINTS.bag_name:
            stamps.append(_stamp(m))
            clouds.append(decode_cloud(m.data, int(m.point_step), int(m.width), CLOUD_DTYPE))
        elif item.topic == TRACK_PIXELS.bag_name:
            tracks[_stamp(m)] = decode_cloud(m.data, int(m.point_step), int(m.width), TRACK_DTYPE)
        else:
            cams.setdefault(item.topic, m)
    if not clouds:
        raise InputError(f'{path}: no {POINTS.bag_name} messages (not an output bag of wavy-triangulation?)')
    order = np.argsort(stamps, kind='stable')
    return OutputFrames(np.asarray(stamps)[order], [clouds[i] for i in order], tracks, cams, custom_data(path))

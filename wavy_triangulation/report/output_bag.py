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
from ..outputs.topics import DIAGNOSTICS, POINTS, RIG_POSE, TRACK_PIXELS
from .distortion import DistortionSeries, DistortionStatus, distortion_series, distortion_status


@dataclass
class RigTrajectory:
    """The rig poses of an output bag (``rig_pose``, stamp order): ``stamps_ns`` (K,), ``positions`` (K, 3)
    (t_world_rig, m) and ``quaternions`` (K, 4) ``(x, y, z, w)`` in the world frame ``frame_id``."""

    stamps_ns: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    frame_id: str

    def __len__(self) -> int:
        return len(self.stamps_ns)


@dataclass
class OutputFrames:
    """Per frame (stamp order): ``stamps_ns`` (F,), ``clouds`` list of CLOUD_DTYPE arrays and,
    where the bag has them, ``tracks`` (stamp -> TRACK_DTYPE array), ``camera_infos`` (topic -> the
    first CameraInfo of each camera-info topic asked for and present, e.g. with ``replay --with-inputs``),
    ``custom_data`` (metadata.yaml's ``custom_data``, string keys and values), the clouds' ``frame_id``,
    the rig's ``trajectory`` (None: no rig_pose messages, a static rig) and the online ``distortion``
    statistics of its ``/diagnostics`` (None: it has no distortion statuses, e.g. an older output)."""

    stamps_ns: np.ndarray
    clouds: list[np.ndarray]
    tracks: dict[int, np.ndarray]
    camera_infos: dict[str, object] = field(default_factory=dict)
    custom_data: dict[str, str] = field(default_factory=dict)
    frame_id: str = ''
    trajectory: RigTrajectory | None = None
    distortion: DistortionSeries | None = None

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
    """The estimate clouds (and track pixels, the rig poses, the distortion statuses of ``/diagnostics``, and
    the first message of each of ``camera_info_topics`` present) of an output bag; InputError if it has no
    estimates or a distortion status is malformed."""
    infos = set(camera_info_topics)
    stamps, clouds, tracks, cams, poses = [], [], {}, {}, []
    statuses: list[DistortionStatus] = []
    frame_id = ''
    topics = [POINTS.bag_name, TRACK_PIXELS.bag_name, RIG_POSE.bag_name, DIAGNOSTICS.bag_name, *infos]
    for item in read_messages(path, topics=topics):
        m = item.message
        if item.topic == DIAGNOSTICS.bag_name:
            status = distortion_status(m)
            if status is not None:
                statuses.append(status)
        elif item.topic == POINTS.bag_name:
            stamps.append(_stamp(m))
            clouds.append(decode_cloud(m.data, int(m.point_step), int(m.width), CLOUD_DTYPE))
            frame_id = frame_id or str(m.header.frame_id)
        elif item.topic == TRACK_PIXELS.bag_name:
            tracks[_stamp(m)] = decode_cloud(m.data, int(m.point_step), int(m.width), TRACK_DTYPE)
        elif item.topic == RIG_POSE.bag_name:
            poses.append(m)
        else:
            cams.setdefault(item.topic, m)
    if not clouds:
        raise InputError(f'{path}: no {POINTS.bag_name} messages (not an output bag of wavy-triangulation?)')
    order = np.argsort(stamps, kind='stable')
    return OutputFrames(np.asarray(stamps)[order], [clouds[i] for i in order], tracks, cams, custom_data(path),
                        frame_id, _trajectory(poses), _distortion(statuses, path))


def read_distortion(path: str | Path) -> DistortionSeries | None:
    """Only the distortion statuses of an output bag's ``/diagnostics`` (None: it has none), as
    :func:`read_output_bag` gives them in ``OutputFrames.distortion``."""
    messages = read_messages(path, topics=[DIAGNOSTICS.bag_name])
    return _distortion([s for s in (distortion_status(item.message) for item in messages) if s is not None], path)


def _distortion(statuses: list[DistortionStatus], path: str | Path) -> DistortionSeries | None:
    """The series of the bag's distortion statuses (None: there are none); a malformed one is an InputError
    naming the bag."""
    try:
        return distortion_series(statuses)
    except InputError as exc:
        raise InputError(f'{path}: /diagnostics: {exc}') from None


def _trajectory(messages: list[object]) -> RigTrajectory | None:
    """The PoseStamped messages of ``rig_pose`` as arrays in stamp order (None: there are none)."""
    if not messages:
        return None
    messages = sorted(messages, key=_stamp)
    pose = [m.pose for m in messages]  # type: ignore[attr-defined]
    return RigTrajectory(np.array([_stamp(m) for m in messages], dtype=np.int64),
                         np.array([[p.position.x, p.position.y, p.position.z] for p in pose], dtype=np.float64),
                         np.array([[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
                                   for p in pose], dtype=np.float64),
                         str(messages[0].header.frame_id))  # type: ignore[attr-defined]

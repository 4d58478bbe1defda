"""In-air intrinsics from a bag's own ``sensor_msgs/CameraInfo``.

A camera driver publishes the calibration it was given (``camera_info_manager``) beside its
images, so a bag recorded for calibrating the ports already holds each camera's in-air
intrinsics when the cameras were calibrated in air beforehand. The first CameraInfo of each
camera's topic is used; a topic that is absent or carries no calibration (a driver with none
publishes an all-zero ``K``) is one line naming the topic and what to give instead.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..bag.reader import read_messages
from ..errors import InputError
from ..geometry import LensModel


def intrinsics_from_bag(bag: str | Path, info_topics: Sequence[str]) -> list[LensModel]:
    """The lens of the first CameraInfo on each of ``info_topics`` in ``bag``, in that order."""
    wanted = list(info_topics)
    infos: dict[str, object] = {}
    for item in read_messages(Path(bag), topics=set(wanted)):
        infos.setdefault(item.topic, item.message)
        if len(infos) == len(set(wanted)):
            break
    missing = [t for t in wanted if t not in infos]
    if missing:
        raise InputError(f'{bag}: no CameraInfo on {", ".join(missing)}: give each camera\'s in-air '
                         'intrinsics with --intrinsics')
    lenses = []
    for topic in wanted:
        info = infos[topic]
        k = getattr(info, 'k', None)
        if k is not None and len(k) == 9 and not np.any(np.asarray(k, dtype=np.float64)):
            raise InputError(f'{bag}: the CameraInfo on {topic} holds no calibration (K is all zeros): give the '
                             'camera\'s in-air intrinsics with --intrinsics')
        try:
            lenses.append(LensModel.from_camera_info(info))
        except InputError as exc:  # LensModel's checks of the message's fields
            raise InputError(f'{bag}: the CameraInfo on {topic} is not usable ({exc}): give the camera\'s '
                             'in-air intrinsics with --intrinsics') from None
    return lenses

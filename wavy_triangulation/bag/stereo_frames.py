"""A recorded bag as a sequence of approximately paired multi-camera frames (no ROS).

For each camera of the rig the image topic is read raw (``image_topic``) or
compressed (``image_topic + '/compressed'``), whichever the bag has; CameraInfo
and FluidPressure are kept current as they arrive. Images are paired across
cameras by :class:`~wavy_triangulation.pairing.ApproximateTimePairer`. A frame
whose image cannot be decoded is still yielded, with ``None`` for that view and
the reason in ``problems``, so callers keep going and report it.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geometry import LensModel
from ..pairing import ApproximateTimePairer
from ..rig import RigConfig
from .image_decode import ImageDecodeError, decode_image
from .reader import read_messages


@dataclass
class StereoFrame:
    """One paired frame: stamps and grey images per camera (rig order), current lenses and water height."""

    stamps_ns: list[int]
    images: list[np.ndarray | None]
    lenses: dict[str, LensModel]
    surface_height: float | None
    problems: list[str] = field(default_factory=list)

    @property
    def stamp_ns(self) -> int:
        return self.stamps_ns[0]


def stereo_frames(bag: str | Path, rig: RigConfig, *, slop_ns: int = 10_000_000, queue_size: int = 10,
                  pressure_topic: str = '/rig/pressure') -> Iterator[StereoFrame]:
    """Paired frames of ``bag`` in time order (see the module docstring)."""
    cams = rig.cameras
    image_topics = {}
    for i, cam in enumerate(cams):
        image_topics[cam.image_topic] = i
        image_topics[cam.image_topic.rstrip('/') + '/compressed'] = i
    info_topics = {cam.camera_info_topic: cam.name for cam in cams}
    pairer = ApproximateTimePairer(len(cams), slop_ns=slop_ns, queue_size=queue_size)
    lenses: dict[str, LensModel] = {}
    surface: float | None = None
    info_problems: list[str] = []
    pending: StereoFrame | None = None  # held until the log moves past its stamp: CameraInfo logged
    # at the image's own stamp (after it) still belongs to that frame
    for item in read_messages(bag, topics=[*image_topics, *info_topics, pressure_topic]):
        if pending is not None and item.log_time_ns > max(pending.stamps_ns):
            yield _finish(pending, lenses, surface)
            pending = None
        if item.topic == pressure_topic:
            p = float(item.message.fluid_pressure)
            if np.isfinite(p):
                surface = rig.water.surface_height_from_pressure(p)
            continue
        if item.topic in info_topics:
            try:
                lenses[info_topics[item.topic]] = LensModel.from_camera_info(item.message)
            except ValueError as exc:
                info_problems.append(f'{item.topic}: {exc}')
            continue
        view = image_topics[item.topic]
        stamp = int(item.message.header.stamp.sec) * 1_000_000_000 + int(item.message.header.stamp.nanosec)
        try:
            image: np.ndarray | str = decode_image(item.message)
        except ImageDecodeError as exc:
            image = f'{item.topic} at {stamp / 1e9:.3f} s: {exc}'
        for stamps, items in pairer.add(view, stamp, image):
            if pending is not None:
                yield _finish(pending, lenses, surface)
            problems = info_problems + [it for it in items if isinstance(it, str)]
            info_problems = []
            problems += pairer.stats.problems
            pairer.stats.problems.clear()
            pending = StereoFrame(stamps, [it if isinstance(it, np.ndarray) else None for it in items], {}, None,
                                  problems)
    if pending is not None:
        yield _finish(pending, lenses, surface)


def _finish(frame: StereoFrame, lenses: dict[str, LensModel], surface: float | None) -> StereoFrame:
    frame.lenses, frame.surface_height = dict(lenses), surface
    return frame

"""A recorded bag as a sequence of approximately paired multi-camera frames (no ROS).

For each camera of the rig the image topic is read raw (``image_topic``) or
compressed (``image_topic + '/compressed'``), whichever the bag has; CameraInfo
and FluidPressure are kept current as they arrive. Images are paired across
cameras by :class:`~wavy_triangulation.pairing.ApproximateTimePairer` (duplicates,
reordering, stray stamps and loops: see there). An image that cannot be decoded
never reaches the pairer (its stamp may be as broken as its data): the reason goes
into the next frame's ``problems``. An invalid CameraInfo is named in the frames'
``lens_problems`` until a valid one arrives. ``report``, if given, is filled as the
bag is read: what came in per topic and what became of it (``InputReport``), so a
caller can say why nothing came out.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geometry import LensModel
from ..frames.pairing import DEFAULT_JUMP_NS, ApproximateTimePairer, PairingStats
from ..rig import RigConfig
from ..frames.image_decode import ImageDecodeError, decode_image
from .reader import BagReadError, read_messages


@dataclass
class StereoFrame:
    """One paired frame: stamps and grey images per camera (rig order), current lenses and water height."""

    stamps_ns: list[int]
    images: list[np.ndarray | None]
    lenses: dict[str, LensModel]
    surface_height: float | None
    problems: list[str] = field(default_factory=list)
    lens_problems: dict[str, str] = field(default_factory=dict)  # camera -> why its CameraInfo was refused

    @property
    def stamp_ns(self) -> int:
        return self.stamps_ns[0]


@dataclass
class InputReport:
    """What :func:`stereo_frames` read: messages per topic, images decoded or not per camera topic,
    frames paired, the pairer's counters, and problem lines no frame carried (after the last one)."""

    messages: dict[str, int] = field(default_factory=dict)
    decoded: dict[str, int] = field(default_factory=dict)
    undecodable: dict[str, int] = field(default_factory=dict)
    frames: int = 0
    pairing: PairingStats = field(default_factory=PairingStats)
    problems: list[str] = field(default_factory=list)


def stereo_frames(bag: str | Path, rig: RigConfig, *, slop_ns: int = 10_000_000, queue_size: int = 10,
                  jump_ns: int = DEFAULT_JUMP_NS, pressure_topic: str = '/rig/pressure',
                  report: InputReport | None = None) -> Iterator[StereoFrame]:
    """Paired frames of ``bag`` in time order (see the module docstring)."""
    cams = rig.cameras
    image_topics = {}
    for i, cam in enumerate(cams):
        image_topics[cam.image_topic] = i
        image_topics[cam.image_topic.rstrip('/') + '/compressed'] = i
    info_topics = {cam.camera_info_topic: cam.name for cam in cams}
    pairer = ApproximateTimePairer(len(cams), slop_ns=slop_ns, queue_size=queue_size, jump_ns=jump_ns)
    report = report if report is not None else InputReport()
    report.pairing = pairer.stats
    lenses: dict[str, LensModel] = {}
    refused: dict[str, str] = {}
    surface: float | None = None
    problems: list[str] = []  # for the next frame
    pending: StereoFrame | None = None  # held until the log moves past its stamp: CameraInfo logged
    # at the image's own stamp (after it) still belongs to that frame
    messages = read_messages(bag, topics=[*image_topics, *info_topics, pressure_topic])
    while True:
        try:
            item = next(messages, None)
        except BagReadError:  # the bag breaks off: the frame in hand is complete, then say why
            if pending is not None:
                yield _finish(pending, lenses, surface, refused, report, problems)
            raise
        if item is None:
            break
        report.messages[item.topic] = report.messages.get(item.topic, 0) + 1
        if pending is not None and item.log_time_ns > max(pending.stamps_ns):
            yield _finish(pending, lenses, surface, refused, report, problems)
            pending = None
        if item.topic == pressure_topic:
            p = float(item.message.fluid_pressure)
            if np.isfinite(p):
                surface = rig.water.surface_height_from_pressure(p)
            continue
        if item.topic in info_topics:
            name = info_topics[item.topic]
            try:
                lenses[name] = LensModel.from_camera_info(item.message)
                refused.pop(name, None)
            except ValueError as exc:
                if refused.get(name) != str(exc):
                    problems.append(f'{item.topic}: CameraInfo refused: {exc}')
                refused[name] = str(exc)
            continue
        view = image_topics[item.topic]
        stamp = int(item.message.header.stamp.sec) * 1_000_000_000 + int(item.message.header.stamp.nanosec)
        try:
            image = decode_image(item.message)
        except ImageDecodeError as exc:
            report.undecodable[item.topic] = report.undecodable.get(item.topic, 0) + 1
            problems.append(f'{item.topic} at {stamp / 1e9:.3f} s: {exc}: image skipped')
            continue
        report.decoded[item.topic] = report.decoded.get(item.topic, 0) + 1
        sets = pairer.add(view, stamp, image)
        problems += pairer.take_problems()
        for stamps, images in sets:
            if pending is not None:
                yield _finish(pending, lenses, surface, refused, report, problems)
            pending = StereoFrame(stamps, list(images), {}, None, [])
    if pending is not None:
        yield _finish(pending, lenses, surface, refused, report, problems)
    report.problems += problems + pairer.take_problems()


def _finish(frame: StereoFrame, lenses: dict[str, LensModel], surface: float | None, refused: dict[str, str],
            report: InputReport, problems: list[str]) -> StereoFrame:
    """The frame with the current lenses, water height and refused CameraInfos, and the problems met
    since the previous frame was finished (``problems`` is emptied)."""
    frame.lenses, frame.surface_height, frame.lens_problems = dict(lenses), surface, dict(refused)
    frame.problems = problems[:]
    problems.clear()
    report.frames += 1
    return frame

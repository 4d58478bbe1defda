"""Read decoded messages of chosen topics from a recorded bag, in log-time order.

rosbag2 directories are read with ``rosbags`` (AnyReader, typestore from the
bag's own message definitions); bare ``.mcap`` files with ``mcap`` +
``mcap-ros2-support``. Both yield message objects with the ROS field names, so
consumers are duck-typed (e.g. ``LensModel.from_camera_info``).
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class BagReadError(ValueError):
    """A bag that cannot be opened or decoded; the message says why in one line."""


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    log_time_ns: int
    message: Any


def read_messages(path: str | Path, *, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Decoded messages of ``topics`` (all when None) from a bag directory or .mcap file."""
    path = Path(path)
    wanted = None if topics is None else set(topics)
    if not path.exists():
        raise FileNotFoundError(f'bag not found: {path}')
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        bare = sorted(path.glob('*.mcap'))
        if len(bare) == 1:  # a rosbag2 directory whose metadata.yaml was lost
            yield from _read_bare_mcap(bare[0], wanted)
            return
    if path.is_file() and path.suffix == '.mcap':
        yield from _read_bare_mcap(path, wanted)
        return
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
    except ImportError as exc:  # pragma: no cover - a dependency is missing
        raise BagReadError(f'rosbags is not installed: {exc}') from None
    try:
        with AnyReader([path]) as reader:
            conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
            for conn, stamp, raw in reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, stamp, reader.deserialize(raw, conn.msgtype))
    except (AnyReaderError, FileNotFoundError) as exc:
        raise BagReadError(f'{path}: cannot read bag ({exc})') from None


def _read_bare_mcap(path: Path, wanted: set[str] | None) -> Iterator[BagMessage]:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    try:
        with path.open('rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for schema, channel, message, decoded in reader.iter_decoded_messages(
                    topics=None if wanted is None else sorted(wanted), log_time_order=True):
                yield BagMessage(channel.topic, schema.name if schema else '', message.log_time, decoded)
    except McapError as exc:
        raise BagReadError(f'{path}: cannot read MCAP ({exc})') from None

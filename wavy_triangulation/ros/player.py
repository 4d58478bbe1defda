"""Real-time bag player (there is no ``ros2 bag play`` here): a recorded bag -> its topics (every topic by
default: the cameras, and the vehicle's FluidPressure, Imu and Odometry when the bag has them).

Messages are published in log-time order at their recorded spacing (divided by
``rate``) as serialized CDR, exactly as recorded (``Publisher.publish(bytes)``), so no
message is deserialised on the way. By default every header stamp is made live: a stamp
``s`` becomes ``start + (s - t0) / rate`` where ``t0`` is the bag's first log time and
``start`` the wall-clock time (the publishing node's clock) when the pass begins, so the
receiving node sees stamps close to "now" and its latency numbers are real; each loop
starts a new pass, so live stamps keep increasing. At ``rate`` != 1 the stamps are scaled
like the timing (a slowed-down world): a left/right offset of 3 ms becomes 3 ms / rate, so
the receiving node's ``slop`` must cover that. ``keep_stamps`` publishes the
recorded stamps untouched (a looped bag then goes back in time, as a real replay would).
Only types whose first field is a ``std_msgs/Header`` are restamped (patched in the
CDR bytes: 4-byte encapsulation, then ``int32 sec``, ``uint32 nanosec``).

QoS of the publishers: reliable, keep last ``depth`` (volatile) -- compatible with both
reliable and best-effort (sensor-data) subscribers.

``decompress`` republishes every ``.../compressed`` CompressedImage as a raw
``sensor_msgs/Image`` on the base topic (what a camera driver publishes on a robot, and what
``image_transport republish`` would make of a compressed recording); the images are decoded
once before playing, as many as ``DECOMPRESSED_CACHE_BYTES`` hold (the rest when due);
:attr:`BagPlayer.output_topics` says what is really published.

The bag is read by the bag layer (:mod:`..bag.reader`, :mod:`..bag.sources`): a file that is
not a bag is refused in one line; a file that breaks off or is damaged is played up to the
break, then a one-line :class:`BagReadError` says where. Message classes are imported only for
type names of the known ROS 2 message packages (:func:`message_class`): a bag names its types,
and importing a module a bag names would run that module. A channel with another type, another
encoding than CDR or an invalid topic name is skipped with one line.
"""
from __future__ import annotations

import heapq
import importlib
import struct
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rclpy.exceptions import NameValidationException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from ..bag.errors import BagReadError, BagTruncatedError, one_line
from ..frames.image_decode import decode_compressed_pixels
from ..bag.msgtypes import ChannelInfo, known_message_type, shown_type
from ..bag.reader import check_bag
from ..bag.sources import iter_file
from ..errors import ImageDecodeError, InputError, ParameterError


@dataclass
class PlayStats:
    """What a :meth:`BagPlayer.play` call sent (``per_topic`` by published topic)."""

    published: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    loops: int = 0
    max_late_ms: float = 0.0
    skipped_topics: list[str] = field(default_factory=list)
    undecodable: int = 0  # --decompress: CompressedImages that could not be decoded (not published)


IMAGE_TYPES = ('sensor_msgs/msg/Image', 'sensor_msgs/msg/CompressedImage')


def message_class(msgtype: str) -> Any:
    """The rclpy class of ``pkg/msg/Type`` from a known ROS 2 message package (InputError otherwise).

    Only ``<pkg>.msg`` of a package in :data:`~..bag.msgtypes.ROS_MESSAGE_PACKAGES` is ever
    imported, and the attribute must be a generated ROS message class."""
    pkg, name = known_message_type(msgtype)
    try:
        module = importlib.import_module(f'{pkg}.msg')
    except ImportError:
        raise InputError(f'message type {pkg}/msg/{name}: package {pkg} is not installed') from None
    cls = getattr(module, name, None)
    meta = type(cls)
    if not (isinstance(cls, type) and getattr(cls, '__module__', '').startswith(f'{pkg}.msg.')
            and hasattr(meta, '_TYPE_SUPPORT') and hasattr(meta, '__import_type_support__')):
        raise InputError(f'message type {pkg}/msg/{name} is not available in this ROS installation')
    return cls


def _has_header(cls: Any) -> bool:
    fields = list(getattr(cls, '_fields_and_field_types', {}).items())
    return bool(fields) and fields[0] == ('header', 'std_msgs/Header')


def bag_channels(path: str | Path) -> dict[str, ChannelInfo]:
    """Topic -> its (first) channel, from the storage files of a bag (directory, .mcap or .db3).

    One-line BagReadError for what is missing or not a bag; a file that breaks off
    lists the channels before the break (BagReadError saying where if there are none)."""
    channels: dict[str, ChannelInfo] = {}

    def record(channel: ChannelInfo) -> bool:
        channels.setdefault(channel.topic, channel)
        return False

    broken: BagTruncatedError | None = None
    for f in check_bag(Path(path)):
        try:
            for _ in iter_file(f, record):
                pass
        except BagTruncatedError as exc:
            broken = broken or exc  # the channels before the break are what the bag has
    if broken is not None and not channels:
        raise broken
    return channels


def bag_topics(path: str | Path) -> dict[str, str]:
    """Topic -> message type of a bag (see :func:`bag_channels`)."""
    return {topic: ch.msgtype for topic, ch in bag_channels(path).items()}


def raw_messages(path: str | Path, topics: Iterable[str] | dict[str, ChannelInfo]) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time ns, serialized CDR) in log-time order; a dict of channels keeps only those channels.

    A file that breaks off yields the messages before the break, then raises BagReadError."""
    chosen = topics if isinstance(topics, dict) else None
    wanted = set(topics)

    def accept(channel: ChannelInfo) -> bool:
        return channel.topic in wanted and (chosen is None or chosen[channel.topic] == channel)

    streams = [iter_file(f, accept) for f in check_bag(Path(path))]
    merged = streams[0] if len(streams) == 1 else heapq.merge(*streams, key=lambda m: m.log_time_ns)
    for message in merged:
        yield message.channel.topic, int(message.log_time_ns), bytes(message.data)


def restamp(raw: bytes, new_stamp_ns: int) -> bytes:
    """The CDR message with its leading header stamp replaced."""
    if len(raw) < 12:
        return raw
    order = '>' if raw[1] in (0, 2) else '<'  # encapsulation CDR_BE / PL_CDR_BE are even
    sec, nsec = divmod(int(new_stamp_ns), 1_000_000_000)
    return raw[:4] + struct.pack(order + 'iI', sec, nsec) + raw[12:]


def header_stamp(raw: bytes) -> int:
    """Integer ns of the leading header stamp of a CDR message (InputError if too short)."""
    if len(raw) < 12:
        raise InputError(f'a {len(raw)}-byte message has no header stamp')
    order = '>' if raw[1] in (0, 2) else '<'
    sec, nsec = struct.unpack_from(order + 'iI', raw, 4)
    return sec * 1_000_000_000 + nsec


DECOMPRESSED_CACHE_BYTES = 1 << 30
COMPRESSED = 'sensor_msgs/msg/CompressedImage'


def decompressed(raw: bytes) -> bytes:
    """The CDR of a CompressedImage -> the CDR of the same picture as a raw Image (mono8/bgr8)."""
    from ..bag.writer import TYPESTORE

    try:
        msg = TYPESTORE.deserialize_cdr(raw, COMPRESSED)
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types for damaged CDR
        raise ImageDecodeError(f'a CompressedImage does not deserialize ({one_line(exc)})') from None
    img = decode_compressed_pixels(np.frombuffer(bytes(msg.data), np.uint8), msg.format)  # ImageDecodeError
    if img.dtype != np.uint8:
        img = (img >> 8).astype(np.uint8) if img.dtype == np.uint16 else img.astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    channels = 1 if img.ndim == 2 else img.shape[2]
    out = TYPESTORE.types['sensor_msgs/msg/Image'](
        header=msg.header, height=img.shape[0], width=img.shape[1], encoding='mono8' if channels == 1 else 'bgr8',
        is_bigendian=0, step=img.shape[1] * channels, data=np.ascontiguousarray(img).reshape(-1))
    return bytes(TYPESTORE.serialize_cdr(out, 'sensor_msgs/msg/Image'))


class BagPlayer:
    """Publishes one bag on ``node`` in real time (module docstring)."""

    def __init__(self, node: Node, bag: str | Path, *, rate: float = 1.0, loop: bool = False,
                 keep_stamps: bool = False, topics: Iterable[str] | None = None, depth: int = 10,
                 decompress: bool = False) -> None:
        if not rate > 0:
            raise ParameterError(f'--rate must be > 0, got {rate}')
        self.node, self.bag, self.rate, self.loop, self.keep_stamps = node, Path(bag), float(rate), loop, keep_stamps
        available = bag_channels(self.bag)
        if topics is not None and (missing := sorted(set(topics) - set(available))):
            has = ', '.join(sorted(available)) or 'no topics'
            raise InputError(f'{bag}: no topic(s) {", ".join(missing)} (has {has})')
        chosen = available if topics is None else {t: available[t] for t in topics}
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.publishers: dict[str, Any] = {}  # bag topic -> its publisher
        self.output_topics: dict[str, str] = {}  # bag topic -> the topic it is published on
        self.output_types: dict[str, str] = {}  # bag topic -> the type published
        self._channels: dict[str, ChannelInfo] = {}
        self._stamped: set[str] = set()
        self._decompress: dict[str, str] = {}  # bag topic -> raw topic
        self._cache: dict[tuple[str, int], bytes] = {}
        self._cached_bytes = 0
        self._warned_undecodable: set[str] = set()
        self.stats = PlayStats()
        for topic, channel in sorted(chosen.items()):
            try:
                self._add_publisher(topic, channel, qos, decompress)
            except InputError as exc:
                node.get_logger().warning(f'{self.bag}: {topic}: {exc}: not played')
                self.stats.skipped_topics.append(topic)
        if not self.publishers:
            raise InputError(f'{bag}: nothing to play' + (f' (skipped {", ".join(self.stats.skipped_topics)})'
                                                        if self.stats.skipped_topics else ' (the bag has no topics)'))
        if self._decompress:  # decode before playing: no image is late for its decoding
            try:
                for topic, log_ns, raw in raw_messages(self.bag, {t: self._channels[t] for t in self._decompress}):
                    if self._cached_bytes >= DECOMPRESSED_CACHE_BYTES:
                        break
                    try:
                        self._raw_image(topic, log_ns, raw)
                    except ImageDecodeError:
                        pass  # named when it is due
            except BagReadError:
                pass  # a bag that breaks off: played up to the break, where play() raises this again

    def _add_publisher(self, topic: str, channel: ChannelInfo, qos: QoSProfile, decompress: bool) -> None:
        if channel.message_encoding != 'cdr':
            raise InputError(f'message encoding {shown_type(channel.message_encoding)} is not CDR')
        cls = message_class(channel.msgtype)
        out_topic, out_type = topic, channel.msgtype
        if decompress and channel.msgtype == COMPRESSED and topic.endswith('/compressed'):
            out_topic, out_type = topic[:-len('/compressed')], 'sensor_msgs/msg/Image'
            cls = message_class(out_type)
        try:
            self.publishers[topic] = self.node.create_publisher(cls, out_topic, qos)
        except NameValidationException as exc:
            raise InputError(f'not a valid ROS topic name ({one_line(exc)})') from None
        if out_topic != topic:
            self._decompress[topic] = out_topic
        self.output_topics[topic], self.output_types[topic] = out_topic, out_type
        self._channels[topic] = channel
        if _has_header(cls):
            self._stamped.add(topic)

    def image_topics(self) -> list[str]:
        """The bag topics published as Image or CompressedImage."""
        return [t for t in self.publishers if self.output_types[t] in IMAGE_TYPES]

    def describe(self) -> str:
        """One line: what is published, on which topic and as what."""
        parts = []
        for topic in sorted(self.publishers, key=lambda t: self.output_topics[t]):
            kind = self.output_types[topic].rsplit('/', 1)[-1]
            source = f', decoded from {topic}' if topic in self._decompress else ''
            parts.append(f'{self.output_topics[topic]} ({kind}{source})')
        return f'{len(parts)} topic(s): ' + ', '.join(parts)

    def unmatched(self, topics: Iterable[str] | None = None) -> list[str]:
        """The published topics (of the bag topics ``topics``, default all) that no subscriber matched yet."""
        chosen = [t for t in (self.publishers if topics is None else topics) if t in self.publishers]
        return [self.output_topics[t] for t in chosen if self.publishers[t].get_subscription_count() == 0]

    def subscribed_elsewhere(self, topics: Iterable[str]) -> dict[str, str]:
        """Published image topic -> the other transport's topic (raw <-> ``/compressed``) that has a
        subscriber in the ROS graph: a node that takes the other kind of image."""
        out = {}
        for published in topics:
            other = published[:-len('/compressed')] if published.endswith('/compressed') else published + '/compressed'
            if self.node.count_subscribers(other) > 0:
                out[published] = other
        return out

    def wait_for_subscribers(self, timeout_s: float, topics: Iterable[str] | None = None,
                             settle_s: float = 0.5) -> bool:
        """Wait until every publisher of ``topics`` (bag topics, default: all) has a subscriber, at most
        ``timeout_s``, then ``settle_s`` more: discovery reports a match before the data channel (e.g.
        Fast DDS' TCP connection) can carry best-effort samples, which would otherwise be lost. Matching a
        node that is already up takes 1.5-2.5 s here with Fast DDS (LARGE_DATA), so allow several seconds."""
        chosen = list(self.publishers if topics is None else topics)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.unmatched(chosen):
            time.sleep(0.02)
        matched = not self.unmatched(chosen)
        if matched and settle_s > 0:
            time.sleep(settle_s)
        return matched

    def play(self, stop: threading.Event | None = None) -> PlayStats:
        """Publish the bag (once, or until ``stop`` when looping); returns the counts.

        A bag that breaks off is played up to the break, then BagReadError (one line) is raised."""
        stop = stop or threading.Event()
        gap_s = 0.0
        while not stop.is_set():
            t0, last = None, None
            start_mono = time.monotonic() + gap_s
            start_ns = self.node.get_clock().now().nanoseconds + int(gap_s * 1e9)
            for topic, log_ns, raw in raw_messages(self.bag, self._channels):
                t0 = log_ns if t0 is None else t0
                offset_s = (log_ns - t0) / 1e9 / self.rate
                wait = start_mono + offset_s - time.monotonic()
                if wait > 0 and stop.wait(wait):
                    break
                self.stats.max_late_ms = max(self.stats.max_late_ms, -1e3 * wait)
                if topic in self._decompress:
                    try:
                        raw = self._raw_image(topic, log_ns, raw)
                    except ImageDecodeError as exc:
                        self._undecodable(topic, log_ns, exc)
                        continue
                if topic in self._stamped and not self.keep_stamps and len(raw) >= 12:
                    raw = restamp(raw, start_ns + int((header_stamp(raw) - t0) / self.rate))
                self.publishers[topic].publish(raw)
                out = self.output_topics[topic]
                self.stats.published += 1
                self.stats.per_topic[out] = self.stats.per_topic.get(out, 0) + 1
                last = log_ns
            self.stats.loops += 1
            if not self.loop or t0 is None:
                break
            busiest = max(self.stats.per_topic.values(), default=1) // self.stats.loops  # messages per pass
            gap_s = (last - t0) / 1e9 / self.rate / max(busiest - 1, 1)  # about one frame period
        return self.stats

    def _undecodable(self, topic: str, log_ns: int, exc: ImageDecodeError) -> None:
        self.stats.undecodable += 1
        if topic not in self._warned_undecodable:  # once per topic: the count is in the stats
            self._warned_undecodable.add(topic)
            self.node.get_logger().warning(f'{self.bag}: {topic} at log time {log_ns} ns: {exc}: not published '
                                           '(further ones on this topic are counted, not logged)')

    def _raw_image(self, topic: str, log_ns: int, raw: bytes) -> bytes:
        key = (topic, log_ns)
        out = self._cache.get(key)
        if out is None:
            out = decompressed(raw)
            if self._cached_bytes + len(out) <= DECOMPRESSED_CACHE_BYTES:
                self._cache[key] = out
                self._cached_bytes += len(out)
        return out

    def destroy(self) -> None:
        for pub in self.publishers.values():
            self.node.destroy_publisher(pub)
        self.publishers.clear()

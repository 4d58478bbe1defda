"""Real-time bag player (there is no ``ros2 bag play`` here): a recorded bag -> its topics.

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
once before playing, as many as ``DECOMPRESSED_CACHE_BYTES`` hold (the rest when due).
"""
from __future__ import annotations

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
import yaml
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from .. import yaml_io
from ..bag.reader import BagReadError


@dataclass
class PlayStats:
    """What a :meth:`BagPlayer.play` call sent."""

    published: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    loops: int = 0
    max_late_ms: float = 0.0
    skipped_topics: list[str] = field(default_factory=list)


def message_class(msgtype: str) -> Any:
    """The rclpy class of ``pkg/msg/Type`` (ValueError if not installed)."""
    try:
        pkg, kind, name = msgtype.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
    except (ValueError, ImportError, AttributeError):
        raise ValueError(f'message type {msgtype!r} is not available in this ROS installation') from None


def _has_header(cls: Any) -> bool:
    fields = list(getattr(cls, '_fields_and_field_types', {}).items())
    return bool(fields) and fields[0] == ('header', 'std_msgs/Header')


def bag_topics(path: str | Path) -> dict[str, str]:
    """Topic -> message type of a rosbag2 directory (metadata.yaml) or a bare .mcap file."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f'bag not found: {path}')
    if path.is_dir() and (path / 'metadata.yaml').exists():
        try:
            info = yaml_io.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
            return {t['topic_metadata']['name']: t['topic_metadata']['type']
                    for t in info['topics_with_message_count']}
        except (KeyError, TypeError, yaml.YAMLError) as exc:
            raise BagReadError(f'{path}/metadata.yaml: not a rosbag2 metadata file ({exc})') from None
    mcap = _bare_mcap(path)
    from mcap.reader import make_reader
    with mcap.open('rb') as stream:
        summary = make_reader(stream).get_summary()
    if summary is None:
        raise BagReadError(f'{mcap}: MCAP file has no summary')
    return {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}


def _bare_mcap(path: Path) -> Path:
    if path.is_file() and path.suffix == '.mcap':
        return path
    found = sorted(path.glob('*.mcap')) if path.is_dir() else []
    if len(found) != 1:
        raise BagReadError(f'{path}: not a rosbag2 directory or .mcap file')
    return found[0]


def raw_messages(path: str | Path, topics: Iterable[str]) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time ns, serialized CDR) in log-time order."""
    path, wanted = Path(path), set(topics)
    if path.is_dir() and (path / 'metadata.yaml').exists():
        from rosbags.highlevel import AnyReader, AnyReaderError
        try:
            with AnyReader([path]) as reader:
                conns = [c for c in reader.connections if c.topic in wanted]
                for conn, stamp, raw in reader.messages(connections=conns):
                    yield conn.topic, int(stamp), bytes(raw)
        except AnyReaderError as exc:
            raise BagReadError(f'{path}: cannot read bag ({exc})') from None
        return
    from mcap.reader import make_reader
    with _bare_mcap(path).open('rb') as stream:
        for _, channel, message in make_reader(stream).iter_messages(topics=sorted(wanted), log_time_order=True):
            yield channel.topic, int(message.log_time), bytes(message.data)


def restamp(raw: bytes, new_stamp_ns: int) -> bytes:
    """The CDR message with its leading header stamp replaced."""
    if len(raw) < 12:
        return raw
    order = '>' if raw[1] in (0, 2) else '<'  # encapsulation CDR_BE / PL_CDR_BE are even
    sec, nsec = divmod(int(new_stamp_ns), 1_000_000_000)
    return raw[:4] + struct.pack(order + 'iI', sec, nsec) + raw[12:]


def header_stamp(raw: bytes) -> int:
    """Integer ns of the leading header stamp of a CDR message."""
    order = '>' if raw[1] in (0, 2) else '<'
    sec, nsec = struct.unpack_from(order + 'iI', raw, 4)
    return sec * 1_000_000_000 + nsec


DECOMPRESSED_CACHE_BYTES = 1 << 30
COMPRESSED = 'sensor_msgs/msg/CompressedImage'


def decompressed(raw: bytes) -> bytes:
    """The CDR of a CompressedImage -> the CDR of the same picture as a raw Image (mono8/bgr8)."""
    from ..bag.writer import TYPESTORE

    msg = TYPESTORE.deserialize_cdr(raw, COMPRESSED)
    img = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f'a CompressedImage ({msg.format!r}) could not be decoded')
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
            raise ValueError(f'--rate must be > 0, got {rate}')
        self.node, self.bag, self.rate, self.loop, self.keep_stamps = node, Path(bag), float(rate), loop, keep_stamps
        available = bag_topics(self.bag)
        chosen = available if topics is None else {t: available[t] for t in topics if t in available}
        if topics is not None and (missing := sorted(set(topics) - set(available))):
            raise ValueError(f'{bag}: no topic(s) {", ".join(missing)} (has {", ".join(sorted(available))})')
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.publishers: dict[str, Any] = {}
        self._stamped: set[str] = set()
        self._decompress: dict[str, str] = {}  # bag topic -> raw topic
        self._cache: dict[tuple[str, int], bytes] = {}
        self._cached_bytes = 0
        self.stats = PlayStats()
        for topic, msgtype in sorted(chosen.items()):
            try:
                cls = message_class(msgtype)
            except ValueError as exc:
                node.get_logger().warning(f'{topic}: {exc}: not played')
                self.stats.skipped_topics.append(topic)
                continue
            if decompress and msgtype == COMPRESSED and topic.endswith('/compressed'):
                base = topic[:-len('/compressed')]
                self._decompress[topic] = base
                cls = message_class('sensor_msgs/msg/Image')
                self.publishers[topic] = node.create_publisher(cls, base, qos)
            else:
                self.publishers[topic] = node.create_publisher(cls, topic, qos)
            if _has_header(cls):
                self._stamped.add(topic)
        if not self.publishers:
            raise ValueError(f'{bag}: nothing to play')
        if self._decompress:  # decode before playing: no image is late for its decoding
            for topic, log_ns, raw in raw_messages(self.bag, self._decompress):
                if self._cached_bytes >= DECOMPRESSED_CACHE_BYTES:
                    break
                self._raw_image(topic, log_ns, raw)

    def wait_for_subscribers(self, timeout_s: float, topics: Iterable[str] | None = None,
                             settle_s: float = 0.5) -> bool:
        """Wait until every publisher of ``topics`` (default: all) has a subscriber, at most ``timeout_s``,
        then ``settle_s`` more: discovery reports a match before the data channel (e.g. Fast DDS'
        LARGE_DATA TCP connection) can carry best-effort samples, which would otherwise be lost."""
        pubs = [self.publishers[t] for t in (topics or self.publishers) if t in self.publishers]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not all(p.get_subscription_count() > 0 for p in pubs):
            time.sleep(0.02)
        matched = all(p.get_subscription_count() > 0 for p in pubs)
        if matched and settle_s > 0:
            time.sleep(settle_s)
        return matched

    def play(self, stop: threading.Event | None = None) -> PlayStats:
        """Publish the bag (once, or until ``stop`` when looping); returns the counts."""
        stop = stop or threading.Event()
        gap_s = 0.0
        while not stop.is_set():
            t0, last = None, None
            start_mono = time.monotonic() + gap_s
            start_ns = self.node.get_clock().now().nanoseconds + int(gap_s * 1e9)
            for topic, log_ns, raw in raw_messages(self.bag, self.publishers):
                t0 = log_ns if t0 is None else t0
                offset_s = (log_ns - t0) / 1e9 / self.rate
                wait = start_mono + offset_s - time.monotonic()
                if wait > 0 and stop.wait(wait):
                    break
                self.stats.max_late_ms = max(self.stats.max_late_ms, -1e3 * wait)
                if topic in self._decompress:
                    raw = self._raw_image(topic, log_ns, raw)
                if topic in self._stamped and not self.keep_stamps:
                    raw = restamp(raw, start_ns + int((header_stamp(raw) - t0) / self.rate))
                self.publishers[topic].publish(raw)
                self.stats.published += 1
                self.stats.per_topic[topic] = self.stats.per_topic.get(topic, 0) + 1
                last = log_ns
            self.stats.loops += 1
            if not self.loop or t0 is None:
                break
            busiest = max(self.stats.per_topic.values()) // self.stats.loops  # messages per pass
            gap_s = (last - t0) / 1e9 / self.rate / max(busiest - 1, 1)  # about one frame period
        return self.stats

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

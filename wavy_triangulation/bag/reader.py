"""Read decoded messages of chosen topics from a recorded bag, in log-time order.

A bag is a rosbag2 directory (``metadata.yaml`` optional; MCAP or SQLite
storage, split into several files or not), a bare ``.mcap`` file or a bare
``.db3`` file. Files are recognised by their first bytes. Split files are merged
in log-time order. Messages are decoded with ``rosbags``' CDR deserialiser from
the definitions embedded in the bag, falling back to the standard ROS 2 Jazzy
types (see :mod:`.msgtypes`); message objects carry the ROS field names, so
consumers are duck-typed (e.g. ``LensModel.from_camera_info``). Type names are
normalised (``pkg/Type`` -> ``pkg/msg/Type``).

Outcomes, each a single line:

* a bag that cannot be read at all raises :class:`BagReadError` before the first
  message (unknown format, missing split file, file compression, every channel
  unreadable);
* with ``topics=None`` a channel that cannot be decoded (message encoding other
  than ``cdr``, no usable type definition, service-event channels) is skipped and
  reported once through ``on_problem`` (default: a warning on the
  ``wavy_triangulation.bag`` logger); if no channel is left the bag is rejected;
* a topic asked for by name that cannot be decoded raises :class:`BagReadError`;
  a topic asked for that the bag does not have simply yields nothing;
* a file that breaks off (a recording cut short) or is damaged yields every
  message before the break, then raises :class:`BagReadError` saying where; but in
  a bag directory without metadata.yaml (a recording whose writer never closed it:
  killed, or the power went) an MCAP file that breaks off is what rosbag2 promises
  to be readable: its messages up to the last complete chunk are yielded, the cut
  is reported through ``on_problem`` and the iteration ends normally;
* a message that does not decode raises :class:`BagReadError` naming topic and time.

An empty bag yields nothing and is not an error. All reads are bounded by the
file sizes: nothing retries or waits. :func:`check_bag` rejects a path that is
not a bag before anything is read; :func:`bag_topics` lists a bag's topics.
"""
from __future__ import annotations

import heapq
import logging
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import yaml_io
from .errors import BagReadError, BagTruncatedError, one_line
from .msgtypes import ChannelDecoder, ChannelInfo, TypeResolver, is_service_event
from .sources import RawMessage, Since, iter_file, sniff

__all__ = ['BagMessage', 'BagReadError', 'bag_topics', 'check_bag', 'read_messages']

_log = logging.getLogger('wavy_triangulation.bag')
_warned: set[str] = set()


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    log_time_ns: int
    message: Any


def read_messages(path: str | Path, *, topics: Iterable[str] | None = None,
                  on_problem: Callable[[str], None] | None = None, start_ns: int | None = None,
                  latest: Iterable[str] = ()) -> Iterator[BagMessage]:
    """Decoded messages of ``topics`` (all when None) from a bag, in log-time order (module docstring).

    ``start_ns``: messages logged before it are left out, but for the last one before it of each topic in
    ``latest`` (given first); an indexed MCAP or a SQLite file is then not read before it (a time chunk of
    a long bag)."""
    path = Path(path)
    wanted = None if topics is None else set(topics)
    report = on_problem if on_problem is not None else _log.warning
    files = check_bag(path)
    selector = _Selector(path, wanted, report)
    cut = None if start_ns is None else Since(int(start_ns), frozenset(latest))
    streams = [iter_file(f, selector.accept, cut) for f in files]
    if path.is_dir() and not (path / 'metadata.yaml').is_file():
        streams = [_up_to_the_cut(stream, report) for stream in streams]
    merged: Iterator[RawMessage] = streams[0] if len(streams) == 1 else heapq.merge(
        *streams, key=lambda m: m.log_time_ns)
    count = 0
    for raw in merged:
        decoder = selector.decoders[raw.channel]
        try:
            message = decoder.decode(raw.data)
        except BagReadError as exc:
            raise BagReadError(f'{path}: message on {raw.channel.topic} at log time {raw.log_time_ns} ns does '
                               f'not decode as {raw.channel.msgtype} ({exc})') from None
        count += 1
        yield BagMessage(raw.channel.topic, raw.channel.msgtype, raw.log_time_ns, message)
    if count == 0 and not selector.decoders and selector.skipped:
        raise BagReadError(f'{path}: no readable channel ({"; ".join(selector.skipped)})')


def check_bag(path: str | Path) -> list[Path]:
    """The storage files of the bag at ``path``; one-line errors when it is missing or not a bag.

    Only names and first bytes are looked at (cheap): call it before anything else is done."""
    path = Path(path)
    if not path.exists():
        raise BagReadError(f'bag not found: {path}')
    files = _storage_files(path)
    for f in files:
        try:
            kind = sniff(f)
        except OSError as exc:
            raise BagReadError(f'{f}: cannot be read ({one_line(exc)})') from None
        if not kind:
            what = 'file' if f == path else 'storage file'
            raise BagReadError(f'{f}: not a bag (this {what} is neither MCAP nor rosbag2 SQLite: '
                               'unrecognised first bytes)')
    return files


def bag_topics(path: str | Path) -> dict[str, str]:
    """Every topic of a bag and its message type (from the storage files' channels)."""
    path = Path(path)
    topics: dict[str, str] = {}

    def record(channel: ChannelInfo) -> bool:
        topics.setdefault(channel.topic, channel.msgtype)
        return False

    for f in check_bag(path):
        try:
            for _ in iter_file(f, record):
                pass
        except BagTruncatedError:
            pass  # the channels before the cut are what the bag has
    return topics


def _up_to_the_cut(stream: Iterator[RawMessage], report: Callable[[str], None]) -> Iterator[RawMessage]:
    """The messages of an unclosed recording's file; its cut is reported, not raised."""
    try:
        yield from stream
    except BagTruncatedError as exc:
        report(f'{exc} (an unfinished recording: the bag has no metadata.yaml)')


class _Selector:
    """Decides once per channel whether it is read, and keeps its decoder."""

    def __init__(self, bag: Path, wanted: set[str] | None, report: Callable[[str], None]) -> None:
        self.bag = bag
        self.wanted = wanted
        self.report = report
        self.resolver = TypeResolver()
        self.decoders: dict[ChannelInfo, ChannelDecoder] = {}
        self.skipped: list[str] = []
        self._seen: dict[ChannelInfo, bool] = {}

    def accept(self, channel: ChannelInfo) -> bool:
        if channel not in self._seen:
            self._seen[channel] = self._decide(channel)
        return self._seen[channel]

    def _decide(self, channel: ChannelInfo) -> bool:
        if self.wanted is not None and channel.topic not in self.wanted:
            return False
        if is_service_event(channel.topic, channel.msgtype):
            reason: ChannelDecoder | str = 'service-event channel (not decoded)'
        elif channel.message_encoding != 'cdr':
            reason = f"message encoding {channel.message_encoding!r} is not supported (only 'cdr')"
        elif not channel.msgtype:
            reason = 'the channel has no message type'
        else:
            reason = self.resolver.decoder(channel)
        if isinstance(reason, ChannelDecoder):
            self.decoders[channel] = reason
            return True
        if self.wanted is not None:
            raise BagReadError(f'{self.bag}: topic {channel.topic} [{channel.msgtype}] cannot be read: {reason}')
        line = f'{channel.topic} [{channel.msgtype}]: {reason}'
        if line not in self.skipped:
            self.skipped.append(line)
            self.report(f'{self.bag}: skipping {line}')
        return False


def _storage_files(path: Path) -> list[Path]:
    """The storage files of a bag (one or more), in their recorded order."""
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagReadError(f'{path}: neither a file nor a directory')
    meta = path / 'metadata.yaml'
    if meta.is_file():
        listed = _files_from_metadata(path, meta)
        if listed is not None:
            return listed
    found = sorted((p for p in path.iterdir() if p.is_file() and p.suffix in ('.mcap', '.db3')), key=_natural)
    kinds = {p: sniff(p) for p in found}
    mcaps = [p for p in found if kinds[p] == 'mcap']
    dbs = [p for p in found if kinds[p] == 'sqlite3']
    if mcaps and dbs:
        raise BagReadError(f'{path}: holds both MCAP and SQLite files and no readable metadata.yaml '
                           'says which belong to the bag')
    if not mcaps and not dbs:
        raise BagReadError(f'{path}: not a bag (no metadata.yaml and no .mcap or .db3 storage file)')
    return mcaps or dbs


def _files_from_metadata(path: Path, meta: Path) -> list[Path] | None:
    """Files listed by metadata.yaml, or None (with the reason logged) when it is unusable."""
    try:
        doc = yaml_io.checked_load(meta.read_text(encoding='utf-8', errors='replace'), str(meta),
                                   yaml_io.METADATA_LIMITS)  # aliases refused: str() would expand them
        info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
        if not isinstance(info, dict):
            raise BagReadError('no rosbag2_bagfile_information mapping')
        names = [str(n) for n in info.get('relative_file_paths') or []]
        compression = (str(info.get('compression_format') or ''), str(info.get('compression_mode') or ''))
    except Exception as exc:  # noqa: BLE001 - a damaged metadata.yaml is not fatal: look at the files
        line = f'{path}: ignoring unreadable metadata.yaml ({one_line(exc)})'
        if line not in _warned:  # a bag is opened several times (checked, listed, read): said once
            _warned.add(line)
            _log.warning('%s', line)
        return None
    if compression[0] and compression[1].lower() not in ('', 'none'):
        raise BagReadError(f'{path}: compressed bag ({compression[0]}, mode {compression[1]}) is not supported; '
                           'decompress it with `ros2 bag convert` first')
    files = []
    for name in names:
        for candidate in (path / name, path / Path(name).name):
            if candidate.is_file():
                files.append(candidate)
                break
        else:
            raise BagReadError(f'{path}: storage file {name} listed in metadata.yaml is missing')
    return files or None


def _natural(p: Path) -> list[object]:
    return [int(t) if t.isdigit() else t for t in re.split(r'(\d+)', p.name)]

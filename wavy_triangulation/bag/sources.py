"""Raw (undecoded) messages of one storage file, in log-time order: MCAP or rosbag2 SQLite.

A source asks ``accept(channel)`` once per channel (before the first message of
that channel) and yields only the messages of accepted channels.

MCAP: with a summary and chunk index the ``mcap`` seeking reader is used (exact
log-time order, unneeded chunks skipped). Without one (a recording that was
cut off, or an unindexed file) the file is streamed record by record: each
chunk is sorted by log time and held until the next chunk starts later, so the
order is exact for files whose chunks start in time order (as rosbag2 writes
them). A stream that ends before the footer yields everything before the cut,
then raises :class:`BagTruncatedError` (a :class:`BagReadError`) saying where the file ended.
"""
from __future__ import annotations

import heapq
import io
import sqlite3
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NamedTuple

from .errors import BagReadError, BagTruncatedError, one_line
from .msgtypes import ChannelInfo, normalise_type_name

MCAP_MAGIC = b'\x89MCAP0\r\n'
SQLITE_MAGIC = b'SQLite format 3\x00'

Accept = Callable[[ChannelInfo], bool]


class RawMessage(NamedTuple):
    log_time_ns: int
    channel: ChannelInfo
    data: bytes


class Since(NamedTuple):
    """Messages logged before ``start_ns`` are left out, except the last one before it of each topic in
    ``latest`` (the state a reader needs there: a CameraInfo sent once, the last pose): a time chunk of a
    long bag, read without reading what comes before it."""

    start_ns: int
    latest: frozenset[str] = frozenset()


def since(stream: Iterator[RawMessage], cut: Since | None) -> Iterator[RawMessage]:
    """``stream`` (log-time order) with :class:`Since` applied by reading it all (the reference the seeking
    readers match; a file without an index is read this way)."""
    if cut is None:
        yield from stream
        return
    held: dict[str, RawMessage] = {}
    try:
        for message in stream:
            if message.log_time_ns < cut.start_ns:
                if message.channel.topic in cut.latest:
                    held[message.channel.topic] = message
                continue
            if held:
                yield from sorted(held.values(), key=lambda m: m.log_time_ns)
                held = {}
            yield message
    except BagReadError:  # the file breaks off: what was read before the break is still given
        yield from sorted(held.values(), key=lambda m: m.log_time_ns)
        raise
    yield from sorted(held.values(), key=lambda m: m.log_time_ns)


def sniff(path: Path) -> str:
    """'mcap', 'sqlite3' or '' from the first bytes of ``path``."""
    with path.open('rb') as stream:
        head = stream.read(16)
    if head.startswith(MCAP_MAGIC):
        return 'mcap'
    if head.startswith(SQLITE_MAGIC):
        return 'sqlite3'
    return ''


def iter_file(path: Path, accept: Accept, cut: Since | None = None) -> Iterator[RawMessage]:
    """Raw messages of one storage file (format from its first bytes, not its name), from ``cut`` on
    (:class:`Since`; an indexed MCAP and a SQLite file skip what comes before it unread)."""
    kind = sniff(path)
    if kind == 'mcap':
        return _iter_mcap(path, accept, cut)
    if kind == 'sqlite3':
        return _iter_sqlite(path, accept, cut)
    raise BagReadError(f'{path}: neither an MCAP nor a rosbag2 SQLite file (unrecognised first bytes)')


# --- MCAP ---------------------------------------------------------------------------------------

def _channel_info(channel: object, schema: object | None) -> ChannelInfo:
    if schema is None:
        return ChannelInfo(channel.topic, '', channel.message_encoding)  # type: ignore[attr-defined]
    data = schema.data  # type: ignore[attr-defined]
    return ChannelInfo(channel.topic, normalise_type_name(schema.name),  # type: ignore[attr-defined]
                       channel.message_encoding,  # type: ignore[attr-defined]
                       schema.encoding,  # type: ignore[attr-defined]
                       data.decode('utf-8', 'replace') if isinstance(data, (bytes, bytearray)) else str(data))


def _iter_mcap(path: Path, accept: Accept, cut: Since | None) -> Iterator[RawMessage]:
    from mcap.reader import SeekingReader

    size = path.stat().st_size
    with path.open('rb') as stream:
        summary = None
        try:
            reader = SeekingReader(stream, record_size_limit=size)
            summary = reader.get_summary()
        except Exception:  # noqa: BLE001 - no usable footer/summary: fall back to streaming
            summary = None
        if summary is not None and summary.chunk_indexes:
            yield from _mcap_indexed(path, reader, summary, accept, cut)
        else:
            yield from since(_mcap_streamed(path, stream, size, accept), cut)


def _mcap_indexed(path: Path, reader: object, summary: object, accept: Accept, cut: Since | None
                  ) -> Iterator[RawMessage]:
    infos: dict[int, ChannelInfo] = {}
    for cid, channel in summary.channels.items():  # type: ignore[attr-defined]
        schema = summary.schemas.get(channel.schema_id)  # type: ignore[attr-defined]
        info = _channel_info(channel, schema)
        if accept(info):
            infos[cid] = info
    if not infos:
        return
    count = 0
    topics = sorted({i.topic for i in infos.values()})
    try:
        if cut is not None:
            held = []
            for topic in sorted(cut.latest & set(topics)):
                last = _last_before(reader, summary, topic, cut.start_ns)
                if last is not None and last[1].id in infos:
                    held.append(RawMessage(last[2].log_time, infos[last[1].id], last[2].data))
            for message in sorted(held, key=lambda m: m.log_time_ns):
                count += 1
                yield message
        for _schema, channel, message in reader.iter_messages(  # type: ignore[attr-defined]
                topics=topics, log_time_order=True, starting_at=None if cut is None else cut.start_ns):
            info = infos.get(channel.id)
            if info is not None:
                count += 1
                yield RawMessage(message.log_time, info, message.data)
    except Exception as exc:  # noqa: BLE001 - any failure of the container is a damaged file
        raise BagReadError(f'{path}: MCAP data is damaged after {count} messages ({one_line(exc)})') from None


def _last_before(reader: object, summary: object, topic: str, start_ns: int) -> tuple | None:
    """The last message of ``topic`` logged before ``start_ns`` (schema, channel, message), read from the
    chunks that can hold it, latest first (the chunk index says which channels a chunk has: the others,
    and everything before, stay unread); None: there is none."""
    ids = {cid for cid, ch in summary.channels.items() if ch.topic == topic}  # type: ignore[attr-defined]
    chunks = sorted((c for c in summary.chunk_indexes  # type: ignore[attr-defined]
                     if c.message_start_time < start_ns and ids & set(c.message_index_offsets)),
                    key=lambda c: c.message_end_time, reverse=True)
    for chunk in chunks:
        found = None
        for record in reader.iter_messages(topics=[topic], log_time_order=True,  # type: ignore[attr-defined]
                                           starting_at=chunk.message_start_time, ending_before=start_ns):
            found = record
        if found is not None:
            return found
    return None


def _mcap_streamed(path: Path, stream: io.BufferedReader, size: int, accept: Accept) -> Iterator[RawMessage]:
    from mcap.records import Channel, Chunk, Footer, Message, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    schemas: dict[int, object] = {}
    channels: dict[int, ChannelInfo | None] = {}  # None: not accepted
    held: list[tuple[int, int, RawMessage]] = []  # (log time, arrival, message) waiting for later chunks
    arrival = 0
    count = 0

    def take(records: list[object]) -> list[RawMessage]:
        out = []
        for record in records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                if record.id not in channels:
                    info = _channel_info(record, schemas.get(record.schema_id))
                    channels[record.id] = info if accept(info) else None
            elif isinstance(record, Message):
                if record.channel_id not in channels:
                    raise BagReadError(f'{path}: message refers to channel {record.channel_id}, '
                                       'which the file never defines')
                info = channels[record.channel_id]
                if info is not None:
                    out.append(RawMessage(record.log_time, info, record.data))
        return out

    stream.seek(len(MCAP_MAGIC))
    records = StreamReader(stream, skip_magic=True, emit_chunks=True, record_size_limit=size).records
    damage = ''
    while True:
        try:
            record = next(records, None)
            if record is None or isinstance(record, Footer):
                break
            if isinstance(record, Chunk):
                start, batch = record.message_start_time, take(breakup_chunk(record))
            else:
                batch = take([record])
                start = batch[0].log_time_ns if batch else None
        except BagReadError:
            raise
        except Exception as exc:  # noqa: BLE001 - the stream broke off or is damaged here
            damage = one_line(exc)
            break
        if start is not None:
            while held and held[0][0] <= start:
                count += 1
                yield heapq.heappop(held)[2]
        for message in batch:
            heapq.heappush(held, (message.log_time_ns, arrival, message))
            arrival += 1
    while held:
        count += 1
        yield heapq.heappop(held)[2]
    if damage:
        at = min(stream.tell(), size)
        raise BagTruncatedError(f'{path}: MCAP file breaks off or is damaged near byte {at} of {size} '
                           f'({damage}); the {count} messages before it were read')


# --- rosbag2 SQLite -----------------------------------------------------------------------------

def _iter_sqlite(path: Path, accept: Accept, cut: Since | None) -> Iterator[RawMessage]:
    try:
        con = sqlite3.connect(f'{path.resolve().as_uri()}?mode=ro', uri=True, timeout=1.0)
    except sqlite3.Error as exc:
        raise BagReadError(f'{path}: cannot open the SQLite file ({one_line(exc)})') from None
    con.text_factory = lambda raw: raw.decode('utf-8', 'replace')
    count = 0
    try:
        tables = {row[0] for row in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not {'topics', 'messages'} <= tables:
            raise BagReadError(f'{path}: not a rosbag2 SQLite file (no topics/messages tables)')
        definitions: dict[str, tuple[str, str]] = {}
        if 'message_definitions' in tables:
            for name, encoding, text in con.execute(
                    'SELECT topic_type, encoding, encoded_message_definition FROM message_definitions'):
                definitions[normalise_type_name(str(name))] = (str(encoding or ''), str(text or ''))
        infos: dict[int, ChannelInfo] = {}
        for tid, topic, msgtype, fmt in con.execute('SELECT id, name, type, serialization_format FROM topics'):
            name = normalise_type_name(str(msgtype))
            info = ChannelInfo(str(topic), name, str(fmt or ''), *definitions.get(name, ('', '')))
            if accept(info):
                infos[int(tid)] = info
        if not infos:
            return
        marks = ','.join('?' * len(infos))
        if cut is not None:
            held = []
            for tid in (t for t, i in infos.items() if i.topic in cut.latest):
                held += con.execute('SELECT topic_id, timestamp, data FROM messages WHERE topic_id = ? AND '
                                    'timestamp < ? ORDER BY timestamp DESC, id DESC LIMIT 1',
                                    (tid, cut.start_ns)).fetchall()
            for tid, stamp, data in sorted(held, key=lambda row: int(row[1])):
                count += 1
                yield RawMessage(int(stamp), infos[int(tid)], bytes(data))
        after = '' if cut is None else ' AND timestamp >= ?'
        rows = con.execute(f'SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}){after} '
                           'ORDER BY timestamp, id', list(infos) + ([] if cut is None else [cut.start_ns]))
        for tid, stamp, data in rows:
            count += 1
            yield RawMessage(int(stamp), infos[int(tid)], bytes(data))
    except BagReadError:
        raise
    except Exception as exc:  # noqa: BLE001 - sqlite3.Error, or a row whose values make no sense
        raise BagReadError(f'{path}: SQLite file is damaged after {count} messages ({one_line(exc)})') from None
    finally:
        con.close()

"""What a batch replays: the bags under the paths given, each bag's content key and its time chunks.

A path is a bag (a rosbag2 directory, a bare ``.mcap`` or ``.db3``), or a directory searched for bags (not
inside a bag found). Each bag gets an output name, its directory's (or file's) name, made unique with a digest
of its path where two bags share one.

The **content key** recognises a bag already replayed with these parameters: SHA-256 over the package
version, the parameter file's bytes, the node name, the chunking and, per storage file, its name, size and
its first and last ``SAMPLE_BYTES`` (a recording is appended to; MCAP's summary at its end holds every
chunk's CRC), so a re-run skips a finished bag without reading it whole.

**Chunks** (``chunk_s`` > 0 and a bag longer than ``1.5 chunk_s``): ``[t0 + k c, t0 + (k + 1) c)``, each
processed from ``overlap_s`` before its start (its tracks and landmarks are established over the overlap;
nothing of it is published) and published from its start; ``chunk_merge`` joins them.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace
from pathlib import Path

import yaml

from .. import __version__, yaml_io
from ..bag.reader import check_bag
from ..errors import InputError, WavyError
from ..frames import compressed_topic
from .errors import BatchError

SAMPLE_BYTES = 1 << 20


@dataclass(frozen=True)
class ChunkSpan:
    """Chunk ``index`` of ``count``: processed over ``[start_ns, end_ns]``, published from ``publish_ns``
    (None: the bag's start / end)."""

    index: int
    count: int
    start_ns: int | None
    publish_ns: int | None
    end_ns: int | None


@dataclass(frozen=True)
class BagJob:
    """One bag of the batch: ``path``, its output ``name``, content ``key`` and ``chunks``; ``frames`` as its
    metadata counts them (0: unknown); ``invalid``: why it cannot be replayed at all (one line; it fails
    without a task)."""

    path: Path
    name: str
    key: str
    chunks: tuple[ChunkSpan, ...]
    frames: int
    invalid: str | None = None


def is_bag(path: Path) -> bool:
    """A rosbag2 directory (with ``metadata.yaml`` or storage files) or a bare ``.mcap`` / ``.db3`` file."""
    if path.is_file():
        return path.suffix in ('.mcap', '.db3')
    return path.is_dir() and ((path / 'metadata.yaml').is_file() or any(path.glob('*.mcap')) or any(path.glob('*.db3')))


def find_bags(paths: list[str | Path]) -> list[Path]:
    """The bags at or under ``paths``, in order given (a directory's bags sorted), each once."""
    found: list[Path] = []
    for given in map(Path, paths):
        if not given.exists():
            raise BatchError(f'{given}: no such file or directory')
        if is_bag(given):
            found.append(given)
            continue
        if not given.is_dir():
            raise BatchError(f'{given}: not a bag (a rosbag2 directory, .mcap or .db3) nor a directory of bags')
        inside = sorted(_bags_under(given))
        if not inside:
            raise BatchError(f'{given}: no bag found in this directory')
        found.extend(inside)
    seen: set[Path] = set()
    return [b for b in found if not (b.resolve() in seen or seen.add(b.resolve()))]  # type: ignore[func-returns-value]


def _bags_under(folder: Path) -> list[Path]:
    out = []
    for child in sorted(folder.iterdir()):
        if child.name.startswith('.'):
            continue
        if is_bag(child):
            out.append(child)
        elif child.is_dir():
            out.extend(_bags_under(child))
    return out


def content_key(bag: Path, params: Path, *, node: str | None, chunk_s: float, overlap_s: float) -> str:
    """The bag's content key with these parameters (module docstring), hex."""
    h = hashlib.sha256()
    h.update(f'wavy_triangulation {__version__}\nnode {node}\nchunk {chunk_s!r} {overlap_s!r}\n'.encode())
    h.update(params.read_bytes())
    files = check_bag(bag)
    meta = bag / 'metadata.yaml' if bag.is_dir() else None
    for f in ([meta] if meta is not None and meta.is_file() else []) + list(files):
        size = f.stat().st_size
        h.update(f'\n{f.name} {size}\n'.encode())
        with f.open('rb') as fh:
            h.update(fh.read(SAMPLE_BYTES))
            if size > 2 * SAMPLE_BYTES:
                fh.seek(size - SAMPLE_BYTES)
                h.update(fh.read(SAMPLE_BYTES))
            elif size > SAMPLE_BYTES:
                h.update(fh.read())
    return h.hexdigest()


def bag_span(bag: Path, image_topic: str) -> tuple[int, int, int] | None:
    """(first log time ns, last log time ns, messages of ``image_topic`` or its compressed topic) from
    ``metadata.yaml``; None without one (the bag is then one chunk, of a length not known beforehand)."""
    meta = bag / 'metadata.yaml' if bag.is_dir() else None
    if meta is None or not meta.is_file():
        return None
    try:
        info = yaml_io.read_checked(meta, yaml_io.METADATA_LIMITS)['rosbag2_bagfile_information']
        start = int(info['starting_time']['nanoseconds_since_epoch'])
        duration = int(info['duration']['nanoseconds'])
        counts = {t['topic_metadata']['name']: int(t['message_count'])
                  for t in info.get('topics_with_message_count', [])}
    except (KeyError, TypeError, ValueError, OSError, InputError, yaml.YAMLError):
        return None
    return start, start + duration, counts.get(image_topic) or counts.get(compressed_topic(image_topic), 0)


def check_chunking(*, chunk_s: float, overlap_s: float) -> None:
    """BatchError for a chunking no bag can have: negative, or an overlap not shorter than the chunk."""
    if chunk_s < 0 or overlap_s < 0:
        raise BatchError(f'--chunk-s and --overlap-s must be >= 0, got {chunk_s} and {overlap_s}')
    if chunk_s and overlap_s >= chunk_s:
        raise BatchError(f'--overlap-s ({overlap_s} s) must be shorter than --chunk-s ({chunk_s} s)')


def chunk_spans(first_ns: int, last_ns: int, *, chunk_s: float, overlap_s: float) -> tuple[ChunkSpan, ...]:
    """The chunks of a bag logged over ``[first_ns, last_ns]`` (module docstring); one chunk when ``chunk_s``
    is 0 or the bag is shorter than ``1.5 chunk_s`` (the last chunk takes a remainder under half a chunk)."""
    check_chunking(chunk_s=chunk_s, overlap_s=overlap_s)
    length = last_ns - first_ns
    step = int(round(chunk_s * 1e9))
    if not step or length < 1.5 * step:
        return (ChunkSpan(0, 1, None, None, None),)
    count = max(1, math.floor(length / step + 0.5))  # a remainder under half a chunk joins the last
    bounds = [first_ns + k * step for k in range(count)] + [None]
    over = int(round(overlap_s * 1e9))
    return tuple(ChunkSpan(k, count, None if k == 0 else bounds[k] - over, None if k == 0 else bounds[k],
                           None if k + 1 == count else bounds[k + 1] - 1) for k in range(count))


def plan_jobs(bags: list[Path], params: Path, *, node: str | None, chunk_s: float, overlap_s: float,
              image_topic: str) -> list[BagJob]:
    """One job per bag, names unique (module docstring); ``image_topic``: the first camera's, counted as
    the bag's frames."""
    check_chunking(chunk_s=chunk_s, overlap_s=overlap_s)  # a bad chunking stops the batch, not a bag
    jobs = []
    for bag in bags:
        name = bag.stem if bag.is_file() else bag.name
        try:
            key = content_key(bag, params, node=node, chunk_s=chunk_s, overlap_s=overlap_s)
        except (WavyError, OSError) as exc:  # this bag fails; the others go on
            why = str(exc) if isinstance(exc, WavyError) else f'{bag}: cannot read it: {exc.strerror}'
            key = hashlib.sha256(str(bag.resolve()).encode()).hexdigest()
            jobs.append(BagJob(bag, name, key, (ChunkSpan(0, 1, None, None, None),), 0, invalid=why))
            continue
        span = bag_span(bag, image_topic)
        chunks = chunk_spans(span[0], span[1], chunk_s=chunk_s, overlap_s=overlap_s) if span else \
            (ChunkSpan(0, 1, None, None, None),)
        jobs.append(BagJob(bag, name, key, chunks, span[2] if span else 0))
    names = [j.name for j in jobs]
    return [replace(j, name=f'{j.name}-{_path_tag(j.path)}') if names.count(j.name) > 1 else j for j in jobs]


def _path_tag(bag: Path) -> str:
    """8 hex digits of the bag's resolved path: tells apart bags of one name (identical copies too)."""
    return hashlib.sha256(str(bag.resolve()).encode()).hexdigest()[:8]

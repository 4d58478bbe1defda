"""``read_messages(start_ns=, latest=)``: a time chunk of a bag, read without reading what comes before it.

Truth: bags written here (MCAP with many chunks, the same as rosbag2 SQLite, and the MCAP without its
index) whose messages are known: the result must be, message for message, the full read filtered by the
rule (messages before ``start_ns`` left out, except the last one before it of each ``latest`` topic, given
first in log-time order), and an indexed MCAP must not decompress the chunks before ``start_ns`` that hold
no such last message (counted by wrapping the ``mcap`` reader's chunk decoder).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from wavy_triangulation.bag import read_messages
from wavy_triangulation.bag.writer import BagWriter, fluid_pressure, raw_image

TYPES = get_typestore(Stores.ROS2_JAZZY)
IMAGE, INFO, PRESSURE = '/cam/image_raw', '/cam/camera_info', '/pressure'
START = 1_000_000_000
STEP = 10_000_000  # 10 ms between messages of a topic
QUIET = lambda line: None  # noqa: E731 - the unindexed bag's cut is reported; expected here


def camera_info(stamp_ns: int) -> object:
    header = TYPES.types['std_msgs/msg/Header'](
        stamp=TYPES.types['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id='cam')
    return TYPES.types['sensor_msgs/msg/CameraInfo'](
        header=header, height=8, width=8, distortion_model='plumb_bob', d=np.zeros(5), k=np.eye(3).ravel(),
        r=np.eye(3).ravel(), p=np.zeros(12), binning_x=0, binning_y=0,
        roi=TYPES.types['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0,
                                                             do_rectify=False))


def messages() -> list[tuple[str, int, object]]:
    """200 images, a CameraInfo once at the start and once at image 150, pressure every 10th image."""
    out = [(INFO, START - 1, camera_info(START - 1)), (INFO, START + 150 * STEP + 1, camera_info(START + 150 * STEP))]
    for k in range(200):
        t = START + k * STEP
        out.append((IMAGE, t, raw_image(np.full((8, 8), k % 256, np.uint8), t, 'cam')))
        if k % 10 == 5:
            out.append((PRESSURE, t + 2, fluid_pressure(101325.0 + k, t + 2, 'p')))
    return sorted(out, key=lambda m: m[1])


def mcap_bag(path: Path) -> Path:
    """The messages in an MCAP bag, one chunk per 10 images."""
    with BagWriter(path) as out:
        for topic, t, msg in messages():
            out.write(topic, t, msg)
            if topic == IMAGE and (t - START) // STEP % 10 == 9:
                out.flush()
    return path


def sqlite_bag(path: Path) -> Path:
    with Writer(path, version=8, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = {}
        for topic, t, msg in messages():
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=TYPES)
            writer.write(conns[topic], t, TYPES.serialize_cdr(msg, msg.__msgtype__))
    return path


def unindexed(bag: Path, tmp_path: Path) -> Path:
    """The MCAP bag as a recording whose writer never closed it: its storage file cut where the summary (the
    index) begins, no metadata.yaml (read by streaming, the cut accepted)."""
    from mcap.records import Footer
    from mcap.stream_reader import StreamReader
    src = next(bag.glob('*.mcap'))
    with src.open('rb') as fh:
        fh.seek(-(1 + 8 + 8 + 8 + 4 + 8), 2)  # the footer record (opcode, length, 3 fields), then the magic
        footer = next(StreamReader(fh, skip_magic=True).records)
    assert isinstance(footer, Footer) and footer.summary_start > 0
    out = tmp_path / 'unindexed'
    out.mkdir()
    (out / src.name).write_bytes(src.read_bytes()[:footer.summary_start])
    return out


def reference(bag: Path, start_ns: int, latest: set[str]) -> list[tuple[str, int]]:
    """The full read, filtered by the rule (module docstring)."""
    full = [(m.topic, m.log_time_ns) for m in read_messages(bag, on_problem=QUIET)]
    held = {}
    for topic, t in full:
        if t < start_ns and topic in latest:
            held[topic] = (topic, t)
    return sorted(held.values(), key=lambda m: m[1]) + [(topic, t) for topic, t in full if t >= start_ns]


@pytest.fixture(scope='module')
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp('since')
    mcap = mcap_bag(tmp / 'mcap')
    return {'mcap': mcap, 'sqlite': sqlite_bag(tmp / 'sqlite'), 'unindexed': unindexed(mcap, tmp)}


@pytest.mark.parametrize('kind', ['mcap', 'sqlite', 'unindexed'])
@pytest.mark.parametrize('image', [0, 73, 150, 151, 199, 250])
def test_a_chunk_from_start_ns_is_the_full_read_filtered(bags: dict[str, Path], kind: str, image: int) -> None:
    """From image k's time (0: the first; 150: the second CameraInfo's; 250: after the end) with CameraInfo and
    pressure as latest: the messages, their order and their bytes are the full read's, filtered."""
    bag = bags[kind]
    start = START + image * STEP
    latest = {INFO, PRESSURE}
    got = list(read_messages(bag, start_ns=start, latest=latest, on_problem=QUIET))
    assert [(m.topic, m.log_time_ns) for m in got] == reference(bag, start, latest)
    full = {(m.topic, m.log_time_ns): m.message for m in read_messages(bag, on_problem=QUIET)}
    for m in got:
        if m.topic == IMAGE:
            assert bytes(m.message.data) == bytes(full[(m.topic, m.log_time_ns)].data)
    infos = [m for m in got if m.topic == INFO]  # the CameraInfo in force at start_ns comes first
    assert infos[0].log_time_ns == (START - 1 if image <= 150 else START + 150 * STEP + 1)
    assert [m.log_time_ns for m in got] == sorted(m.log_time_ns for m in got)


def test_a_topic_not_kept_latest_is_left_out_before_start(bags: dict[str, Path]) -> None:
    """Without ``latest``: nothing before ``start_ns`` (the CameraInfo sent at the start is not given)."""
    start = START + 60 * STEP
    for bag in bags.values():
        got = [(m.topic, m.log_time_ns) for m in read_messages(bag, start_ns=start, on_problem=QUIET)]
        assert got == reference(bag, start, set()) and min(t for _, t in got) >= start


def test_an_indexed_mcap_leaves_the_chunks_before_start_unread(bags: dict[str, Path],
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """21 chunks; from image 180: the chunks from there on, the one holding the last pressure before it and
    the one holding the CameraInfo in force (image 150's) are decompressed, not the 15 before (a full read
    decompresses all of them)."""
    import mcap.reader as mcap_reader
    calls: list[int] = []
    real = mcap_reader.breakup_chunk

    def counted(chunk, *args, **kwargs):
        calls.append(chunk.message_start_time)
        return real(chunk, *args, **kwargs)

    monkeypatch.setattr(mcap_reader, 'breakup_chunk', counted)
    list(read_messages(bags['mcap']))
    every = len(calls)
    calls.clear()
    got = list(read_messages(bags['mcap'], start_ns=START + 180 * STEP, latest={INFO, PRESSURE}))
    assert every >= 20
    assert {m.topic for m in got} == {INFO, PRESSURE, IMAGE}
    assert min(calls) >= START + 150 * STEP and len(set(calls)) <= 4, (every, sorted(set(calls)))

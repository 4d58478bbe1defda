"""Every bag in ../shared/external/mcap_rosbag2 (rosbag2's own test bags, rosbags-rs) is read like the raw
`mcap` / sqlite3 readers see it, or rejected with a one-line reason."""
from __future__ import annotations

import sqlite3
from collections import Counter
from pathlib import Path

import pytest

from wavy_triangulation.bag import BagReadError, read_messages
from wavy_triangulation.bag.msgtypes import is_service_event

# bag (relative to mcap_rosbag2/; a directory also stands for every storage file in it) -> a piece of the
# one-line reason it is rejected with. Everything else must be read with the raw per-topic counts.
REJECTED = {
    'rosbag2/rosbag2_cpp/test/rosbag2_cpp/bags/only_services.mcap': 'service-event channel',
    'rosbag2/rosbag2_tests/resources/mcap/wrong_rmw_test': "message encoding 'wrong_format' is not supported",
    # SQLite bags from before rosbag2 stored definitions, holding test_msgs types only
    'rosbag2/rosbag2_py/test/resources/sqlite3/convert_a': 'no usable definition',
    'rosbag2/rosbag2_py/test/resources/sqlite3/convert_b': 'no usable definition',
    'rosbag2/rosbag2_transport/test/resources/sqlite3/rewriter_a': 'no usable definition',
    'rosbag2/rosbag2_transport/test/resources/sqlite3/rewriter_b': 'no usable definition',
    'rosbag2/rosbag2_transport/test/resources/sqlite3/test_bag_for_seek': 'no usable definition',
    'rosbag2/rosbag2_tests/resources/sqlite3/wrong_rmw_test': 'no usable definition',
}
# spot checks of the totals read (besides the raw-count comparison)
TOTALS = {
    'rosbag2/rosbag2_py/test/resources/mcap/talker': 20,  # rosbags 0.11.9 alone reads 0
    'rosbag2/rosbag2_py/test/resources/sqlite3/talker': 20,
    'rosbag2/rosbag2_py/test/resources/mcap/convert_a': 150,  # rosbags alone: 0
    'rosbag2/rosbag2_transport/test/resources/mcap/rewriter_a': 150,  # rosbags alone: 0
    'rosbag2/rosbag2_py/test/resources/mcap/wbag': 6074,
    'rosbag2/rosbag2_py/test/resources/sqlite3/wbag': 6074,
    'rosbag2/rosbag2_py/test/resources/mcap/reindex_test_bags/multiple_files': 1324 + 1324 + 529,
    'rosbag2/rosbag2_transport/test/resources/mcap/test_bag_for_seek': 5,
    'rosbag2/rosbag2_tests/resources/mcap/bag_with_topics_and_service_events': 2,  # 8 service events skipped
    'rosbag2/rosbag2_cpp/test/rosbag2_cpp/bags/topics_and_services.mcap': 7,
    'rosbag2/ros2bag/test/resources/empty_bag': 0,
    'rosbags-rs/test_bag_mcap': 188,
}


def _targets(root: Path) -> list[Path]:
    dirs = {p.parent for p in root.rglob('metadata.yaml')} | {p for p in root.rglob('multiple_files') if p.is_dir()}
    files = {p for p in root.rglob('*') if p.suffix in ('.mcap', '.db3')}
    return sorted(dirs | files)


def _storage_files(target: Path) -> list[Path]:
    if target.is_file():
        return [target]
    return sorted(p for p in target.iterdir() if p.suffix in ('.mcap', '.db3'))


def _raw_counts(target: Path) -> Counter[str]:
    """Per-topic counts as the raw readers see them, service-event topics left out (never decoded)."""
    from mcap.reader import make_reader

    counts: Counter[str] = Counter()
    for f in _storage_files(target):
        if f.suffix == '.mcap':
            with f.open('rb') as stream:
                for schema, channel, _ in make_reader(stream).iter_messages():
                    if not is_service_event(channel.topic, schema.name if schema else ''):
                        counts[channel.topic] += 1
        else:
            con = sqlite3.connect(f'{f.resolve().as_uri()}?mode=ro', uri=True)
            try:
                for topic, msgtype, n in con.execute('SELECT name, type, count(messages.id) FROM topics JOIN messages '
                                                     'ON messages.topic_id = topics.id GROUP BY topics.id'):
                    if not is_service_event(topic, msgtype):
                        counts[topic] += n
            finally:
                con.close()
    return counts


def _expected_rejection(rel: str) -> str | None:
    for bag, reason in REJECTED.items():
        if rel == bag or rel.startswith(bag + '/'):
            return reason
    return None


def test_every_external_bag_is_read_like_the_raw_readers_or_rejected_in_one_line(external: Path) -> None:
    root = external / 'mcap_rosbag2'
    if not root.is_dir():
        pytest.skip(f'{root} not present')
    targets = _targets(root)
    assert len(targets) >= 50  # the README's section 1: bag dirs, their storage files, bare files
    wrong = []
    for target in targets:
        rel = target.relative_to(root).as_posix()
        problems: list[str] = []
        try:
            got: Counter[str] | BagReadError = Counter(
                m.topic for m in read_messages(target, on_problem=problems.append))
        except BagReadError as exc:
            got = exc
        assert all('\n' not in p for p in problems), problems
        reason = _expected_rejection(rel)
        if reason is not None:
            if not isinstance(got, BagReadError) or reason not in str(got) or '\n' in str(got):
                wrong.append(f'{rel}: expected rejection ({reason}), got {got!r}')
            continue
        if isinstance(got, BagReadError):
            wrong.append(f'{rel}: rejected ({got})')
            continue
        raw = _raw_counts(target)
        if got != raw:
            wrong.append(f'{rel}: read {dict(got)}, raw readers see {dict(raw)}')
        if rel in TOTALS and sum(got.values()) != TOTALS[rel]:
            wrong.append(f'{rel}: read {sum(got.values())} messages, expected {TOTALS[rel]}')
    assert not wrong, '\n'.join(wrong)


def test_skipped_channels_are_reported_once_each_and_named_topics_are_strict(external: Path) -> None:
    bag = external / 'mcap_rosbag2/rosbag2/rosbag2_tests/resources/mcap/bag_with_topics_and_service_events'
    if not bag.is_dir():
        pytest.skip(f'{bag} not present')
    problems: list[str] = []
    items = list(read_messages(bag, on_problem=problems.append))
    assert {i.msgtype for i in items} == {'test_msgs/msg/Strings'}
    assert len(problems) == 2 and all('_service_event' in p and 'service-event' in p for p in problems)
    # asking for a service-event topic by name is an error, not a silent nothing
    with pytest.raises(BagReadError, match='service-event') as info:
        list(read_messages(bag, topics=['/test_service1/_service_event']))
    assert '\n' not in str(info.value)
    # asking for a topic the bag does not have yields nothing
    assert list(read_messages(bag, topics=['/not/there'])) == []


def test_legacy_type_names_and_test_msgs_types_from_the_embedded_schema(external: Path) -> None:
    base = external / 'mcap_rosbag2/rosbag2'
    seek = base / 'rosbag2_transport/test/resources/mcap/test_bag_for_seek'
    cdr = base / 'rosbag2_tests/resources/mcap/cdr_test'
    if not (seek.is_dir() and cdr.is_dir()):
        pytest.skip('rosbag2 test bags not present')
    items = list(read_messages(seek))
    assert {i.msgtype for i in items} == {'test_msgs/msg/BasicTypes'}  # schema says test_msgs/BasicTypes
    arrays = [i.message for i in read_messages(cdr, topics=['/array_topic'])]
    assert len(arrays) == 4 and len(arrays[0].string_values) == 3


def test_talker_db3_with_placeholder_definitions_falls_back_to_the_standard_types(external: Path) -> None:
    # talker.db3 stores 'uint8 level' as the whole definition of rcl_interfaces/msg/Log
    bag = external / 'mcap_rosbag2/rosbag2/rosbag2_py/test/resources/sqlite3/talker'
    if not bag.is_dir():
        pytest.skip(f'{bag} not present')
    rosout = [i.message for i in read_messages(bag, topics=['/rosout'])]
    assert len(rosout) == 10 and rosout[0].msg == "Publishing: 'Hello, world! 0'"

"""``batch.plan``: the bags a batch finds, their content keys, time spans, chunks and output names.

Truth: chunk boundaries computed here from the bag's span (integer nanoseconds), the repository's own
``bags/`` folder as listed on disk, byte-level changes made to copies of a bag in ``tmp_path``, and the
bags' spans and message counts read independently with ``rosbags``.
"""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from wavy_triangulation.bag.sources import MCAP_MAGIC
from wavy_triangulation.batch.errors import BatchError
from wavy_triangulation.batch.plan import (SAMPLE_BYTES, ChunkSpan, bag_span, chunk_spans, content_key, find_bags,
                                           plan_jobs)

REPO = Path(__file__).resolve().parents[2]
BAGS = REPO / 'bags'
PARAMS = REPO / 'config' / 'pool_rig.yaml'
ALL_BAGS = ['checkerboard', 'lab_tank', 'pool', 'pool_rig_info', 'static']  # the rosbag2 directories of bags/
IMAGE_TOPIC = '/stereo/left/image_raw'  # the first camera's topic in config/pool_rig.yaml
S = 1_000_000_000  # ns per s
T0 = 1_700_000_000 * S


def copy_bag(src: Path, dest: Path) -> Path:
    shutil.copytree(src, dest)
    return dest


def key(bag: Path, params: Path = PARAMS, *, node: str | None = None, chunk_s: float = 300.0,
        overlap_s: float = 3.0) -> str:
    return content_key(bag, params, node=node, chunk_s=chunk_s, overlap_s=overlap_s)


# ---------------------------------------------------------------- chunk_spans

ONE = (ChunkSpan(0, 1, None, None, None),)


@pytest.mark.parametrize('length_s', [0.0, 0.3, 10.0, 449.999])
def test_chunk_s_zero_is_one_chunk_whatever_the_length(length_s: float) -> None:
    """chunk_s 0: a single chunk spanning the whole bag (all bounds None), for any bag length."""
    assert chunk_spans(T0, T0 + int(length_s * S), chunk_s=0.0, overlap_s=3.0) == ONE


@pytest.mark.parametrize('length_ns', [0, 1, 100 * S, 150 * S - 1])
def test_a_bag_shorter_than_one_and_a_half_chunks_is_one_chunk(length_ns: int) -> None:
    """Below 1.5 chunk_s (here 150 s for chunk_s 100) the bag is one chunk, up to the last nanosecond."""
    assert chunk_spans(T0, T0 + length_ns, chunk_s=100.0, overlap_s=3.0) == ONE


def test_one_and_a_half_chunks_is_two_chunks() -> None:
    """At exactly 1.5 chunk_s the bag splits: chunk 1 published from t0 + chunk_s, processed 3 s before."""
    spans = chunk_spans(T0, T0 + 150 * S, chunk_s=100.0, overlap_s=3.0)
    assert spans == (ChunkSpan(0, 2, None, None, T0 + 100 * S - 1),
                     ChunkSpan(1, 2, T0 + 97 * S, T0 + 100 * S, None))


def publish_ranges(spans: tuple[ChunkSpan, ...], first: int, last: int) -> list[tuple[int, int]]:
    """[from, to] (inclusive ns) each chunk publishes, None bounds read as the bag's first / last."""
    return [(first if s.publish_ns is None else s.publish_ns, last if s.end_ns is None else s.end_ns) for s in spans]


@pytest.mark.parametrize('length_ns,chunk_s,overlap_s', [
    (300 * S, 100.0, 3.0), (1000 * S + 7, 100.0, 0.0), (349 * S, 100.0, 99.0), (451 * S, 100.0, 10.0),
    (3_600 * S + 123_456_789, 300.0, 3.0), (7 * S, 0.25, 0.1), (int(1.96 * S), 0.5, 0.2)])
def test_chunks_tile_the_bag(length_ns: int, chunk_s: float, overlap_s: float) -> None:
    """The chunks' publish ranges cover [first, last] with no gap and no overlap: chunk k publishes from
    t0 + k chunk_s to the next one's publish time - 1 ns; each later chunk is processed from overlap_s before
    its publish time (inside its predecessor), ending where it stops publishing; index and count are right."""
    first, last = T0, T0 + length_ns
    step, over = round(chunk_s * S), round(overlap_s * S)
    spans = chunk_spans(first, last, chunk_s=chunk_s, overlap_s=overlap_s)
    n = len(spans)
    assert n > 1 and [(s.index, s.count) for s in spans] == [(k, n) for k in range(n)]
    assert spans[0].start_ns is None and spans[0].publish_ns is None and spans[-1].end_ns is None
    for k in range(1, n):
        assert spans[k].publish_ns == first + k * step
        assert spans[k - 1].end_ns == spans[k].publish_ns - 1
        assert spans[k].start_ns == spans[k].publish_ns - over
        prev_publish = first if k == 1 else spans[k - 1].publish_ns
        assert spans[k].start_ns >= prev_publish  # the overlap lies inside the previous chunk
    ranges = publish_ranges(spans, first, last)
    assert ranges[0][0] == first and ranges[-1][1] == last
    assert all(b[0] == a[1] + 1 for a, b in zip(ranges, ranges[1:]))  # no gap, no overlap
    assert sum(b - a + 1 for a, b in ranges) == last - first + 1
    # the last chunk keeps a remainder between half a chunk and 1.5 chunks
    assert 0.5 * step <= last - spans[-1].publish_ns < 1.5 * step


@pytest.mark.parametrize('multiple', [1.5, 2.5, 3.5, 4.5, 2.49, 2.51])
def test_every_chunk_is_shorter_than_one_and_a_half_chunks(multiple: float) -> None:
    """The rule of the one-chunk case (a bag of 1.5 chunk_s or more is split) holds for the last chunk too:
    it is shorter than 1.5 chunk_s and at least 0.5 chunk_s, whatever the bag's length (a remainder of
    exactly half a chunk is its own chunk, as it is at 1.5 chunk_s)."""
    step = 100 * S
    last = T0 + int(round(multiple * step))
    spans = chunk_spans(T0, last, chunk_s=100.0, overlap_s=3.0)
    tail = last - (T0 if spans[-1].publish_ns is None else spans[-1].publish_ns)
    assert 0.5 * step <= tail < 1.5 * step, f'{len(spans)} chunks, the last {tail / step:.2f} chunk_s long'


@pytest.mark.parametrize('chunk_s,overlap_s', [(-1.0, 0.0), (10.0, -0.5), (10.0, 10.0), (10.0, 12.0),
                                               (-5.0, -6.0)])
def test_bad_chunking_is_a_batch_error(chunk_s: float, overlap_s: float) -> None:
    """Negative chunk or overlap, or an overlap not shorter than the chunk: BatchError (one line)."""
    with pytest.raises(BatchError) as err:
        chunk_spans(T0, T0 + 1000 * S, chunk_s=chunk_s, overlap_s=overlap_s)
    assert '\n' not in str(err.value) and ('overlap' in str(err.value) or 'chunk' in str(err.value))


def test_overlap_is_irrelevant_without_chunking() -> None:
    """chunk_s 0 with any overlap: one chunk, no error (the overlap only applies between chunks)."""
    assert chunk_spans(T0, T0 + 1000 * S, chunk_s=0.0, overlap_s=50.0) == ONE


# ---------------------------------------------------------------- find_bags

def test_find_bags_in_the_repository_bags_folder() -> None:
    """bags/ holds five rosbag2 directories (and a README and a script, not bags): all found, sorted."""
    assert find_bags([BAGS]) == [BAGS / name for name in ALL_BAGS]


def test_find_bags_keeps_the_order_given_and_each_bag_once() -> None:
    """A bag given directly comes where given; given twice (or again inside a folder given later, or spelt
    differently) it is found once, at its first place."""
    found = find_bags([BAGS / 'static', str(BAGS / 'pool'), BAGS / 'pool', BAGS, BAGS / 'lab_tank' / '..' / 'pool'])
    assert found == [BAGS / 'static', BAGS / 'pool', BAGS / 'checkerboard', BAGS / 'lab_tank', BAGS / 'pool_rig_info']


def test_find_bags_does_not_look_inside_a_bag_and_searches_subfolders(tmp_path: Path) -> None:
    """A folder is searched recursively (hidden entries and plain files skipped) but a bag found is not
    searched inside; a folder holding .mcap files (no metadata.yaml) is one bag; a bare .mcap given is a bag."""
    outer = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'tree' / 'deep' / 'er' / 'rig')
    copy_bag(BAGS / 'pool_rig_info', outer / 'nested_bag')               # inside a bag: not a bag of the batch
    copy_bag(BAGS / 'pool_rig_info', tmp_path / 'tree' / '.hidden' / 'rig')  # hidden folder: skipped
    split = tmp_path / 'tree' / 'a_split'
    split.mkdir()
    for part in ('a_0.mcap', 'a_1.mcap'):
        shutil.copyfile(BAGS / 'pool_rig_info' / 'pool_rig_info.mcap', split / part)
    (tmp_path / 'tree' / 'notes.txt').write_text('not a bag')
    bare = tmp_path / 'bare.mcap'
    shutil.copyfile(BAGS / 'pool_rig_info' / 'pool_rig_info.mcap', bare)
    assert find_bags([tmp_path / 'tree']) == [split, outer]
    assert find_bags([bare, tmp_path / 'tree']) == [bare, split, outer]


def test_find_bags_errors(tmp_path: Path) -> None:
    """A missing path, a folder holding no bag, and a file that is not a bag: each a one-line BatchError
    naming the path."""
    (tmp_path / 'empty' / 'sub').mkdir(parents=True)
    (tmp_path / 'empty' / 'sub' / 'readme.txt').write_text('x')
    cases = [tmp_path / 'missing', tmp_path / 'empty', BAGS / 'README.md']
    for path in cases:
        with pytest.raises(BatchError) as err:
            find_bags([BAGS / 'pool', path])
        assert str(path) in str(err.value) and '\n' not in str(err.value)


# ---------------------------------------------------------------- content_key

def test_content_key_of_identical_copies_is_equal(tmp_path: Path) -> None:
    """The key is of the bag's content, not its path: two byte-identical copies have the key of the original."""
    a = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'a' / 'pool_rig_info')
    b = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'b' / 'other_name')
    assert key(a) == key(b) == key(BAGS / 'pool_rig_info')
    assert len(key(a)) == 64 and int(key(a), 16) >= 0  # SHA-256, hex


def test_content_key_changes_with_the_bag_bytes(tmp_path: Path) -> None:
    """Appending one byte to the storage file, or changing one byte in place (same size), changes the key;
    so does an edit of metadata.yaml."""
    original = key(BAGS / 'pool_rig_info')
    appended = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'appended')
    with (appended / 'pool_rig_info.mcap').open('ab') as fh:
        fh.write(b'\0')
    flipped = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'flipped')
    data = bytearray((flipped / 'pool_rig_info.mcap').read_bytes())
    data[len(data) // 2] ^= 0xFF
    (flipped / 'pool_rig_info.mcap').write_bytes(bytes(data))
    meta = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'meta')
    (meta / 'metadata.yaml').write_text((meta / 'metadata.yaml').read_text() + '\n# edited\n')
    keys = {original, key(appended), key(flipped), key(meta)}
    assert len(keys) == 4


def test_content_key_changes_with_the_parameters_and_chunking(tmp_path: Path) -> None:
    """The parameter file's bytes (one trailing comment added), the node name, chunk_s and overlap_s each
    change the key; the same arguments again give the same key."""
    bag = BAGS / 'pool_rig_info'
    edited = tmp_path / 'params.yaml'
    edited.write_bytes(PARAMS.read_bytes() + b'\n# a comment\n')
    same = tmp_path / 'same.yaml'
    same.write_bytes(PARAMS.read_bytes())
    base = key(bag)
    assert key(bag) == base and key(bag, same) == base  # the bytes, not the path
    variants = [key(bag, edited), key(bag, node='other'), key(bag, chunk_s=200.0), key(bag, overlap_s=2.0),
                key(bag, chunk_s=0.0)]
    assert len({base, *variants}) == 6


def fake_mcap(path: Path, size: int) -> Path:
    """A file with MCAP's magic first bytes (all check_bag looks at) and deterministic filler."""
    filler = bytes(range(256)) * (size // 256 + 1)
    path.write_bytes(MCAP_MAGIC + filler[:size - len(MCAP_MAGIC)])
    return path


def with_byte_changed(path: Path, at: int) -> None:
    data = bytearray(path.read_bytes())
    data[at] ^= 0xFF
    path.write_bytes(bytes(data))


def test_content_key_of_a_file_between_one_and_two_samples_reads_it_all(tmp_path: Path) -> None:
    """A storage file of 1.5 SAMPLE_BYTES is hashed whole: a byte changed just after the first sample changes
    the key."""
    f = fake_mcap(tmp_path / 'mid.mcap', SAMPLE_BYTES * 3 // 2)
    before = key(f)
    with_byte_changed(f, SAMPLE_BYTES + 10)
    assert key(f) != before


def test_content_key_of_a_large_file_samples_its_two_ends(tmp_path: Path) -> None:
    """A storage file over 2 SAMPLE_BYTES: a byte changed in its last SAMPLE_BYTES changes the key (the MCAP
    summary is there); one in the middle, outside both samples, does not (documented: not read whole)."""
    f = fake_mcap(tmp_path / 'big.mcap', SAMPLE_BYTES * 3)
    before = key(f)
    with_byte_changed(f, SAMPLE_BYTES * 3 // 2)
    assert key(f) == before
    with_byte_changed(f, SAMPLE_BYTES * 3 - 5)
    assert key(f) != before


# ---------------------------------------------------------------- bag_span

def rosbags_span(bag: Path, topic: str) -> tuple[int, int, int]:
    """(first, last message log time, messages on ``topic``) read with rosbags, the last from the messages."""
    with Reader(bag) as reader:
        stamps = [t for _, t, _ in reader.messages()]
        count = sum(c.msgcount for c in reader.connections if c.topic == topic)
        assert reader.start_time == min(stamps)
        assert reader.end_time == max(stamps) + 1  # rosbags' end is exclusive
    return min(stamps), max(stamps), count


@pytest.mark.parametrize('name', ['pool', 'lab_tank'])
def test_bag_span_agrees_with_rosbags(name: str) -> None:
    """First and last log time and the first camera's frames (its compressed topic: the bags hold no raw
    images) from metadata.yaml equal what rosbags reads from the bag (30 frames in pool, 20 in lab_tank)."""
    truth = rosbags_span(BAGS / name, IMAGE_TOPIC + '/compressed')
    assert truth[2] == {'pool': 30, 'lab_tank': 20}[name]
    assert bag_span(BAGS / name, IMAGE_TOPIC) == truth


def test_bag_span_counts_a_raw_topic_and_zero_for_an_absent_one() -> None:
    """The topic given is counted when the bag has it (a camera_info topic: 30 messages in pool); a topic the
    bag has neither raw nor compressed counts 0, the times unchanged."""
    first, last, _ = rosbags_span(BAGS / 'pool', '')
    assert bag_span(BAGS / 'pool', '/stereo/right/camera_info') == (first, last, 30)
    assert bag_span(BAGS / 'pool', '/no/such/topic') == (first, last, 0)


def test_bag_span_without_usable_metadata_is_none(tmp_path: Path) -> None:
    """A bare .mcap (no metadata.yaml) and a bag whose metadata.yaml lacks its times: None (one chunk)."""
    bare = tmp_path / 'bare.mcap'
    shutil.copyfile(BAGS / 'pool_rig_info' / 'pool_rig_info.mcap', bare)
    empty = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'empty')
    (empty / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    no_info = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'no_info')
    (no_info / 'metadata.yaml').write_text('- a list\n')
    assert [bag_span(b, IMAGE_TOPIC) for b in (bare, empty, no_info)] == [None, None, None]


def test_bag_span_of_metadata_that_is_not_yaml_is_none(tmp_path: Path) -> None:
    """A metadata.yaml that is not YAML (a recording cut while it was written): None, like any unusable
    metadata (the bag is then one chunk; content_key and the reader already fall back to its storage
    files), not a yaml exception out of the batch's planning."""
    garbage = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'garbage')
    (garbage / 'metadata.yaml').write_text(': [ not yaml')
    assert len(key(garbage)) == 64  # the rest of the planning copes with it
    assert bag_span(garbage, IMAGE_TOPIC) is None


# ---------------------------------------------------------------- plan_jobs

def plan(bags: list[Path], chunk_s: float = 0.0, overlap_s: float = 0.0):
    return plan_jobs(bags, PARAMS, node=None, chunk_s=chunk_s, overlap_s=overlap_s, image_topic=IMAGE_TOPIC)


def test_plan_jobs_of_the_repository_bags() -> None:
    """Each bag's job: its folder's name, its content key, its chunks from the rosbags span and its frames
    counted from metadata (pool: 0.98 s, 30 frames; with chunk_s 0.5 two chunks split 0.5 s in)."""
    first, last, frames = rosbags_span(BAGS / 'pool', IMAGE_TOPIC + '/compressed')
    (job,) = plan([BAGS / 'pool'], chunk_s=0.5, overlap_s=0.2)
    assert (job.path, job.name, job.frames) == (BAGS / 'pool', 'pool', frames)
    assert job.key == key(BAGS / 'pool', chunk_s=0.5, overlap_s=0.2)
    assert job.chunks == (ChunkSpan(0, 2, None, None, first + S // 2 - 1),
                          ChunkSpan(1, 2, first + S // 2 - S // 5, first + S // 2, None))
    assert last - first == 980_000_000
    names = [j.name for j in plan(find_bags([BAGS]))]
    assert names == ALL_BAGS


def test_plan_jobs_of_a_bare_file_is_one_chunk_named_by_its_stem(tmp_path: Path) -> None:
    """A bare .mcap: named by its stem, one chunk (no metadata to split by), frames unknown (0)."""
    bare = tmp_path / 'recording.mcap'
    shutil.copyfile(BAGS / 'pool_rig_info' / 'pool_rig_info.mcap', bare)
    (job,) = plan([bare], chunk_s=0.5, overlap_s=0.1)
    assert (job.name, job.chunks, job.frames) == ('recording', ONE, 0)


def test_plan_jobs_names_differing_bags_of_one_name_uniquely(tmp_path: Path) -> None:
    """Two different bags both named pool_rig_info (one has a byte appended): each named
    pool_rig_info-<first 8 hex of the SHA-256 of its resolved path>; a bag of a name of its own keeps it."""
    a = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'a' / 'pool_rig_info')
    b = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'b' / 'pool_rig_info')
    with (b / 'pool_rig_info.mcap').open('ab') as fh:
        fh.write(b'\0')
    jobs = plan([a, b, BAGS / 'pool'])
    tags = [hashlib.sha256(str(p.resolve()).encode()).hexdigest()[:8] for p in (a, b)]
    assert [j.name for j in jobs] == [f'pool_rig_info-{tags[0]}', f'pool_rig_info-{tags[1]}', 'pool']
    assert jobs[0].key != jobs[1].key


def test_plan_jobs_names_identical_copies_of_one_name_uniquely(tmp_path: Path) -> None:
    """Two byte-identical copies of a bag in different folders, both named pool_rig_info, are two bags of
    the batch (find_bags keeps both): their output names must differ, or both write OUT/<name>/ (and the
    runner keys its outcomes by name). Their content keys are equal, so a suffix of the key cannot tell
    them apart."""
    a = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'a' / 'pool_rig_info')
    b = copy_bag(BAGS / 'pool_rig_info', tmp_path / 'b' / 'pool_rig_info')
    bags = find_bags([a, b])
    assert bags == [a, b]
    names = [j.name for j in plan(bags)]
    assert len(set(names)) == 2, f'both bags are named {names[0]!r}'


def test_plan_jobs_with_a_bad_chunking_stops_before_any_bag() -> None:
    """A chunking that is wrong for every bag is the batch's error (BatchError), even with no bag to plan."""
    with pytest.raises(BatchError):
        plan([], chunk_s=1.0, overlap_s=2.0)
    with pytest.raises(BatchError):
        plan([BAGS / 'pool_rig_info'], chunk_s=-1.0)


def test_plan_jobs_marks_an_unreadable_bag_invalid_and_plans_the_others(tmp_path: Path) -> None:
    """A folder whose only .mcap is not MCAP (unrecognised first bytes): its job is invalid with a one-line
    reason naming the bag, one chunk, 0 frames; the bag after it is planned as usual."""
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'x.mcap').write_bytes(b'not an mcap file at all')
    jobs = plan([broken, BAGS / 'pool'])
    assert [j.name for j in jobs] == ['broken', 'pool']
    bad, good = jobs
    assert bad.invalid is not None and str(broken) in bad.invalid and '\n' not in bad.invalid
    assert (bad.chunks, bad.frames) == (ONE, 0)
    assert good.invalid is None and good.frames == 30 and good.key == key(BAGS / 'pool', chunk_s=0.0, overlap_s=0.0)

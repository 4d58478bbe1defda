"""The bag reader on damaged input: cut-off files, lost metadata.yaml, split files, bad bytes.

Each case ends in messages and/or one `BagReadError` line, never another exception or a hang.
"""
from __future__ import annotations

import random
import shutil
from pathlib import Path

import pytest

from wavy_triangulation.bag import BagReadError, read_messages
from wavy_triangulation.frames.image_decode import ImageDecodeError, decode_image

MCAP_BAGS = 'mcap_rosbag2/rosbag2/rosbag2_py/test/resources/mcap'


def _outcome(path: Path) -> tuple[list[tuple[str, int]], BagReadError | None]:
    items: list[tuple[str, int]] = []
    try:
        for item in read_messages(path, on_problem=lambda line: None):
            items.append((item.topic, item.log_time_ns))
    except BagReadError as exc:
        assert '\n' not in str(exc) and len(str(exc)) < 600, str(exc)
        return items, exc
    return items, None


def test_a_truncated_mcap_yields_the_messages_before_the_cut_then_one_line(repo: Path, tmp_path: Path) -> None:
    src = repo / 'bags' / 'pool' / 'pool.mcap'
    full, error = _outcome(src)
    assert error is None and len(full) == 180
    data = src.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * 0.6)])
    items, error = _outcome(cut)
    assert error is not None and 'breaks off' in str(error) and 'cut.mcap' in str(error)
    assert 0 < len(items) < len(full)
    assert items == full[:len(items)]  # the same messages, in the same (log-time) order, up to the cut
    # a cut-off bag directory (metadata.yaml still naming the file) behaves the same
    bag = tmp_path / 'pool'
    bag.mkdir()
    shutil.copy(repo / 'bags' / 'pool' / 'metadata.yaml', bag)
    (bag / 'pool.mcap').write_bytes(data[:int(len(data) * 0.6)])
    assert _outcome(bag)[0] == items


@pytest.mark.parametrize('size', [0, 5, 8, 30])
def test_a_file_cut_inside_its_header_is_rejected(tmp_path: Path, repo: Path, size: int) -> None:
    cut = tmp_path / 'tiny.mcap'
    cut.write_bytes((repo / 'bags' / 'pool_rig_info' / 'pool_rig_info.mcap').read_bytes()[:size])
    items, error = _outcome(cut)
    assert items == [] and error is not None and 'tiny.mcap' in str(error)


def test_cuts_and_flipped_bytes_never_escape_as_other_exceptions(external: Path, tmp_path: Path) -> None:
    sources = [external / MCAP_BAGS / 'talker/talker.mcap',
               external / 'mcap_rosbag2/rosbag2/rosbag2_py/test/resources/sqlite3/talker/talker.db3']
    if not all(p.exists() for p in sources):
        pytest.skip('talker bags not present')
    rng = random.Random(7)
    for src in sources:
        data = src.read_bytes()
        for k in range(1, 10):  # cut at 10 %, 20 %, ... 90 %
            damaged = tmp_path / f'cut{k}{src.suffix}'
            damaged.write_bytes(data[:len(data) * k // 10])
            _outcome(damaged)
        for k in range(25):  # 8 random bytes overwritten, anywhere
            buf = bytearray(data)
            for _ in range(8):
                buf[rng.randrange(len(buf))] = rng.randrange(256)
            damaged = tmp_path / f'flip{k}{src.suffix}'
            damaged.write_bytes(bytes(buf))
            _outcome(damaged)


def test_a_bag_dir_without_metadata_yaml_reads_like_the_original(repo: Path, external: Path, tmp_path: Path) -> None:
    for src in (repo / 'bags' / 'pool_rig_info', external / MCAP_BAGS / 'wbag'):
        if not src.is_dir():
            continue
        copy = tmp_path / src.name
        shutil.copytree(src, copy)
        (copy / 'metadata.yaml').unlink()
        original, error = _outcome(src)
        assert error is None and original
        assert _outcome(copy) == (original, None)


def test_split_files_come_out_in_log_time_order(external: Path, tmp_path: Path) -> None:
    from mcap.reader import make_reader

    bag = external / MCAP_BAGS / 'wbag'
    if not bag.is_dir():
        pytest.skip(f'{bag} not present')
    raw = []
    for f in sorted(bag.glob('*.mcap')):
        with f.open('rb') as stream:
            raw += [m.log_time for _, _, m in make_reader(stream).iter_messages()]
    stamps = [i.log_time_ns for i in read_messages(bag)]
    assert len(stamps) == 6074 and stamps == sorted(raw)
    # without metadata.yaml and with the file names in reverse time order, the merge still orders them
    shuffled = tmp_path / 'wbag'
    shuffled.mkdir()
    for f in bag.glob('wbag_*.mcap'):
        shutil.copy(f, shuffled / f'part_{9 - int(f.stem.split("_")[1])}.mcap')
    assert [i.log_time_ns for i in read_messages(shuffled)] == stamps


def test_a_missing_split_file_and_file_compression_are_rejected(external: Path, tmp_path: Path) -> None:
    bag = external / MCAP_BAGS / 'wbag'
    if not bag.is_dir():
        pytest.skip(f'{bag} not present')
    copy = tmp_path / 'wbag'
    shutil.copytree(bag, copy)
    (copy / 'wbag_2.mcap').unlink()
    with pytest.raises(BagReadError, match='wbag_2.mcap listed in metadata.yaml is missing'):
        list(read_messages(copy))
    meta = copy / 'metadata.yaml'
    meta.write_text(meta.read_text().replace("compression_format: ''", 'compression_format: zstd')
                    .replace("compression_mode: ''", 'compression_mode: FILE'))
    with pytest.raises(BagReadError, match='compressed bag'):
        list(read_messages(copy))


def test_image_shorter_than_its_header_is_a_one_line_decode_error(external: Path) -> None:
    bag = external / 'mcap_rosbag2/rosbags-rs/test_bag_mcap'
    if not bag.is_dir():
        pytest.skip(f'{bag} not present')
    images = [i.message for i in read_messages(bag, topics=['/test/sensor_msgs/image'])]
    assert len(images) == 2 and len(images[0].data) == 30 and images[0].step == 1920
    with pytest.raises(ImageDecodeError, match='shorter than its header') as info:
        decode_image(images[0])
    assert '\n' not in str(info.value)

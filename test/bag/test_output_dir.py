"""Output bags never destroy what they did not write: checks before writing, staging, replacement."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from wavy_triangulation.bag import read_messages
from wavy_triangulation.bag.output_dir import MARKER, OutputRefused, is_our_bag, plan_output
from wavy_triangulation.bag.writer import BagWriter, fluid_pressure

TOPIC = '/rig/pressure'


def _write(path: Path, values: list[float], **kwargs: object) -> BagWriter:
    writer = BagWriter(path, **kwargs)
    with writer as bag:
        for k, v in enumerate(values):
            bag.write(TOPIC, 1000 + k, fluid_pressure(v, 1000 + k, 'rig'))
    return writer


def _values(path: Path) -> list[float]:
    return [m.message.fluid_pressure for m in read_messages(path, topics=[TOPIC])]


def test_a_new_bag_is_marked_and_named_after_its_directory(tmp_path: Path) -> None:
    out = tmp_path / 'out'
    writer = _write(out, [1.0, 2.0])
    assert writer.location == out.resolve() and is_our_bag(out)
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, 'metadata.yaml', 'out.mcap'])
    assert 'out.mcap' in (out / 'metadata.yaml').read_text() and not (tmp_path / 'out.partial').exists()
    assert _values(out) == [1.0, 2.0]


def test_a_directory_we_did_not_write_is_never_replaced(tmp_path: Path) -> None:
    user = tmp_path / 'user'
    user.mkdir()
    (user / 'thesis.txt').write_text('precious')
    for overwrite in (False, True):
        with pytest.raises(OutputRefused, match='not a bag written by wavy-triangulation'):
            BagWriter(user, overwrite=overwrite)
    # an empty directory is somebody's too, and so is a plain file
    (tmp_path / 'empty').mkdir()
    (tmp_path / 'file').write_text('x')
    for name in ('empty', 'file'):
        with pytest.raises(OutputRefused):
            BagWriter(tmp_path / name, overwrite=True)
    assert (user / 'thesis.txt').read_text() == 'precious' and (tmp_path / 'file').read_text() == 'x'


def test_an_earlier_output_is_replaced_only_with_overwrite(tmp_path: Path) -> None:
    out = tmp_path / 'out'
    _write(out, [1.0])
    with pytest.raises(OutputRefused, match='pass --overwrite'):
        BagWriter(out)
    _write(out, [5.0, 6.0], overwrite=True)
    assert _values(out) == [5.0, 6.0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out']  # nothing left beside it


def test_our_bag_holding_a_users_file_is_not_replaced(tmp_path: Path) -> None:
    out = tmp_path / 'out'
    _write(out, [1.0])
    (out / 'notes.txt').write_text('mine')
    with pytest.raises(OutputRefused, match='notes.txt'):
        BagWriter(out, overwrite=True)
    assert (out / 'notes.txt').read_text() == 'mine'


def test_a_failed_run_keeps_the_previous_output_and_leaves_a_readable_partial(tmp_path: Path) -> None:
    out = tmp_path / 'out'
    _write(out, [1.0])
    with pytest.raises(RuntimeError):
        with BagWriter(out, overwrite=True) as bag:
            bag.write(TOPIC, 5, fluid_pressure(7.0, 5, 'rig'))
            raise RuntimeError('the run failed')
    assert _values(out) == [1.0]  # the good output survived
    partial = tmp_path / 'out.partial'
    assert _values(partial) == [7.0] and is_our_bag(partial)
    # a run marked incomplete behaves the same; with nothing in the way it goes into place
    fresh = tmp_path / 'fresh'
    writer = BagWriter(fresh)
    with writer as bag:
        bag.write(TOPIC, 5, fluid_pressure(8.0, 5, 'rig'))
        bag.incomplete()
    assert writer.location == fresh.resolve() and _values(fresh) == [8.0]
    # the leftover partial is replaced only with --overwrite too
    shutil.rmtree(out)
    with pytest.raises(OutputRefused, match='unfinished earlier run'):
        BagWriter(out)
    _write(out, [3.0], overwrite=True)
    assert _values(out) == [3.0] and not partial.exists()


@pytest.mark.parametrize('case', ['is the input dir', 'inside the input dir', 'folder of a bare mcap',
                                  'parent of the input'])
def test_the_input_is_never_the_output(tmp_path: Path, case: str) -> None:
    bag = tmp_path / 'data' / 'in'
    _write(bag, [1.0])  # even a bag of ours, with --overwrite
    mcap = bag / 'in.mcap'
    inputs, output = {
        'is the input dir': ([bag], bag),
        'inside the input dir': ([bag], bag / 'out'),
        'folder of a bare mcap': ([mcap], bag),
        'parent of the input': ([bag], tmp_path / 'data'),
    }[case]
    with pytest.raises(OutputRefused, match='input'):
        plan_output(output, inputs=inputs, overwrite=True)
    assert _values(bag) == [1.0]
    plan_output(tmp_path / 'data' / 'sibling', inputs=[mcap])  # beside the input is fine


def test_the_current_and_home_directories_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    work = tmp_path / 'work'
    work.mkdir()
    (work / 'keep.txt').write_text('x')
    monkeypatch.chdir(work)
    for path in ('.', str(work), str(tmp_path)):
        with pytest.raises(OutputRefused, match='current directory'):
            plan_output(path, overwrite=True)
    monkeypatch.setenv('HOME', str(tmp_path / 'home'))
    (tmp_path / 'home').mkdir()
    with pytest.raises(OutputRefused, match='home directory'):
        plan_output('~', overwrite=True)
    with pytest.raises(OutputRefused, match='root'):
        plan_output('/', overwrite=True)
    assert (work / 'keep.txt').exists()


def test_the_staging_directory_is_never_the_input(tmp_path: Path) -> None:
    # replaying a killed run's leftover OUT.partial into OUT (with --overwrite) must not delete it
    leftover = tmp_path / 'out.partial'
    _write(tmp_path / 'out', [1.0])
    (tmp_path / 'out').rename(leftover)
    with pytest.raises(OutputRefused, match='input'):
        BagWriter(tmp_path / 'out', inputs=[leftover], overwrite=True)
    assert _values(leftover) == [1.0]


def test_a_symbolic_link_is_refused(tmp_path: Path) -> None:
    real = tmp_path / 'real'
    _write(real, [1.0])
    link = tmp_path / 'link'
    os.symlink(real, link)
    with pytest.raises(OutputRefused, match='symbolic link'):
        plan_output(link, overwrite=True)


def test_a_killed_writer_leaves_a_bag_readable_up_to_its_last_flush(tmp_path: Path) -> None:
    """What SIGKILL leaves: the staging directory, no metadata.yaml, an MCAP without footer."""
    out = tmp_path / 'out'
    writer = BagWriter(out)
    bag = writer.__enter__()
    for k in range(3):
        bag.write(TOPIC, 1000 + k, fluid_pressure(float(k), 1000 + k, 'rig'))
        bag.flush()
    bag.write(TOPIC, 2000, fluid_pressure(9.0, 2000, 'rig'))  # not flushed: may be lost
    partial = tmp_path / 'out.partial'
    data = next(partial.glob('*.mcap')).read_bytes()  # what a kill right now leaves on disk
    writer._writer.abort()  # noqa: SLF001 - close the file without footer or metadata.yaml
    dead = tmp_path / 'dead'
    dead.mkdir()
    (dead / 'dead.mcap').write_bytes(data)
    (dead / MARKER).write_text('')
    problems: list[str] = []
    assert [m.message.fluid_pressure for m in read_messages(dead, on_problem=problems.append)] == [0.0, 1.0, 2.0]
    assert len(problems) == 1 and 'unfinished recording' in problems[0]
    # cut inside the last chunk, too
    (dead / 'dead.mcap').write_bytes(data[:-45])  # into the last chunk (its message index is 31 bytes)
    assert [m.message.fluid_pressure for m in read_messages(dead, on_problem=problems.append)] == [0.0, 1.0]

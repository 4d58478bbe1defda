"""``replay-batch`` on a local Ray with 2 workers, against ``replay`` of the same bags as the truth.

One Ray instance for the module (its start takes seconds); the tests share one xdist worker. The bags are
the shipped 1-second ones (30 frames); a bag chunked at 0.4 s gives 2 chunks with a 0.2 s overlap.
"""
from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip('ray', reason="Ray is the optional 'cluster' extra: pip install -e '.[cluster]'")

from wavy_triangulation.batch.errors import BatchError  # noqa: E402
from wavy_triangulation.batch.runner import BatchOptions, run_batch  # noqa: E402
from wavy_triangulation.batch.summary import DONE, FAILED, SKIPPED, SUMMARY_FILE, load_state  # noqa: E402
from wavy_triangulation.cli import main as cli  # noqa: E402
from wavy_triangulation.report.ground_truth import error_table, true_points  # noqa: E402
from wavy_triangulation.report.output_bag import read_output_bag  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from replay_digest import digests  # noqa: E402

pytestmark = pytest.mark.xdist_group('ray')
REPO = Path(__file__).resolve().parents[2]
PARAMS = REPO / 'config' / 'pool_rig.yaml'


@pytest.fixture(scope='module', autouse=True)
def local_ray():
    os.environ.setdefault('RAY_USAGE_STATS_ENABLED', '0')
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level='ERROR')
    yield
    ray.shutdown()


@pytest.fixture(scope='module')
def replayed(tmp_path_factory) -> dict[str, Path]:
    """``replay`` of bags/pool and bags/static, the command in its own process (as a user runs it; this
    process imported numpy before the package, so its BLAS is multi-threaded): the truth each batch
    output is compared with."""
    out = tmp_path_factory.mktemp('replay')
    exe = Path(sys.executable).with_name('wavy-triangulation')
    for name in ('pool', 'static'):
        subprocess.run([str(exe), 'replay', str(REPO / 'bags' / name), '--params', str(PARAMS), '--output',
                        str(out / name), '--quiet'], check=True, capture_output=True, timeout=300)
    return {name: out / name for name in ('pool', 'static')}


def _batch(paths, output: Path, **kw) -> tuple[object, str]:
    err = io.StringIO()
    result = run_batch([str(p) for p in paths], BatchOptions(output=output, params=kw.pop('params', PARAMS), **kw),
                       stream=err)
    return result, err.getvalue()


def test_each_bag_is_written_as_replay_writes_it_and_a_rerun_skips_it(tmp_path, replayed) -> None:
    out = tmp_path / 'fleet'
    result, err = _batch([REPO / 'bags' / 'pool', REPO / 'bags' / 'static'], out, chunk_s=0.0)
    assert [o.status for o in result.outcomes] == [DONE, DONE]
    for name, truth in replayed.items():
        assert digests(out / name / 'bag') == digests(truth)  # the same bytes on every estimate topic
        state = load_state(out / name)
        assert state is not None and state.frames == 30 and state.status == DONE
        assert (out / name / 'report.md').read_text().startswith(f'# {name}')
    assert '100 %' in err or '30/' in err  # the one progress bar over both bags
    table = (out / SUMMARY_FILE).read_text()
    assert '| pool | done | 30 |' in table and '| static | done | 30 |' in table
    assert '**2 bags** | 2 done, 0 skipped, 0 failed | 60 |' in table
    stamp = (out / 'pool' / 'bag' / 'bag.mcap').stat().st_mtime_ns
    again, err = _batch([REPO / 'bags' / 'pool', REPO / 'bags' / 'static'], out, chunk_s=0.0)
    assert [o.status for o in again.outcomes] == [SKIPPED, SKIPPED]
    assert '2 of 2 bags already done' in err
    assert (out / 'pool' / 'bag' / 'bag.mcap').stat().st_mtime_ns == stamp
    assert not (out / '.chunks').exists()  # the chunk files are removed once the bags are written


def test_other_parameters_replay_the_bag_again(tmp_path) -> None:
    out = tmp_path / 'fleet'
    _batch([REPO / 'bags' / 'pool'], out, chunk_s=0.0)
    edited = tmp_path / 'params.yaml'
    edited.write_text(PARAMS.read_text() + '\n# edited\n')
    result, _ = _batch([REPO / 'bags' / 'pool'], out, chunk_s=0.0, params=edited)
    assert [o.status for o in result.outcomes] == [DONE]


def test_a_failing_bag_is_listed_with_its_reason_and_the_others_go_on(tmp_path, capsys) -> None:
    broken = tmp_path / 'in' / 'broken'
    shutil.copytree(REPO / 'bags' / 'pool', broken)
    mcap = next(broken.glob('*.mcap'))
    mcap.write_bytes(b'not an mcap file' * 100)
    out = tmp_path / 'fleet'
    code = cli(['replay-batch', str(broken), str(REPO / 'bags' / 'static'), '--params', str(PARAMS),
                '--output', str(out), '--chunk-s', '0', '--quiet'])
    captured = capsys.readouterr()
    assert code == 2
    assert load_state(out / 'static').status == DONE
    failed = load_state(out / 'broken')
    assert failed.status == FAILED and failed.reason and '\n' not in failed.reason
    assert 'broken' in failed.reason or 'mcap' in failed.reason.lower()
    assert f'replay-batch: broken ({broken.resolve()}) failed: {failed.reason}' in captured.err
    assert '| broken | failed |' in captured.out and '| static | done | 30 |' in captured.out
    again, _ = _batch([broken, REPO / 'bags' / 'static'], out, chunk_s=0.0)  # a failed bag is tried again
    assert [o.status for o in again.outcomes] == [FAILED, SKIPPED]


def test_a_chunked_bag_continues_its_landmarks_with_honest_boxes_at_every_frame(tmp_path, replayed) -> None:
    """The pool bag (30 frames, 1 s) in 2 chunks of 0.5 s, the second replayed from 0.05 s (14 overlap frames):
    the first chunk is the unchunked replay frame for frame; after the boundary most of the landmarks published
    at the boundary are continued (their ids kept), the others have ids unused before; and at every frame after
    the boundary the boxes hold the truth of each id's first birth (a continued landmark's is the first
    chunk's: the join must carry the second chunk's estimate onto that point), as the unchunked replay's do."""
    out = tmp_path / 'fleet'
    result, _ = _batch([REPO / 'bags' / 'pool'], out, chunk_s=0.5, overlap_s=0.45)
    (outcome,) = result.outcomes
    assert outcome.status == DONE and outcome.chunks == 2 and outcome.frames == 30
    chunked, whole = read_output_bag(out / 'pool' / 'bag'), read_output_bag(replayed['pool'])
    assert np.array_equal(chunked.stamps_ns, whole.stamps_ns)
    boundary = int(np.searchsorted(chunked.stamps_ns, chunked.stamps_ns[0] + 500_000_000))
    for k in range(boundary):  # the first chunk is the unchunked replay, frame for frame
        assert np.array_equal(chunked.clouds[k], whole.clouds[k])
    before = {int(i) for c in chunked.clouds[:boundary] for i in c['id']}
    last_ids = {int(i) for i in chunked.clouds[-1]['id']}
    kept = last_ids & before
    # (here: 97 of the 165 published at the boundary continued, all still published at the end, of 287)
    assert outcome.continued and outcome.continued[0] >= 0.5 * len(chunked.clouds[boundary - 1])
    assert 0.8 * outcome.continued[0] <= len(kept) <= outcome.continued[0]
    truth = REPO / 'bags' / 'pool' / 'ground_truth.json'
    table = error_table(chunked, true_points(chunked, truth))
    plain = error_table(whole, true_points(whole, truth))
    for stamp in chunked.stamps_ns[boundary:]:
        at, ref = table.stamps_ns == stamp, plain.stamps_ns == stamp
        assert at.sum() >= 100, stamp
        assert table.inside[at].mean() >= min(0.9, plain.inside[ref].mean() - 0.05), stamp
        joined = at & np.isin(table.ids, list(before))
        assert table.inside[joined].mean() >= 0.85, stamp  # the continued ones alone


def test_bad_outputs_and_inputs_are_refused_in_one_line(tmp_path) -> None:
    with pytest.raises(BatchError, match='is a bag'):
        _batch([REPO / 'bags' / 'static'], REPO / 'bags' / 'pool', chunk_s=0.0)
    with pytest.raises(BatchError, match='no bag found'):
        (tmp_path / 'empty').mkdir()
        _batch([tmp_path / 'empty'], tmp_path / 'out')
    with pytest.raises(BatchError, match='no such file'):
        _batch([tmp_path / 'missing'], tmp_path / 'out')
    with pytest.raises(BatchError, match='overlap'):
        _batch([REPO / 'bags' / 'pool'], tmp_path / 'out', chunk_s=1.0, overlap_s=1.0)


def test_without_ray_the_command_says_what_to_install(tmp_path) -> None:
    code = ("import sys; sys.modules['ray'] = None\n"
            "from wavy_triangulation.cli import main\n"
            f"sys.exit(main(['replay-batch', {str(REPO / 'bags' / 'pool')!r}, '--params', {str(PARAMS)!r}, "
            f"'--output', {str(tmp_path / 'out')!r}]))")
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip().splitlines() == ["wavy-triangulation replay-batch: error: replay-batch needs Ray: "
                                               "pip install -e '.[cluster]' (or pip install ray==2.61.0)"]
    assert not (tmp_path / 'out').exists()

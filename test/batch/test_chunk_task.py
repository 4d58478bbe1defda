"""``batch.chunk_task.run_chunk`` with the replay loop replaced by a scripted one (no Ray, no images), its
files or its sink, and what ``chunk_merge`` makes of the files it writes.

Truth: a scripted stream of frames (stamps, measured or not, skipped or not, estimates) whose split into
the chunk's published frames and its handover is known by construction.
"""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from wavy_triangulation.bag.reader import BagReadError
from wavy_triangulation.batch import chunk_task
from wavy_triangulation.batch.chunk_merge import MergeStats, chunk_frames, merged_frames, read_handover
from wavy_triangulation.batch.chunk_task import HANDOVER_FILE, run_chunk, run_chunk_safely
from wavy_triangulation.batch.plan import ChunkSpan
from wavy_triangulation.estimation.track_accumulator import BATCH_COLUMNS, TrackBatch
from wavy_triangulation.estimation.track_estimate import EstimateStatus
from wavy_triangulation.pipeline import FrameEstimates


class _Steps:
    """An accumulator's ``pixel_steps``: per id (N, V, 3, 2), every entry the id (so a frame's rows are known)."""

    @staticmethod
    def pixel_steps(ids: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.asarray(ids, np.float64)[:, None, None, None], (len(ids), 2, 3, 2)).copy()


class _NoPipeline:
    accumulator = _Steps()

    def __init__(self, *args: object) -> None:
        pass

    def __enter__(self) -> '_NoPipeline':
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def landmarks(stamp: int, *, measured: bool = True, skipped: bool = False, n: int = 3,
              problems: list[str] | None = None) -> FrameEstimates:
    """Three landmarks (ids 0..2, their tracks at fixed pixels), each ``n`` frames old."""
    ids = np.arange(3)
    points = np.array([[0.0, 0.0, 2.0], [0.5, 0.0, 2.0], [0.0, 0.5, 2.0]])
    batch = TrackBatch(ids=ids, points=points, box_min=points - 0.1, box_max=points + 0.1,
                       covariance=np.tile(np.eye(3) * 1e-3 / n, (3, 1, 1)), n_frames=np.full(3, n),
                       status=np.full(3, int(EstimateStatus.OK)))
    pixels = np.array([[[100.0, 100.0], [80.0, 100.0]], [[300.0, 100.0], [280.0, 100.0]],
                       [[100.0, 300.0], [80.0, 300.0]]])
    return FrameEstimates(stamp, batch, track_ids=ids, track_pixels=pixels, measured=measured, skipped=skipped,
                          problems=list(problems or []))


@pytest.fixture
def scripted(monkeypatch: pytest.MonkeyPatch):
    """run_chunk over a scripted stream: ``stream(frames, error_after=None)`` sets what the replay loop
    yields for the span it is given (the frames stamped inside it), optionally a BagReadError after the
    n-th."""
    script: dict = {}

    def fake_replay(bag, settings, pipeline, *, report, span):
        for k, est in enumerate(e for e in script['frames'] if span.holds(e.stamp_ns)):
            yield SimpleNamespace(stamp_ns=est.stamp_ns), est, {}
            if script.get('error_after') == k + 1:
                raise BagReadError('cut at 3 s')

    monkeypatch.setattr(chunk_task, 'replay_estimates', fake_replay)
    monkeypatch.setattr(chunk_task, 'Pipeline', _NoPipeline)
    monkeypatch.setattr(chunk_task, 'load_settings', lambda params, node_name=None: SimpleNamespace(rig=None, pipeline=None))

    def stream(frames: list[FrameEstimates], error_after: int | None = None) -> None:
        script.update(frames=frames, error_after=error_after)
    return stream


def run(span: ChunkSpan, folder: Path):
    done: list[int] = []
    return run_chunk(Path('bag'), Path('params.yaml'), None, span, folder, done.append), done


def test_run_chunk_publishes_from_its_publish_time_and_keeps_the_handover(scripted, tmp_path: Path) -> None:
    """Chunk 1 processed from 15 ns, published from 30: frames 20, 22 (not measured), 24 (skipped) and 25 (the
    overlap) are not written nor counted; the handover is the last not skipped one of them (25), with the
    measured overlap frames 20 and 25 (ids, track pixels, the accumulator's step operators, float32); frames
    30..50 are written, the skipped one (40) counted as replayed but not written; problems counted by kind;
    progress adds up to the frames."""
    scripted([landmarks(10), landmarks(20), landmarks(22, measured=False), landmarks(24, skipped=True),
              landmarks(25), landmarks(30, problems=['frame at 1 s: frame dropped']),
              landmarks(40, skipped=True, problems=['frame at 2 s: frame dropped']), landmarks(50)])
    result, progress = run(ChunkSpan(1, 2, 15, 30, None), tmp_path / 'c1')
    assert [e.stamp_ns for e in chunk_frames(tmp_path / 'c1')] == [30, 50]
    handover = read_handover(tmp_path / 'c1')
    assert handover.frame.stamp_ns == 25
    assert [o.stamp_ns for o in handover.overlap] == [20, 25]
    for o in handover.overlap:
        assert o.ids.tolist() == [0, 1, 2] and o.pixels.tolist() == landmarks(0).track_pixels.tolist()
        assert o.steps.dtype == np.float32 and o.steps.shape == (3, 2, 3, 2)
        assert (o.steps == np.arange(3, dtype=np.float32)[:, None, None, None]).all()
    assert (result.frames, result.published_frames, result.measured, result.estimates) == (3, 2, 2, 6)
    assert sum(n for n, _ in result.problems.values()) == 2 and sum(progress) == 3
    assert result.error is None and result.failure is None


def test_run_chunk_zero_writes_no_handover(scripted, tmp_path: Path) -> None:
    """The first chunk (no publish time): every frame to its end (29 ns) written, no handover file."""
    scripted([landmarks(10), landmarks(20), landmarks(29), landmarks(30)])
    result, _ = run(ChunkSpan(0, 2, None, None, 29), tmp_path / 'c0')
    assert [e.stamp_ns for e in chunk_frames(tmp_path / 'c0')] == [10, 20, 29]
    assert not (tmp_path / 'c0' / HANDOVER_FILE).exists() and result.frames == 3


def test_run_chunk_keeps_what_came_before_the_bag_broke_off(scripted, tmp_path: Path) -> None:
    """A BagReadError after the second frame: both frames written, the chunk's error says the input ended
    early, and it is not a failure."""
    scripted([landmarks(10), landmarks(20), landmarks(30)], error_after=2)
    result, _ = run(ChunkSpan(0, 1, None, None, None), tmp_path / 'c')
    assert [e.stamp_ns for e in chunk_frames(tmp_path / 'c')] == [10, 20]
    assert result.error == 'input ended early: cut at 3 s' and result.frames == 2 and result.failure is None


def test_run_chunk_safely_turns_an_exception_into_one_line(scripted, monkeypatch: pytest.MonkeyPatch,
                                                           tmp_path: Path) -> None:
    """Any exception of the chunk (here a RuntimeError of two lines loading the settings): ChunkResult with
    the chunk's index and a one-line failure naming the exception type."""
    def broken(params, node_name=None):
        raise RuntimeError('boom\nsecond line')
    monkeypatch.setattr(chunk_task, 'load_settings', broken)
    result = run_chunk_safely(Path('bag'), Path('params.yaml'), None, ChunkSpan(2, 3, 1, 2, None), tmp_path / 'c')
    assert (result.index, result.failure, result.frames) == (2, 'RuntimeError: boom', 0)


def test_run_chunk_gives_its_published_frames_to_the_sink(scripted, monkeypatch: pytest.MonkeyPatch,
                                                          tmp_path: Path) -> None:
    """Chunk 1 of the first test (processed from 15 ns, published from 30, a skipped frame at 40) with a
    sink and no folder: the sink receives exactly the frames the same run pickles into frames.pkl (stamps,
    rows, pixels, flags), in order; the result is the same; nothing is written (no frames.pkl, no handover,
    though the overlap has one: the working directory stays empty)."""
    scripted([landmarks(10), landmarks(20), landmarks(25), landmarks(30, problems=['frame at 1 s: frame dropped']),
              landmarks(40, skipped=True, problems=['frame at 2 s: frame dropped']), landmarks(50, n=4)])
    span = ChunkSpan(1, 2, 15, 30, None)
    want, _ = run(span, tmp_path / 'c1')
    pickled = list(chunk_frames(tmp_path / 'c1'))
    assert [e.stamp_ns for e in pickled] == [30, 50]
    here = tmp_path / 'cwd'
    here.mkdir()
    monkeypatch.chdir(here)
    got: list[FrameEstimates] = []
    done: list[int] = []
    result = run_chunk(Path('bag'), Path('params.yaml'), None, span, None, done.append, sink=got.append)
    assert list(here.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ['c1', 'cwd']
    assert [e.stamp_ns for e in got] == [e.stamp_ns for e in pickled]
    for g, w in zip(got, pickled):
        for c in BATCH_COLUMNS:
            np.testing.assert_array_equal(getattr(g.batch, c.name), getattr(w.batch, c.name))
        np.testing.assert_array_equal(g.track_ids, w.track_ids)
        np.testing.assert_array_equal(g.track_pixels, w.track_pixels)
        assert (g.published, g.measured, g.skipped, g.problems) == (w.published, w.measured, w.skipped, w.problems)
    assert (result.frames, result.published_frames, result.measured, result.estimates, result.problems, result.error) \
        == (want.frames, want.published_frames, want.measured, want.estimates, want.problems, want.error)
    assert sum(done) == 3


def test_a_boundary_frame_without_measurement_is_still_the_handover(scripted, tmp_path: Path) -> None:
    """The boundary frame (29 ns, the last before chunk 1's publish time 30) brought no measurement (a view
    rejected by the frame check: ``measured`` False, the estimates as they were at 20 ns). Both chunks see
    it alike. Chunk 0 writes it as its last frame; chunk 1's handover must be that frame, so the merge finds
    the boundary matched (no unmatched boundary). One measured overlap frame (20) cannot measure the tracks'
    gap (chunk_merge.MIN_GAP_FRAMES): nothing is continued, and chunk 1's landmarks are under new ids 3, 4, 5
    (chunk 0 used 0..2)."""
    frames = [landmarks(10, n=1), landmarks(20, n=2), landmarks(29, n=2, measured=False), landmarks(40, n=3)]
    scripted(frames)
    run(ChunkSpan(0, 2, None, None, 29), tmp_path / '0')
    run(ChunkSpan(1, 2, 15, 30, None), tmp_path / '1')
    stats = MergeStats()
    out = list(merged_frames([tmp_path / '0', tmp_path / '1'], stats=stats))
    assert [e.stamp_ns for e in out] == [10, 20, 29, 40]
    assert read_handover(tmp_path / '1').frame.stamp_ns == 29
    assert (stats.unmatched_boundaries, stats.continued, stats.started) == (0, [0], [3]), \
        f'handover at {read_handover(tmp_path / "1").frame.stamp_ns} ns, chunk 0 ended at {out[2].stamp_ns} ns'
    assert [e.track_ids.tolist() for e in out] == [[0, 1, 2]] * 3 + [[3, 4, 5]]
    assert out[3].batch.ids.tolist() == [3, 4, 5]

"""The online distortion statistics in the report: the ``/diagnostics`` statuses named
``wavy_triangulation: distortion`` are read back from an output bag into a series, plotted over time
(WARN stretches shaded, the truth's per-frame sigma overlaid when the sidecar has it) and summarised;
an output without them has neither, and no error."""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from output_estimates import sample_estimates
from wavy_triangulation.bag.writer import BagWriter
from wavy_triangulation.commands import report
from wavy_triangulation.errors import InputError
from wavy_triangulation.estimation.online_distortion import DistortionStatistics
from wavy_triangulation.outputs.encoders import (DISTORTION_STATUS, DiagnosticLevel, OutputEncoder, diagnostics,
                                                 distortion_diagnostics)
from wavy_triangulation.outputs.topics import DIAGNOSTICS
from wavy_triangulation.report import plots
from wavy_triangulation.report.distortion import (DistortionStatus, distortion_series, runs, true_sigma,
                                                  warn_intervals)
from wavy_triangulation.report.output_bag import read_distortion, read_output_bag
from wavy_triangulation.report.summary import distortion_rows
from wavy_triangulation.report.truth_file import GroundTruth, load_truth

REPO = Path(__file__).resolve().parents[2]
PNG = b'\x89PNG\r\n\x1a\n'
CAMERAS = ['left', 'right']
START_NS = 1_700_000_000_000_000_000
FRAME_NS = 100_000_000  # 10 fps
# the views in a sudden change per frame: right alone in frames 3-4, both in frame 7
SUDDEN = np.array([[0, 0], [0, 0], [0, 0], [0, 1], [0, 1], [0, 0], [0, 0], [1, 1]], dtype=bool)


@dataclass
class Written:
    """What the test bag holds per frame: stamps (F,), sigma (F, V, 2), x-y correlation and lag-1 (F, V)."""

    stamps_ns: np.ndarray
    sigma: np.ndarray
    xy: np.ndarray
    lag1: np.ndarray
    residuals: np.ndarray


def _statistics(k: int) -> DistortionStatistics:
    """Frame ``k``'s statistics: a sigma growing with ``k`` (digits beyond the 4 the text keeps), a right view
    with a larger y, correlated x-y."""
    sigma = np.array([[2.0 + 0.1234567 * k, 3.14159265 + 0.05 * k], [2.5 + 0.2 * k, 4.0 + np.pi * k / 7]])
    rho = np.array([0.1, -0.2 + 0.01 * k])
    cov = np.zeros((2, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = sigma[:, 0] ** 2, sigma[:, 1] ** 2
    cov[:, 0, 1] = cov[:, 1, 0] = rho * sigma[:, 0] * sigma[:, 1]
    return DistortionStatistics(covariance=cov, lag1=np.array([0.5 + 0.01 * k, 0.45 - 0.003 * k]),
                                residuals=np.array([100.0 * k, 37.0 * k + 0.5]), sudden=SUDDEN[k])


def _write_output(path: Path, frames: int = len(SUDDEN), with_distortion: bool = True) -> Written:
    """An output bag as replay writes it: per frame the points, the pipeline's status and (``with_distortion``)
    the distortion status on /diagnostics, each stamped and logged at the frame's stamp."""
    encoder = OutputEncoder(frame_id='rig')
    stats = [_statistics(k) for k in range(frames)]
    stamps = START_NS + FRAME_NS * np.arange(frames, dtype=np.int64)
    with BagWriter(path, command='test') as out:
        for k, stamp in enumerate(int(s) for s in stamps):
            for topic, data in encoder.frame(sample_estimates(4, seed=k, stamp_ns=stamp)).items():
                out.write_serialized(topic.bag_name, stamp, topic.msgtype, data)
            out.write_serialized(DIAGNOSTICS.bag_name, stamp, DIAGNOSTICS.msgtype, diagnostics(
                stamp_ns=stamp, level=DiagnosticLevel.OK, name='wavy_triangulation: pipeline', message='ok',
                hardware_id='wavy_triangulation', values={'tracks_alive': 7, 'left.sigma_x_px': 99.0}))
            if with_distortion:
                out.write_serialized(DIAGNOSTICS.bag_name, stamp, DIAGNOSTICS.msgtype,
                                     distortion_diagnostics(stats[k], stamp_ns=stamp, cameras=CAMERAS))
    return Written(stamps, np.array([s.sigma for s in stats]), np.array([s.xy_correlation for s in stats]),
                   np.array([s.lag1 for s in stats]), np.array([s.residuals for s in stats]))


def _as_logged(values: np.ndarray) -> np.ndarray:
    """``values`` to the 4 significant digits the status's text carries."""
    return np.vectorize(lambda v: float(f'{v:.4g}'))(values)


@pytest.fixture(scope='module')
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Written]:
    bag = tmp_path_factory.mktemp('distortion') / 'out'
    return bag, _write_output(bag)


def test_the_statuses_are_read_back_as_written(written: tuple[Path, Written]) -> None:
    bag, w = written
    series = read_output_bag(bag).distortion
    assert series is not None and len(series) == len(SUDDEN) and series.names == ('left', 'right')
    np.testing.assert_array_equal(series.stamps_ns, w.stamps_ns)  # header.stamp: the frame's
    np.testing.assert_allclose(series.seconds, np.arange(len(SUDDEN)) * 0.1, atol=1e-12)
    for v, cam in enumerate(series.cameras):
        assert cam.sigma_px.shape == (len(SUDDEN), 2) and cam.lag1.shape == (len(SUDDEN),)
        np.testing.assert_array_equal(cam.sigma_px, _as_logged(w.sigma[:, v]))
        np.testing.assert_array_equal(cam.xy_correlation, _as_logged(w.xy[:, v]))
        np.testing.assert_array_equal(cam.lag1, _as_logged(w.lag1[:, v]))
        np.testing.assert_array_equal(cam.residuals, _as_logged(w.residuals[:, v]))
        np.testing.assert_allclose(cam.sigma_px, w.sigma[:, v], rtol=5e-4)  # 4 significant digits
        np.testing.assert_array_equal(cam.sudden, SUDDEN[:, v])
    # the pipeline's own status on /diagnostics (another name) is not taken for one
    assert not np.isin(99.0, series.cameras[0].sigma_px)
    np.testing.assert_array_equal(series.warn, SUDDEN.any(axis=1))
    again = read_distortion(bag)
    assert again is not None and np.array_equal(again.cameras[1].sigma_px, series.cameras[1].sigma_px)


def test_the_warn_stretches_are_the_runs_of_warn_frames(written: tuple[Path, Written]) -> None:
    series = read_output_bag(written[0]).distortion
    assert series is not None
    np.testing.assert_array_equal(runs(series.warn), [[3, 4], [7, 7]])
    np.testing.assert_allclose(warn_intervals(series), [[0.25, 0.45], [0.65, 0.75]], atol=1e-9)
    assert runs(np.zeros(4, bool)).shape == (0, 2) and runs(np.ones(3, bool)).tolist() == [[0, 2]]


def test_the_summary_has_the_first_and_last_sigma_and_the_warn_frames(written: tuple[Path, Written]) -> None:
    bag, w = written
    series = read_output_bag(bag).distortion
    assert series is not None
    rows = distortion_rows(series)
    left, right = (r.split(' | ') for r in rows[2:4])
    assert left[0] == '| left' and right[0] == '| right'
    for v, row in enumerate((left, right)):
        first, last = _as_logged(w.sigma[0, v]), _as_logged(w.sigma[-1, v])
        assert [float(x) for x in row[1:5]] == [first[0], first[1], last[0], last[1]]
        assert float(row[5]) == _as_logged(w.lag1[-1, v])
        assert int(row[6].rstrip(' |')) == int(SUDDEN[:, v].sum())
    assert rows[-1] == 'Over 8 frames (0.70 s): 3 in WARN, in 2 stretches.'


def test_report_writes_the_distortion_section_and_the_plot_function_makes_the_plot(
        written: tuple[Path, Written], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bag, _ = written
    out = tmp_path / 'report'
    for slow in ('points_with_boxes', 'uncertainty_over_time'):  # the other plots have their own tests
        monkeypatch.setattr(report.plots, slow, lambda frames, path, *a, **k: path.write_bytes(PNG))
    assert report.run(argparse.Namespace(bag=str(bag), truth=None, params=None, output=str(out))) == 0
    md = (out / 'summary.md').read_text(encoding='utf-8')
    section = md[md.index('## Distortion statistics (online)'):md.index('## Plots')]
    assert '| left | 2 | 3.142 |' in section and '3 in WARN, in 2 stretches' in section
    series = read_output_bag(bag).distortion
    assert series is not None
    png = tmp_path / 'distortion_sigma.png'
    plots.distortion_over_time(series, png, 'out')
    assert png.read_bytes()[:8] == PNG and png.stat().st_size > 20_000


@dataclass(frozen=True)
class _TruthWithSigma:
    """What the report reads of a sidecar that has the optional per-frame ``distortion_sigma_px``."""

    views: tuple[str, ...]
    start_ns: int
    fps: float
    distortion_sigma_px: np.ndarray
    frame_stamp_ns = GroundTruth.frame_stamp_ns


def test_the_true_sigma_is_overlaid_when_the_sidecar_has_it(written: tuple[Path, Written], tmp_path: Path) -> None:
    bag, w = written
    series = read_output_bag(bag).distortion
    assert series is not None
    sigma = w.sigma[:, ::-1] * 1.1  # the truth lists the views the other way round: matched by name
    sigma[2, 0, 1] = np.nan  # JSON null: no point seen that frame
    truth = _TruthWithSigma(('right', 'left'), START_NS - FRAME_NS, 10.0, sigma)  # a frame before the output's
    got = true_sigma(truth, series)  # type: ignore[arg-type]
    assert got is not None
    np.testing.assert_allclose(got.seconds, np.arange(len(sigma)) * 0.1 - 0.1, atol=1e-9)
    np.testing.assert_array_equal(got.sigma_px, sigma[:, ::-1])
    png = tmp_path / 'with_truth.png'
    plots.distortion_over_time(series, png, 'out', truth)  # type: ignore[arg-type]
    assert png.read_bytes()[:8] == PNG and png.stat().st_size > 20_000
    wrong = _TruthWithSigma(('left', 'right'), START_NS, 10.0, np.ones((3, 2)))
    assert true_sigma(wrong, series) is None  # type: ignore[arg-type]  # not frames x views x 2: not used


def test_a_sidecar_without_the_true_sigma_is_not_overlaid(written: tuple[Path, Written]) -> None:
    series = read_output_bag(written[0]).distortion
    assert series is not None
    pool_truth = load_truth(REPO / 'bags' / 'pool' / 'ground_truth.json')
    assert getattr(pool_truth, 'distortion_sigma_px', None) is None
    assert true_sigma(pool_truth, series) is None and true_sigma(None, series) is None


def test_an_output_without_distortion_statuses_has_no_section_no_plot_and_no_error(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bag = tmp_path / 'older_out'
    _write_output(bag, frames=3, with_distortion=False)
    assert read_output_bag(bag).distortion is None and read_distortion(bag) is None
    out = tmp_path / 'report'
    for slow in ('points_with_boxes', 'uncertainty_over_time'):
        monkeypatch.setattr(report.plots, slow, lambda frames, path, *a, **k: path.write_bytes(PNG))
    assert report.run(argparse.Namespace(bag=str(bag), truth=None, params=None, output=str(out))) == 0
    md = (out / 'summary.md').read_text(encoding='utf-8')
    assert 'Distortion statistics' not in md and 'distortion_sigma.png' not in md
    assert not (out / 'distortion_sigma.png').exists()


def _status(stamp_ns: int, values: dict[str, str], level: int = 0, message: str = 'online') -> DistortionStatus:
    return DistortionStatus(stamp_ns, level, message, values)


def _values(camera: str, text: str = '1.5') -> dict[str, str]:
    return {f'{camera}.{f}': text for f in ('sigma_x_px', 'sigma_y_px', 'xy_correlation', 'lag1', 'residuals')}


def test_a_malformed_status_is_one_clear_error_naming_the_bag(tmp_path: Path) -> None:
    bag = tmp_path / 'bad_out'
    with BagWriter(bag, command='test') as out:
        for topic, data in OutputEncoder(frame_id='rig').frame(sample_estimates(3, stamp_ns=START_NS)).items():
            out.write_serialized(topic.bag_name, START_NS, topic.msgtype, data)
        out.write_serialized(DIAGNOSTICS.bag_name, START_NS, DIAGNOSTICS.msgtype, diagnostics(
            stamp_ns=START_NS, level=DiagnosticLevel.OK, name=DISTORTION_STATUS, message='online',
            hardware_id='wavy_triangulation', values={**_values('left'), 'left.lag1': 'abc'}))
    with pytest.raises(InputError) as err:
        read_output_bag(bag)
    assert str(err.value) == (f'{bag}: /diagnostics: the distortion status at stamp {START_NS} ns has '
                              "left.lag1 = 'abc', not a number")
    later = {**_values('left'), **_values('right')}
    del later['right.lag1']
    with pytest.raises(InputError, match=r"at stamp 2 ns lacks the value 'right.lag1' "
                                         r"\(the first one has cameras left, right\)"):
        distortion_series([_status(1, {**_values('left'), **_values('right')}), _status(2, later)])
    with pytest.raises(InputError, match="has no '<camera>.sigma_x_px' value"):
        distortion_series([_status(1, {'tracks_alive': '3'})])


def test_statuses_are_put_in_stamp_order_and_a_warn_naming_no_camera_counts_for_all() -> None:
    statuses = [_status(20, _values('a', '2')), _status(10, _values('a', 'nan'), 1, 'something else')]
    series = distortion_series(statuses)
    assert series is not None and series.stamps_ns.tolist() == [10, 20]
    assert np.isnan(series.cameras[0].sigma_px[0]).all() and series.cameras[0].sigma_px[1].tolist() == [2.0, 2.0]
    assert series.warn.tolist() == [True, False] and series.cameras[0].sudden.tolist() == [True, False]
    assert distortion_series([]) is None

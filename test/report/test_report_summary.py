"""``report --output``: summary.md says what it is about and what each number is, and links the plots."""
from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
POOL_TRUTH = REPO / 'bags' / 'pool' / 'ground_truth.json'
PNG = b'\x89PNG\r\n\x1a\n'


def _report(run_cli: Callable, bag: Path, out: Path, *extra: str) -> str:
    done = run_cli('report', str(bag), '--output', str(out), *extra)
    assert done.returncode == 0, done.stderr
    return (out / 'summary.md').read_text(encoding='utf-8')


def _linked_plots(md: str) -> list[str]:
    return re.findall(r'\]\(([^)]+\.png)\)', md)


def test_summary_names_its_sources_explains_its_tables_and_links_the_plots(pool_out: Path, tmp_path: Path,
                                                                           run_cli: Callable) -> None:
    out = tmp_path / 'report'
    md = _report(run_cli, pool_out, out, '--truth', str(POOL_TRUTH), '--params', 'config/pool_rig.yaml')
    lines = md.splitlines()
    assert lines[0] == f'# wavy-triangulation report: {pool_out.name}'
    assert f'output bag: `{pool_out}` (30 frames' in md
    assert 'parameter file: `config/pool_rig.yaml`' in md
    assert f'ground truth: `{POOL_TRUTH}` (scenario pool, 30 frames at 30 fps)' in md
    assert 'checked against the output: stamps (30 frames)' in md
    # each table comes after a sentence saying what its numbers are
    tables = [i for i, line in enumerate(lines) if line.startswith('| ') and not lines[i - 1].startswith('|')]
    assert len(tables) == 3  # the output, against the truth, the online distortion statistics
    for i in tables:
        assert lines[i - 1] == '' and len(lines[i - 2]) > 80, lines[i - 2]
    assert 'full widths (max − min, not half widths)' in md and 'median over the tracks' in md
    assert 'medians over the row\'s estimates' in md and 'nominal 99 %' in md
    distortion = md[md.index('## Distortion statistics (online)'):md.index('## Plots')]
    assert '| left | ' in distortion and '| right | ' in distortion and 'in WARN' in distortion
    linked = _linked_plots(md)
    assert sorted(linked) == ['distortion_sigma.png', 'error_vs_frames.png', 'points_and_boxes.png',
                              'uncertainty_over_time.png']
    for name in linked:
        assert (out / name).read_bytes()[:8] == PNG and (out / name).stat().st_size > 20_000, name


def test_summary_without_truth_says_so_and_links_only_its_plots(pool_out: Path, tmp_path: Path,
                                                                 run_cli: Callable) -> None:
    out = tmp_path / 'report'
    md = _report(run_cli, pool_out, out)
    assert md.startswith('# wavy-triangulation report: ')
    assert 'ground truth: none given' in md
    # replay records what it was made from in the output's metadata
    assert 'config/pool_rig.yaml' in md and 'bags/pool' in md and 'not recorded' not in md
    assert sorted(_linked_plots(md)) == ['distortion_sigma.png', 'points_and_boxes.png', 'uncertainty_over_time.png']
    assert not (out / 'error_vs_frames.png').exists()


def test_the_reference_curve_is_one_over_root_n_eff_scaled_to_the_data() -> None:
    from wavy_triangulation.report.plots import reference_curve
    ns = np.array([3.0, 4, 8, 16, 30])
    ref, label = reference_curve(ns, 2.0 / np.sqrt(ns))
    np.testing.assert_allclose(ref, 2.0 / np.sqrt(ns), rtol=1e-12)
    assert 'sqrt{N}' in label
    # AR-like rho_1 = 0.5, then a negative lag (cut off: the initial positive sequence)
    rho = (1.0, 0.5, -0.2, 0.3)
    n_eff = ns / (1 + 2 * (1 - 1 / ns) * 0.5)
    ref, label = reference_curve(ns, 5.0 / np.sqrt(n_eff), rho)
    np.testing.assert_allclose(ref, 5.0 / np.sqrt(n_eff), rtol=1e-12)
    assert 'N_\\mathrm{eff}' in label


def test_the_3d_view_has_one_scale_on_every_axis() -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from wavy_triangulation.report.plots import _equal_scale
    fig = plt.figure()
    ax = fig.add_subplot(projection='3d')
    pts = np.array([[-0.6, -0.1, 1.4], [0.7, 0.3, 1.8]])
    _equal_scale(ax, pts)
    spans = [np.diff(lim)[0] for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    np.testing.assert_allclose(spans, spans[0])
    assert spans[0] >= 1.3  # the widest extent (x) fits
    for lim, lo, hi in zip((ax.get_xlim(), ax.get_ylim(), ax.get_zlim()), pts[0], pts[1]):
        assert lim[0] <= lo and hi <= lim[1]
    plt.close(fig)


def test_summary_names_the_input_bag_and_parameters_the_output_records(pool_out: Path, tmp_path: Path,
                                                                       run_cli: Callable) -> None:
    import shutil

    import yaml
    bag = tmp_path / 'recorded'
    shutil.copytree(pool_out, bag)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    meta['rosbag2_bagfile_information']['custom_data'] = {
        'wavy_triangulation.input_bag': 'bags/pool', 'wavy_triangulation.params': 'config/pool_rig.yaml'}
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    md = _report(run_cli, bag, tmp_path / 'report')
    assert 'input bag: `bags/pool`' in md and 'parameter file: `config/pool_rig.yaml`' in md
    md = _report(run_cli, bag, tmp_path / 'report2', '--params', 'mine.yaml')  # the command line wins
    assert 'parameter file: `mine.yaml`' in md

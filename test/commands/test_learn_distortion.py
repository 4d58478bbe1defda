"""``learn-distortion`` writes Sigma_x and the AR(1) lag-1 into the parameter file's own text: every
comment and every other line survive byte for byte, and the file loads with the learned values."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.cli import main
from wavy_triangulation.settings.settings import load_settings

REPO = Path(__file__).resolve().parents[2]


def test_comments_and_other_lines_survive(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    original = (REPO / 'config' / 'pool_rig.yaml').read_text()
    # the left camera already has a (commented) guess; the right one has none
    anchor = '      image_topic: /stereo/left/image_raw\n'
    params = tmp_path / 'rig.yaml'
    params.write_text(original.replace(anchor, anchor + '      distortion:  # learned below\n'
                                       '        covariance: [4.0, 0.0, 0.0, 4.0]   # px^2, a first guess\n'))
    before = params.read_text()
    out = tmp_path / 'learned.yaml'
    assert main(['learn-distortion', str(REPO / 'bags' / 'static'), '--params', str(params),
                 '--output', str(out)]) == 0
    printed = capsys.readouterr().out
    after = out.read_text()
    old_lines, new_lines = before.splitlines(keepends=True), after.splitlines(keepends=True)
    changed = [ln for ln in old_lines if ln not in new_lines]
    assert changed == ['        covariance: [4.0, 0.0, 0.0, 4.0]   # px^2, a first guess\n'], changed
    added = [ln for ln in new_lines if ln not in old_lines]
    assert len(added) == 6 and added[0].endswith('   # px^2, a first guess\n'), added
    assert added[1].startswith('        shape: [')  # left: a new line in its distortion block
    assert added[2].startswith('      distortion.covariance: [')  # right: new lines in its own block
    assert added[3].startswith('      distortion.shape: [')
    assert added[4].startswith('    distortion.lag1: ')  # new lines of ros__parameters
    assert added[5].startswith('    distortion.cross_view: [')
    # everything else, in order and byte for byte
    assert [ln for ln in new_lines if ln not in added] == [ln for ln in old_lines if ln not in changed]
    rig = load_settings(out).rig
    for cam in rig.cameras:  # the loaded Sigma_x is the one printed (sigma to 2 decimals) ...
        sx, sy = map(float, re.search(rf'{cam.name}: sigma = ([\d.]+) px \(x\), ([\d.]+) px', printed).groups())
        assert cam.distortion.sigma == pytest.approx([sx, sy], abs=0.006)
    truth = json.loads((REPO / 'bags' / 'static' / 'ground_truth.json').read_text())['statistics']['sigma_px']
    learned = np.array([c.distortion.sigma for c in rig.cameras])
    assert learned == pytest.approx(np.array(truth), rel=0.2)  # ... and near the simulated one
    for cam in rig.cameras:  # the shape over the image is read back: 12 ratios about 1
        assert len(cam.distortion_shape) == 12 and 0.7 < min(cam.distortion_shape) <= max(cam.distortion_shape) < 1.4


def test_the_correlations_written_are_the_scenes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The lag-1 and the cross-view correlation learnt from the tracker's pixels of the rendered bag are
    those of the bag's exact true pixels (its sidecar: no images, no tracker) fitted the same way, and the
    file gives them to the accumulator."""
    from wavy_triangulation.vision.distortion_learning import learn_distortion, learn_online

    out = tmp_path / 'learned.yaml'
    assert main(['learn-distortion', str(REPO / 'bags' / 'static'), '--params', str(REPO / 'config' / 'pool_rig.yaml'),
                 '--output', str(out)]) == 0
    printed = float(re.search(r'AR\(1\) lag-1 ([\d.]+)', capsys.readouterr().out).group(1))
    true_pixels = np.array(json.loads((REPO / 'bags' / 'static' / 'ground_truth.json').read_text())['distorted_pixels'])
    exact = true_pixels.transpose(2, 0, 1, 3)  # (F, V, P, 2) -> (P, F, V, 2)
    truth = learn_distortion(exact, min_frames=8)  # the batch fit: the cross-view correlation
    true_lag1 = float(np.mean(learn_online(exact, np.stack([np.eye(2) * 9.0] * 2), 0.7).lag1))  # the online one
    written = load_settings(out).pipeline.accumulator
    assert written.lag1 == pytest.approx(printed, abs=5e-4) and written.lag1 == pytest.approx(true_lag1, abs=0.06)
    assert written.cross_view == pytest.approx(truth.cross_view, abs=0.1)

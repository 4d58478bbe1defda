"""Replay of a bag that breaks off: the output holds everything before the break."""
from __future__ import annotations

from pathlib import Path

import pytest

from wavy_triangulation.cli import main
from wavy_triangulation.report.output_bag import read_output_bag

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / 'config' / 'pool_rig.yaml'


def test_a_truncated_input_still_gives_a_readable_output_up_to_the_break(tmp_path: Path,
                                                                         capsys: pytest.CaptureFixture[str]) -> None:
    src = REPO / 'bags' / 'pool'
    cut = tmp_path / 'cut'
    cut.mkdir()
    data = next(src.glob('*.mcap')).read_bytes()
    (cut / 'cut.mcap').write_bytes(data[:len(data) // 2])
    out = tmp_path / 'out'
    code = main(['replay', str(cut), '--params', str(PARAMS), '--output', str(out), '--quiet'])
    err = capsys.readouterr().err
    frames = read_output_bag(out)
    assert 5 <= len(frames.clouds) < 30  # what came before the break was processed and written
    if code != 0:
        assert 'replay: error:' in err or 'error' in err.splitlines()[-1]
        assert len(err.strip().splitlines()[-1]) < 400


def test_the_frame_in_hand_when_the_bag_breaks_off_is_still_yielded(tmp_path: Path) -> None:
    # a bag with its metadata, cut: every stereo pair read whole before the cut is a frame
    import shutil

    from wavy_triangulation.bag import BagReadError, read_messages
    from wavy_triangulation.bag.stereo_frames import stereo_frames
    from wavy_triangulation.settings.settings import load_settings
    src = REPO / 'bags' / 'pool'
    cut = tmp_path / 'pool'
    shutil.copytree(src, cut)
    mcap = next(cut.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:6 << 20])
    rights = 0
    with pytest.raises(BagReadError):
        for item in read_messages(cut, topics=['/stereo/right/image_raw/compressed']):
            rights += 1
    frames = []
    with pytest.raises(BagReadError):
        for f in stereo_frames(cut, load_settings(PARAMS).rig):
            frames.append(f)
    assert rights >= 5 and len(frames) == rights  # each right image read completes a pair

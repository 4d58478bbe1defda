"""Tracking evaluation on real video through wavy water (skipped without ../shared/external)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from wavy_triangulation.vision.lk_tracker import TrackerParams
from wavy_triangulation.vision.through_water import evaluate_tracking, load_composite, load_video, marker_mask


@pytest.fixture
def water(external: Path) -> Path:
    return external / 'through_water'


def test_load_video_reads_every_frame_grey(water: Path) -> None:
    frames = load_video(water / 'tian_narasimhan_via_fluidy' / 'checkboard.avi')
    assert frames.shape == (61, 238, 285) and frames.dtype == np.uint8
    with pytest.raises(FileNotFoundError):
        load_video(water / 'no_such_video.avi')


def test_marker_mask_covers_the_drawn_markers(water: Path) -> None:
    path = water / 'james_pouya_CompressiveFlows_composites' / 'Checker_CS_MotionReduction_composite.mp4'
    grey, masks = load_composite(path)
    assert grey.shape[1] == 512 and masks.shape == grey.shape
    ok, frame = cv2.VideoCapture(str(path)).read()
    top = frame[:512].astype(int)
    b, g, r = top[..., 0], top[..., 1], top[..., 2]
    drawn = ((r > 200) & (g < 50) & (b < 50)) | ((b > 200) & (g < 50) & (r < 50)) | (top.max(axis=-1) < 20)
    assert drawn.sum() > 500 and masks[0][drawn].all()
    assert 0.03 < masks[0].mean() < 0.25  # markers and labels, not the board
    assert not marker_mask(np.full((50, 50, 3), 200, np.uint8)).any()


def test_checkerboard_tracks_survive_half_the_sequence(water: Path) -> None:
    frames = load_video(water / 'tian_narasimhan_via_fluidy' / 'checkboard.avi')
    # Issue target (median track survives >= half the sequence, median FB < 1 px), met with
    # the FB and previous-patch checks only: measured 0.64 median survival, FB median 0.07 px.
    ev = evaluate_tracking(frames, TrackerParams(), use_templates=False, saddles=True)
    assert ev.n_tracks > 100 and len(ev.alive) == 61 and ev.alive[0] == ev.n_tracks
    assert np.all(np.diff(ev.alive) <= 0)  # never respawned
    assert ev.median_survival >= 0.5 and ev.fb_median < 1.0 and ev.fb_p95 < 3.0
    # With birth-template checks on as well (the default safety net) the real, strong,
    # non-rigid distortion costs survival: measured 0.42. NOT the issue target.
    strict = evaluate_tracking(frames, TrackerParams(), use_templates=True)
    assert strict.median_survival >= 0.35 and strict.fb_median < 1.0
    assert sum(strict.losses.values()) == strict.n_tracks - strict.alive[-1]


def test_composite_evaluation_respects_the_mask(water: Path) -> None:
    composites = water / 'james_pouya_CompressiveFlows_composites'
    grey, masks = load_composite(composites / 'Bricks_CS_MotionReduction_composite.mp4')
    ev = evaluate_tracking(grey[:30], TrackerParams(), mask=~masks[:30])
    seeds = np.rint(ev.tracks[0]).astype(int)
    assert ev.n_tracks > 50 and not masks[:30].any(axis=0)[seeds[:, 1], seeds[:, 0]].any()
    assert ev.median_survival > 0.5 and ev.fb_median < 1.0

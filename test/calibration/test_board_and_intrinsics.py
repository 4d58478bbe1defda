"""Checkerboard corners against the simulator's exact projections; intrinsics files of three formats."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.frames.image_decode import decode_image
from wavy_triangulation.bag.reader import read_messages
from wavy_triangulation.calibration.board import Board, BoardError, detect_corners
from wavy_triangulation.calibration.intrinsics_io import IntrinsicsError, read_intrinsics
from wavy_triangulation.sim.scenario import load_scenario
from wavy_triangulation.errors import InputError

REPO = Path(__file__).resolve().parents[2]
from conftest import EXTERNAL  # noqa: E402 - ../shared/external or WAVY_TRIANGULATION_EXTERNAL


def test_board_points_and_parsing() -> None:
    b = Board.parse('10x8', 0.03)
    assert b.pattern == (9, 7) and b.points.shape == (63, 3)
    np.testing.assert_allclose(b.points[1] - b.points[0], [0.03, 0.0, 0.0])
    np.testing.assert_allclose(b.points[9] - b.points[0], [0.0, 0.03, 0.0])
    for bad in ('10', '2x8', 'axb'):
        with pytest.raises(BoardError):
            Board.parse(bad, 0.03)
    with pytest.raises(BoardError, match='square'):
        Board.parse('10x8', -1.0)


def test_detected_corners_sit_on_the_true_projections() -> None:
    # bags/checkerboard: still water, so each inner corner's pixel is the flat projection
    # through the port of the corner of the posed board (exact, from the scenario)
    sc = load_scenario('checkerboard')
    board = Board.parse('10x8', 0.03)
    cams = {'/stereo/left/image_raw/compressed': sc.cameras[0], '/stereo/right/image_raw/compressed': sc.cameras[1]}
    frames: dict[str, int] = {}
    errors = []
    messages = list(read_messages(REPO / 'bags' / 'checkerboard', topics=set(cams)))
    with ThreadPoolExecutor() as pool:  # OpenCV's detector releases the GIL
        detected = list(pool.map(lambda m: detect_corners(decode_image(m.message), board), messages))
    for m, found in zip(messages, detected):
        f = frames.get(m.topic, 0)
        frames[m.topic] = f + 1
        target = sc.scene_at(f).targets[0]
        w, h = target.size
        a = -w / 2 + board.points[:, 0] + board.square_m
        b = -h / 2 + board.points[:, 1] + board.square_m
        truth = cams[m.topic].project(target.center + a[:, None] * target.u_axis + b[:, None] * target.v_axis).pixels
        whole = cams[m.topic].project(target.center + np.array([[sx * w / 2, sy * h / 2] for sx in (-1, 1)
                                                                for sy in (-1, 1)]) @ np.stack([target.u_axis,
                                                                                                target.v_axis]))
        if not whole.in_image.all():  # a pose close to the other camera's port: not in this view
            assert found is None, (m.topic, f)
            continue
        assert found is not None and found.shape == (63, 2), (m.topic, f)
        d = np.linalg.norm(found[:, None] - truth[None], axis=-1).min(axis=1)  # order may be reversed
        errors.append(d)
    err = np.concatenate(errors)
    assert sum(frames.values()) == 72 and len(errors) == 12 * 2 + 24  # 12 far poses in both, 12 close to each
    assert np.median(err) < 0.1 and err.max() < 0.5, (np.median(err), err.max())


def test_no_board_gives_none() -> None:
    assert detect_corners(np.full((120, 160), 128, np.uint8), Board.parse('10x8', 0.03)) is None
    assert detect_corners(np.zeros((4, 4), np.float32), Board.parse('10x8', 0.03)) is None  # type: ignore[arg-type]


def test_three_intrinsics_formats(tmp_path: Path) -> None:
    ros = tmp_path / 'left.yaml'
    ros.write_text('image_width: 640\nimage_height: 480\ncamera_name: left\n'
                   'camera_matrix: {rows: 3, cols: 3, data: [500, 0, 320, 0, 501, 240, 0, 0, 1]}\n'
                   'distortion_model: plumb_bob\n'
                   'distortion_coefficients: {rows: 1, cols: 5, data: [0.1, -0.05, 0, 0, 0]}\n')
    lens = read_intrinsics(ros)
    assert lens.model == 'plumb_bob' and lens.K[1, 1] == 501 and lens.D[0] == 0.1 and lens.width == 640
    pinax = EXTERNAL / 'refractive_flat' / 'pinax_flatport_underwater_frame' / 'camera_left_inair_kannala_brandt.yaml'
    stereo = EXTERNAL / 'stereo_opencv_samples' / 'chessboard_stereo' / 'intrinsics.yml'
    if pinax.exists():
        kb = read_intrinsics(pinax)
        assert kb.model == 'equidistant' and (kb.width, kb.height) == (1024, 768)
        np.testing.assert_allclose(kb.D, [-6.1370454578352829e-02, 6.9425360935635935e-03,
                                          -1.3696817533538066e-02, 7.5104868785324163e-03])
        assert kb.K[0, 0] == pytest.approx(544.595, abs=1e-3) and kb.K[0, 2] == pytest.approx(502.808, abs=1e-3)
    if stereo.exists():
        m2 = read_intrinsics(stereo, key='2', width=640, height=480)
        assert m2.K[0, 2] == pytest.approx(334.557, abs=1e-3) and m2.D[0] == pytest.approx(-0.16916, abs=1e-4)
        with pytest.raises(IntrinsicsError, match='image size'):
            read_intrinsics(stereo, key='1')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('camera_matrix: {data: [1, 2, 3]}\nimage_width: 10\nimage_height: 10\n')
    with pytest.raises(IntrinsicsError, match='9 numbers'):
        read_intrinsics(bad)
    with pytest.raises(IntrinsicsError, match='cannot read'):
        read_intrinsics(tmp_path / 'missing.yaml')


def test_board_views_of_the_checkerboard_bag() -> None:
    from wavy_triangulation.calibration.board_views import board_views, camera_topic_candidates

    topics = [camera_topic_candidates(name) for name in ('left', 'right')]  # raw or compressed: the bag has these
    views = board_views(REPO / 'bags' / 'checkerboard', topics, Board.parse('10x8', 0.03), progress=False)
    # frames 0-11 far, seen by both; 12-23 close to the left port, 24-35 close to the right one
    seen = [tuple(c is not None for c in v.corners) for v in views]
    assert seen == [(True, True)] * 12 + [(True, False)] * 12 + [(False, True)] * 12
    assert all(c.shape == (63, 2) for v in views for c in v.corners if c is not None)
    assert all(a.stamp_ns < b.stamp_ns for a, b in zip(views, views[1:]))
    # the right camera's images paired with nothing: every pose keeps the left corners only
    lonely = board_views(REPO / 'bags' / 'checkerboard', topics, Board.parse('10x8', 0.03), slop_ns=0,
                         progress=False)
    assert [v.corners[0] is not None for v in lonely] == [s[0] for s in seen]
    assert all(v.corners[1] is None for v in lonely)
    first = board_views(REPO / 'bags' / 'checkerboard', topics, Board.parse('10x8', 0.03), progress=False,
                        max_views=3, workers=1)
    assert [v.stamp_ns for v in first] == [v.stamp_ns for v in views[:3]]
    assert all(np.array_equal(a, b) for u, v in zip(first, views) for a, b in zip(u.corners, v.corners))
    with pytest.raises(InputError, match='no images on /stereo/middle/image_raw'):
        board_views(REPO / 'bags' / 'checkerboard', [topics[0], camera_topic_candidates('middle')],
                    Board.parse('10x8', 0.03), progress=False)


def test_align_orders_turns_reversed_labels() -> None:
    from wavy_triangulation.calibration.board import align_orders

    a = np.column_stack([np.arange(6.0) * 10, np.zeros(6)]) + [100.0, 50.0]
    b = a + [200.0, 3.0]  # the other camera, the same labels
    got = align_orders([a, b[::-1].copy(), None])
    np.testing.assert_array_equal(got[1], b)
    assert got[2] is None and got[0] is a
    assert align_orders([None, None]) == [None, None]


def test_a_corrupt_image_is_named_and_its_pose_keeps_the_other_camera(tmp_path: Path) -> None:
    import dataclasses

    from wavy_triangulation.bag.writer import BagWriter
    from wavy_triangulation.calibration.board_views import board_views, camera_topic_candidates

    out = tmp_path / 'bad'
    with BagWriter(out) as bag:
        for k, it in enumerate(m for m in read_messages(REPO / 'bags' / 'checkerboard') if 'image' in m.topic):
            if k >= 6:  # the first 3 poses, both cameras
                break
            msg = it.message
            if k == 2 and it.topic.startswith('/stereo/left'):
                msg = dataclasses.replace(msg, data=np.frombuffer(b'\x89PNG\r\n\x1a\nbroken', np.uint8))
            bag.write(it.topic, it.log_time_ns, msg)
    views = board_views(out, [camera_topic_candidates(n) for n in ('left', 'right')], Board.parse('10x8', 0.03),
                        progress=False)
    assert [tuple(c is not None for c in v.corners) for v in views] == [(True, True), (False, True), (True, True)]
    assert len(views[1].problems) == 1 and '/stereo/left/image_raw/compressed image at' in views[1].problems[0]
    assert not views[0].problems and not views[2].problems

"""The whole rig calibration: the non-refractive limit against OpenCV's stereo sample, and the
simulator's checkerboard bag through ``wavy-triangulation calibrate`` against its truth."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from wavy_triangulation.calibration.board import Board, detect_corners
from wavy_triangulation.calibration.rig_calibration import calibrate_rig
from wavy_triangulation.geometry import LensModel

REPO = Path(__file__).resolve().parents[2]
from conftest import EXTERNAL  # noqa: E402 - ../shared/external or WAVY_TRIANGULATION_EXTERNAL
STEREO = EXTERNAL / 'stereo_opencv_samples' / 'chessboard_stereo'


@pytest.mark.skipif(not STEREO.exists(), reason=f'OpenCV stereo samples not present: {STEREO}')
def test_all_indices_one_gives_the_opencv_stereo_result() -> None:
    # Bouguet's Caltech example (9x6 inner corners, 30 mm): in-air intrinsics from a mono
    # calibration of the same images, then the rig with every index 1 (no port)
    board = Board.parse('10x7', 0.030)
    views = []
    for i in range(1, 15):
        paths = [STEREO / f'{side}{i:02d}.jpg' for side in ('left', 'right')]
        if all(p.exists() for p in paths):
            views.append([detect_corners(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), board) for p in paths])
    assert len(views) == 13 and all(c is not None for v in views for c in v)
    lenses = []
    for c in range(2):
        _, k, d, _, _ = cv2.calibrateCamera([board.points.astype(np.float32)] * len(views),
                                            [v[c].astype(np.float32) for v in views], (640, 480), None, None)
        lenses.append(LensModel(k, d.ravel()[:5], 'plumb_bob', 640, 480))
    rig = calibrate_rig(views, board, lenses, [(1.0, 1.0, 1.0)] * 2)
    pose = rig.extrinsics[0]
    r_cv = pose.R.T  # OpenCV's convention: X_right = R X_left + T
    t_cv = -r_cv @ pose.T
    # Bouguet's published T = [-99.80, 1.12, 0.05] mm, om = [0.00669, 0.00452, -0.0035]
    t_mm, om = t_cv * 1e3, cv2.Rodrigues(r_cv)[0].ravel()
    assert (np.abs(t_mm - [-99.80, 1.12, 0.05]) <= [1.0, 0.5, 2.0]).all(), t_mm
    assert (np.abs(om - [0.00669, 0.00452, -0.0035]) <= 1.5e-3).all(), om
    assert pose.method == 'opencv' and pose.rms_px[0] < 0.5
    assert (rig.cameras[0].rms_px < 0.5).all() and rig.cameras[0].housing.num_layers == 0


def test_calibrate_command_on_the_checkerboard_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the simulator's still-water board (truth: ports 5 mm air + 8 mm acrylic facing the optical
    # axis, water 1.333, right camera 27.5 cm along x); 5 poses, the glass at its stated thickness
    from wavy_triangulation.bag.reader import read_messages
    from wavy_triangulation.cli import main
    from wavy_triangulation.rig import rotation_from_rpy
    from wavy_triangulation.settings.settings import load_settings

    intrinsics = []
    for name in ('left', 'right'):
        info = next(m.message for m in read_messages(REPO / 'bags' / 'checkerboard',
                                                     topics={f'/stereo/{name}/camera_info'}))
        lens = LensModel.from_camera_info(info)
        path = tmp_path / f'{name}.yaml'
        path.write_text(f'image_width: {lens.width}\nimage_height: {lens.height}\n'
                        f'camera_matrix: {{rows: 3, cols: 3, data: {lens.K.ravel().tolist()}}}\n'
                        f'distortion_model: {lens.model}\n'
                        f'distortion_coefficients: {{rows: 1, cols: 5, data: {lens.D.tolist()}}}\n')
        intrinsics.append(str(path))
    out = tmp_path / 'rig.yaml'
    assert main(['calibrate', str(REPO / 'bags' / 'checkerboard'), '--board', '10x8', '--square', '0.03',
                 '--intrinsics', *intrinsics, '--distances', '0.005', '0.008', '--fix-layers', '1',
                 '--refine-index', '--max-poses', '5', '--quiet', '--output', str(out)]) == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert printed.count('reprojection RMS') == 10 and 'wrote' in printed
    # five poses ~0.9 m away do not determine the 5 mm air gap: said, with the standard error
    assert captured.err.count("leave layer 0's thickness undetermined") == 2, captured.err
    assert '(held)' in printed and out.read_text().startswith('# calibrated by') and '+-' in out.read_text()
    rig = load_settings(out).rig  # the node's parameter file, as is
    left, right = rig.cameras
    for cam in rig.cameras:
        normal = cam.housing.normal / np.linalg.norm(cam.housing.normal)
        assert np.degrees(np.arccos(normal[2])) < 0.5
        assert cam.housing.distances[1] == pytest.approx(0.008)
    assert rig.water.index == pytest.approx(1.333, rel=0.02)
    r = rotation_from_rpy(right.rpy)
    assert np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))) < 0.5
    baseline = right.position - left.position
    # one board pose seen by both cameras pins the baseline (the joint refinement); the air gap
    # itself stays barely observable (bench/calibration_accuracy.py has the figures)
    assert abs(np.linalg.norm(baseline) - 0.275) < 0.003 and abs(baseline[0]) > 0.999 * np.linalg.norm(baseline)


def _scenario_corners(frames: range, board: Board) -> tuple[list[list[np.ndarray]], list[LensModel], list[tuple]]:
    """Exact pixels of a ``board``'s inner corners on the checkerboard scenario's poses (from its
    corner), in both cameras (no rendering)."""
    from wavy_triangulation.sim.scenario import load_scenario

    sc = load_scenario('checkerboard')
    views = []
    for f in frames:
        t = sc.scene_at(f).targets[0]
        a = -t.size[0] / 2 + board.points[:, 0] + board.square_m
        b = -t.size[1] / 2 + board.points[:, 1] + board.square_m
        pts = t.center + a[:, None] * t.u_axis + b[:, None] * t.v_axis
        views.append([cam.project(pts).pixels for cam in sc.cameras])
    return views, [c.lens for c in sc.cameras], [c.housing.indices for c in sc.cameras]


def test_degenerate_rigs_name_the_cause() -> None:
    from wavy_triangulation.calibration.errors import CalibrationError

    board = Board.parse('10x8', 0.03)
    views, lenses, indices = _scenario_corners(range(4), board)
    apart = [[v[0], None] if i < 2 else [None, v[1]] for i, v in enumerate(views)]
    with pytest.raises(CalibrationError, match='no board pose was seen by both camera 0 and camera 1'):
        calibrate_rig(apart, board, lenses, indices, nominal_distances=[(0.005, 0.008)] * 2, fixed_layers=(1,))
    blind = [[v[0], None] for v in views]
    with pytest.raises(CalibrationError, match='board was not found in any image'):
        calibrate_rig(blind, board, lenses, indices, nominal_distances=[(0.005, 0.008)] * 2)
    tiny = Board(3, 3, 0.03)  # 4 inner corners: 8 residuals for 6 pose + 4 port parameters (axis, 2 layers)
    few, _, _ = _scenario_corners(range(1), tiny)
    with pytest.raises(CalibrationError, match='too few points: 4 points for 10 parameters'):
        calibrate_rig(few, tiny, lenses, indices, nominal_distances=[(0.005, 0.008)] * 2)

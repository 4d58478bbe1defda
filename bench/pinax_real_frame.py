"""A real underwater checkerboard through a flat port (Pinax example frame): refractive vs pinhole.

``../shared/external/refractive_flat/pinax_flatport_underwater_frame``: one 1024x768 frame of a
10x10-corner board through a flat acrylic port, the camera's in-air Kannala-Brandt intrinsics,
and the port its makers state (camera to glass 1.4 mm, 10 mm glass, n_g 1.492, salt water
1.342). The board's square side is not stated: it is scanned (the pinhole fit does not depend
on it, the refractive one does).
* pinhole: the board pose by OpenCV PnP on the undistorted rays, refraction ignored;
* refractive: the stated port, then (single plane, one view) the §5 refinement of the port
  axis and the camera-to-glass distance with the board pose, the glass at its stated 10 mm
  (``calibration.refine``); and the §6.1 planar linear axis for comparison.
RMS reprojection errors in pixels through the real lens, and the port parameters recovered.

Run: python bench/pinax_real_frame.py
"""
from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from wavy_triangulation.calibration.axis import axis_planar  # noqa: E402
from wavy_triangulation.calibration.board import Board, detect_corners  # noqa: E402
from wavy_triangulation.calibration.intrinsics_io import read_intrinsics  # noqa: E402
from wavy_triangulation.calibration.refine import BoardPose, project_board, refine_housing  # noqa: E402
from wavy_triangulation.geometry import FlatPortHousing  # noqa: E402

DATA = Path(__file__).resolve().parents[1].parent / 'shared' / 'external' / 'refractive_flat' / \
    'pinax_flatport_underwater_frame'
STATED = FlatPortHousing(normal=np.array([0.0, 0.0, 1.0]), distances=(0.0014, 0.010), indices=(1.0, 1.492, 1.342))


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(np.sum((a - b) ** 2, axis=1))))


def main() -> None:
    lens = read_intrinsics(DATA / 'camera_left_inair_kannala_brandt.yaml')
    img = cv2.imread(str(DATA / 'frame0000.jpg'), cv2.IMREAD_GRAYSCALE)
    best = None
    curve = []
    for square in np.linspace(0.01, 0.12, 23):
        board = Board(11, 11, float(square))
        corners = detect_corners(img, board)
        if corners is None:
            raise SystemExit('no board found in the Pinax frame')
        rays = lens.pixel_to_ray(corners)
        norm = rays[:, :2] / rays[:, 2:3]
        ok, rvec, tvec = cv2.solvePnP(board.points, norm, np.eye(3), np.zeros(5))
        pin = BoardPose(cv2.Rodrigues(rvec)[0], tvec.ravel())
        x = board.points @ pin.rotation.T + pin.translation
        pinhole_rms = _rms(lens.normalized_to_pixel(x[:, :2] / x[:, 2:3]), corners)
        # the stated port, the pose moved out to where refraction puts the board (apparent depth)
        start = BoardPose(pin.rotation, pin.translation * np.array([1.0, 1.0, STATED.indices[-1]]))
        stated_rms = _rms(project_board(STATED, lens, start, board.points)[0], corners)
        res = refine_housing(corners, board.points, lens=lens, housing=STATED, poses=start, fixed_layers=(1,))
        curve.append((float(square), float(res.rms_px[0]), 1e3 * res.housing.distances[0]))
        if best is None or res.rms_px[0] < best[2].rms_px[0]:
            best = (square, pinhole_rms, res, stated_rms, rays, board)
    square, pinhole_rms, res, stated_rms, rays, board = best
    print('square (m), refractive RMS (px), camera-to-glass (mm):')
    for row in curve:
        print('  %.3f  %.3f  %.3f' % row)
    h = res.housing
    linear = axis_planar(rays, board.points[:, :2], refine=True)
    metrics = {
        'pinhole_rms_px': pinhole_rms, 'refractive_rms_px': float(res.rms_px[0]),
        'refractive_stated_port_rms_px': stated_rms, 'square_m': float(square),
        'recovered_d0_mm': 1e3 * h.distances[0], 'stated_d0_mm': 1e3 * STATED.distances[0],
        'recovered_d0_std_mm': 1e3 * float(res.uncertainty.distances_m[0]),
        'recovered_axis_std_deg': float(res.uncertainty.axis_deg),
        'recovered_axis_tilt_deg': float(np.degrees(np.arccos(abs(h.normal[2])))),
        'linear_planar_axis_tilt_deg': float(np.degrees(np.arccos(abs(linear.axis[2])))),
        'board_distance_m': float(np.linalg.norm(res.poses[0].translation)),
    }
    for k, v in metrics.items():
        print(f'{k}: {v:.4g}')
    emit('pinax_real_frame', metrics,
         {'refractive_over_pinhole_rms': (metrics['refractive_rms_px'] / metrics['pinhole_rms_px'], '<=', 1.0)})


if __name__ == '__main__':
    main()

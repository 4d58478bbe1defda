"""Intrinsics files (``calibrate --intrinsics``) go through the same YAML limits as parameter files."""
from __future__ import annotations

from pathlib import Path

import pytest

from wavy_triangulation.calibration.intrinsics_io import IntrinsicsError, read_intrinsics

ROS_YAML = """image_width: 640
image_height: 480
camera_matrix: {rows: 3, cols: 3, data: %s}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0.0, 0.0, 0.0, 0.0, 0.0]}
"""
K = '[500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]'


def test_ordinary_intrinsics_still_read(tmp_path: Path) -> None:
    path = tmp_path / 'left.yaml'
    path.write_text(ROS_YAML % K)
    assert read_intrinsics(path).width == 640


def test_aliases_in_an_intrinsics_file_are_refused_naming_it(tmp_path: Path) -> None:
    # nested list aliases are expanded by np.asarray: 10 levels of 10 would be 10^10 numbers
    path = tmp_path / 'left.yaml'
    path.write_text('k: &k ' + K + '\n' + ROS_YAML % '*k')
    with pytest.raises(IntrinsicsError, match='anchor &k') as err:
        read_intrinsics(path)
    assert str(path) in str(err.value)


def test_a_malformed_opencv_file_is_one_line_naming_it(tmp_path: Path) -> None:
    """OpenCV's FileStorage parser raising (a SystemError with the cv2.error inside) is an IntrinsicsError
    naming the file, not a traceback."""
    path = tmp_path / 'cam.yaml'
    path.write_text('%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [1,2\n')
    with pytest.raises(IntrinsicsError, match='not a readable OpenCV FileStorage file') as err:
        read_intrinsics(path)
    assert str(path) in str(err.value) and '\n' not in str(err.value)

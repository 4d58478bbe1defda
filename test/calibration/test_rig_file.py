"""A calibrated rig written as a parameter file loads back into the same cameras."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.calibration.rig_file import CalibratedCamera, rpy_from_rotation, write_rig_file
from wavy_triangulation.rig import rotation_from_rpy
from wavy_triangulation.settings.settings import load_settings
from wavy_triangulation.errors import ParameterError


@pytest.mark.parametrize('rpy', [[0.1, -0.2, 0.3], [0.0, 0.0, 0.0], [-1.0, 1.2, 2.9], [0.3, np.pi / 2, 0.1]])
def test_rpy_inverts_the_rig_rotation(rpy: list) -> None:
    rot = rotation_from_rpy(np.array(rpy))
    np.testing.assert_allclose(rotation_from_rpy(rpy_from_rotation(rot)), rot, atol=1e-12)


def test_written_rig_loads_as_is(tmp_path: Path) -> None:
    r2 = rotation_from_rpy(np.array([0.01, -0.02, 0.005]))
    cams = [CalibratedCamera('left', '/stereo/left/image_raw', '/stereo/left/camera_info', np.eye(3), np.zeros(3),
                             np.array([0.01, 0.0, 1.0]) / np.hypot(0.01, 1.0), (0.005, 0.008), (1.0, 1.49, 1.333)),
            CalibratedCamera('right', '/stereo/right/image_raw', '/stereo/right/camera_info', r2,
                             np.array([0.275, 0.002, -0.001]), np.array([0.0, 0.0, 1.0]), (0.006, 0.008),
                             (1.0, 1.49, 1.333))]
    path = write_rig_file(tmp_path / 'rig.yaml', cams, water_index=1.333, surface_height=0.15,
                          header='made by a test\nsecond line')
    assert path.read_text().startswith('# made by a test\n# second line\n')
    rig = load_settings(path).rig
    left, right = rig.cameras
    np.testing.assert_allclose(right.position - left.position, [0.275, 0.002, -0.001], atol=1e-9)
    np.testing.assert_allclose(left.position + right.position, [0.0, 0.0, 0.0], atol=1e-9)  # origin midway
    np.testing.assert_allclose(rotation_from_rpy(right.rpy), r2, atol=1e-12)
    assert right.housing.distances == pytest.approx((0.006, 0.008)) and rig.water.surface_height == 0.15
    with pytest.raises(ParameterError, match='surface'):
        write_rig_file(tmp_path / 'bad.yaml', cams, water_index=1.333, surface_height=-0.5)

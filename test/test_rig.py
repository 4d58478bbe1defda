"""The rig's geometry: the pool rig file's cameras, rpy rotations, pressure -> water height, camera construction.

(Reading and validating the parameters: test/settings/.)"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.errors import InputError
from wavy_triangulation.geometry import LensModel
from wavy_triangulation.rig import GRAVITY, rotation_from_rpy
from wavy_triangulation.settings.settings import load_settings
from wavy_triangulation.errors import GeometryError, InputError, ParameterError

LENS = LensModel.pinhole(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)


def test_pool_rig_file_parses_to_the_paper_geometry(repo: Path) -> None:
    rig = load_settings(repo / 'config' / 'pool_rig.yaml').rig
    assert [c.name for c in rig.cameras] == ['left', 'right']
    baseline = np.linalg.norm(rig.cameras[0].position - rig.cameras[1].position)
    assert baseline == pytest.approx(0.275)
    cams = rig.build_cameras({'left': LENS, 'right': LENS})
    assert cams['left'].depth == pytest.approx(0.15)
    # a camera looking straight up sees the principal point's ray go to the zenith
    ray = cams['left'].backproject(np.array([[320.0, 240.0]]))
    np.testing.assert_allclose(ray.directions[0], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ray.origins[0], [-0.1375, 0.0, 0.15], atol=1e-12)


def test_rpy_matches_fixed_axis_rotations() -> None:
    rot = rotation_from_rpy(np.array([0.0, 0.3, 0.0]))
    np.testing.assert_allclose(rot @ [0.0, 0.0, 1.0], [np.sin(0.3), 0.0, np.cos(0.3)], atol=1e-15)
    rot = rotation_from_rpy(np.array([0.1, -0.2, 0.7]))
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-15)
    # roll is applied first (about the fixed x axis), yaw last
    expect = rotation_from_rpy(np.array([0, 0, 0.7])) @ rotation_from_rpy(np.array([0, -0.2, 0])) \
        @ rotation_from_rpy(np.array([0.1, 0, 0]))
    np.testing.assert_allclose(rot, expect, atol=1e-15)


def test_pressure_gives_the_surface_height(repo: Path) -> None:
    water = load_settings(repo / 'config' / 'pool_rig.yaml').rig.water
    p = water.atmospheric_pressure + water.density * GRAVITY * 0.2
    assert water.surface_height_from_pressure(p) == pytest.approx(0.2)
    with pytest.raises(InputError, match='not under water'):
        water.surface_height_from_pressure(water.atmospheric_pressure - 10.0)
    with pytest.raises(InputError, match='FluidPressure'):
        water.surface_height_from_pressure(float('nan'))


def test_build_cameras_needs_every_camera_info(repo: Path) -> None:
    rig = load_settings(repo / 'config' / 'pool_rig.yaml').rig
    with pytest.raises(ValueError, match="'right'"):
        rig.build_cameras({'left': LENS})


def test_refractive_camera_from_camera_info_message() -> None:
    from sensor_msgs.msg import CameraInfo

    from wavy_triangulation.geometry import FlatPortHousing, RefractiveCamera

    info = CameraInfo(width=640, height=480, distortion_model='plumb_bob', d=[-0.1, 0.02, 0.0, 0.0, 0.0],
                      k=[500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0])
    cam = RefractiveCamera.from_camera_info(info, housing=FlatPortHousing(), R_rig_cam=np.eye(3),
                                            t_rig_cam=np.array([0.1, 0.0, -0.05]), depth=0.12)
    assert cam.interface.offset == pytest.approx(0.07) and cam.depth == pytest.approx(0.12)
    assert cam.lens.model == 'plumb_bob' and cam.lens.width == 640
    with pytest.raises(GeometryError, match='depth'):
        RefractiveCamera.from_camera_info(info, housing=FlatPortHousing(), R_rig_cam=np.eye(3),
                                          t_rig_cam=np.zeros(3), depth=-0.1)

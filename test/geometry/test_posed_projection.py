"""RefractiveCamera.project_posed: each point through the camera at its own pose, against one camera per pose."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wavy_triangulation.estimation.synthetic_tracks import pool_rig
from wavy_triangulation.geometry import FlatInterface
from wavy_triangulation.geometry.rotations import rotation_from_rpy


def _poses(rng: np.random.Generator, cam, n: int):
    rot = np.stack([rotation_from_rpy(rng.normal(0.0, 0.07, 3)) @ cam.R_rig_cam for _ in range(n)])
    centre = cam.t_rig_cam + rng.normal(0.0, 0.03, (n, 3))
    height = cam.interface.offset + rng.normal(0.0, 0.02, n)
    return rot, centre, height


def test_each_point_is_projected_as_by_a_camera_built_at_its_pose() -> None:
    rng = np.random.default_rng(0)
    cam = pool_rig()[1]
    pts = rng.normal([0.0, 0.0, 1.4], [0.3, 0.3, 0.1], (40, 3))
    rot, centre, height = _poses(rng, cam, len(pts))
    posed = cam.project_posed(pts, rot, centre, height, difference_step_m=1e-6)
    for i in range(len(pts)):
        one = dataclasses.replace(cam, R_rig_cam=rot[i], t_rig_cam=centre[i], interface=FlatInterface.water_surface(
            height=height[i], mu_water=cam.interface.mu_near, mu_air=cam.interface.mu_far))
        ref = one.project(pts[i:i + 1], jacobian=True)
        np.testing.assert_allclose(posed.pixels[i], ref.pixels[0], atol=1e-9)
        np.testing.assert_allclose(posed.jacobian[i], ref.jacobian[0], rtol=1e-4, atol=1e-3)  # px/m
        assert posed.valid[i] == ref.valid[0]


def test_a_point_below_its_frames_surface_is_invalid() -> None:
    cam = pool_rig()[0]
    pts = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.5]])
    rot = np.stack([cam.R_rig_cam] * 2)
    centre = np.stack([cam.t_rig_cam] * 2)
    out = cam.project_posed(pts, rot, centre, np.array([0.15, 0.6]))  # the second frame's surface is above it
    assert out.valid.tolist() == [True, False] and np.isnan(out.pixels[1]).all()


def test_shapes_are_checked() -> None:
    cam = pool_rig()[0]
    with pytest.raises(ValueError, match='rotations'):
        cam.project_posed(np.zeros((2, 3)), np.zeros((3, 3, 3)), np.zeros((2, 3)), np.zeros(2))

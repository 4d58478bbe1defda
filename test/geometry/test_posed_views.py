"""project_views_posed: every view at per-point poses in one call per kind of port, against each camera
built at each pose (the exact Jacobian by implicit differentiation)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wavy_triangulation.estimation.synthetic_tracks import pool_rig
from wavy_triangulation.geometry import FlatInterface, FlatPortHousing
from wavy_triangulation.geometry.posed_views import kernel_groups, project_views_posed
from wavy_triangulation.geometry.rotations import rotation_from_rpy


def _scene(rng: np.random.Generator, cams: list, n: int):
    pts = rng.normal([0.0, 0.0, 1.4], [0.4, 0.4, 0.2], (n, 3))
    rot = np.stack([[rotation_from_rpy(rng.normal(0.0, 0.07, 3)) @ c.R_rig_cam for c in cams] for _ in range(n)])
    centre = np.stack([c.t_rig_cam for c in cams])[None] + rng.normal(0.0, 0.03, (n, len(cams), 3))
    height = np.array([c.interface.offset for c in cams])[None] + rng.normal(0.0, 0.02, (n, len(cams)))
    return pts, rot, centre, height


def _rig() -> list:
    """The pool rig with a right lens of its own (another focal length and principal point, the left's
    distortion)."""
    left, right = pool_rig()
    k = right.lens.K.copy()
    k[0, 0] *= 1.1
    k[1, 1] *= 1.1
    k[:2, 2] += (7.0, -5.0)
    return [left, dataclasses.replace(right, lens=dataclasses.replace(right.lens, K=k))]


def _third_camera_of_another_port(cams: list):
    other = dataclasses.replace(cams[0].housing, distances=tuple(2.0 * d for d in cams[0].housing.distances))
    return [*cams, dataclasses.replace(cams[1], housing=other)]


def test_alike_ports_share_a_call_and_another_port_has_its_own() -> None:
    cams = _rig()
    assert kernel_groups(cams) == [[0, 1]]
    assert kernel_groups(_third_camera_of_another_port(cams)) == [[0, 1], [2]]


@pytest.mark.parametrize('three', [False, True], ids=['pool_rig', 'with_another_port'])
def test_each_view_of_each_point_is_projected_as_by_its_camera_built_at_its_pose(three: bool) -> None:
    rng = np.random.default_rng(3)
    cams = _third_camera_of_another_port(_rig()) if three else _rig()
    pts, rot, centre, height = _scene(rng, cams, 30)
    pts[0, 2] = -1.0  # below every surface: no airborne path
    out = project_views_posed(cams, pts, rot, centre, height, difference_step_m=1e-6)
    assert out.pixels.shape == (30, len(cams), 2) and out.jacobian.shape == (30, len(cams), 2, 3)
    for i in range(len(pts)):
        for v, cam in enumerate(cams):
            one = dataclasses.replace(cam, R_rig_cam=rot[i, v], t_rig_cam=centre[i, v],
                                      interface=FlatInterface.water_surface(
                                          height=height[i, v], mu_water=cam.interface.mu_near,
                                          mu_air=cam.interface.mu_far))
            ref = one.project(pts[i:i + 1], jacobian=True)
            assert out.valid[i, v] == ref.valid[0]
            if ref.valid[0]:
                np.testing.assert_allclose(out.pixels[i, v], ref.pixels[0], atol=1e-9)
                np.testing.assert_allclose(out.jacobian[i, v], ref.jacobian[0], rtol=1e-4, atol=1e-3)  # px/m
            else:
                assert np.isnan(out.pixels[i, v]).all() and np.isnan(out.jacobian[i, v]).all()
    assert not out.valid[0].any() and out.valid[1:].all()
    plain = project_views_posed(cams, pts, rot, centre, height)
    assert plain.jacobian is None
    np.testing.assert_array_equal(plain.pixels, out.pixels)


def test_shapes_and_the_step_are_checked() -> None:
    cams = pool_rig()
    pts, rot, centre, height = _scene(np.random.default_rng(0), cams, 4)
    with pytest.raises(ValueError, match='rotations'):
        project_views_posed(cams, pts, rot[:, :1], centre, height)
    with pytest.raises(ValueError, match='difference_step_m'):
        project_views_posed(cams, pts, rot, centre, height, difference_step_m=0.0)


def test_jacobians_of_some_points_are_those_of_all_and_nan_elsewhere() -> None:
    cams = _rig()
    pts, rot, centre, height = _scene(np.random.default_rng(5), cams, 12)
    every = project_views_posed(cams, pts, rot, centre, height, difference_step_m=1e-6)
    some = np.arange(12) % 3 == 0
    part = project_views_posed(cams, pts, rot, centre, height, difference_step_m=1e-6, jacobian_of=some)
    np.testing.assert_array_equal(part.pixels, every.pixels)
    np.testing.assert_array_equal(part.jacobian[some], every.jacobian[some])
    assert np.isnan(part.jacobian[~some]).all()
    with pytest.raises(ValueError, match='jacobian_of'):
        project_views_posed(cams, pts, rot, centre, height, difference_step_m=1e-6, jacobian_of=some[:5])

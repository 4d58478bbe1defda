"""Rig parameter files: parsing, validation with named parameters, camera construction."""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from wavy_triangulation.geometry import LensModel
from wavy_triangulation.rig import (
    GRAVITY,
    load_rig,
    parse_rig,
    read_parameter_file,
    rotation_from_rpy,
)
from wavy_triangulation.errors import GeometryError, InputError, ParameterError

LENS = LensModel.pinhole(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)


def _params(repo: Path) -> dict:
    return read_parameter_file(repo / 'config' / 'pool_rig.yaml')


def test_pool_rig_file_parses_to_the_paper_geometry(repo: Path) -> None:
    rig = load_rig(repo / 'config' / 'pool_rig.yaml')
    assert [c.name for c in rig.cameras] == ['left', 'right']
    baseline = np.linalg.norm(rig.cameras[0].position - rig.cameras[1].position)
    assert baseline == pytest.approx(0.275)
    cams = rig.build_cameras({'left': LENS, 'right': LENS})
    assert cams['left'].depth == pytest.approx(0.15)
    # a camera looking straight up sees the principal point's ray go to the zenith
    ray = cams['left'].backproject(np.array([[320.0, 240.0]]))
    np.testing.assert_allclose(ray.directions[0], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ray.origins[0], [-0.1375, 0.0, 0.15], atol=1e-12)


def test_nested_and_dotted_keys_are_equivalent(repo: Path, tmp_path: Path) -> None:
    flat = _params(repo)
    path = tmp_path / 'dotted.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': flat}}))
    a, b = load_rig(repo / 'config' / 'pool_rig.yaml'), load_rig(path)
    assert a.cameras[1].housing == b.cameras[1].housing
    np.testing.assert_array_equal(a.cameras[1].position, b.cameras[1].position)


def test_rpy_matches_fixed_axis_rotations() -> None:
    rot = rotation_from_rpy(np.array([0.0, 0.3, 0.0]))
    np.testing.assert_allclose(rot @ [0.0, 0.0, 1.0], [np.sin(0.3), 0.0, np.cos(0.3)], atol=1e-15)
    rot = rotation_from_rpy(np.array([0.1, -0.2, 0.7]))
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-15)
    # roll is applied first (about the fixed x axis), yaw last
    expect = rotation_from_rpy(np.array([0, 0, 0.7])) @ rotation_from_rpy(np.array([0, -0.2, 0])) \
        @ rotation_from_rpy(np.array([0.1, 0, 0]))
    np.testing.assert_allclose(rot, expect, atol=1e-15)


@pytest.mark.parametrize(('key', 'value', 'named'), [
    ('water.surface_height', 'high', 'water.surface_height'),
    ('water.index', 0.9, 'water.index'),
    ('left.position', [0.0, 0.0], 'left.position'),
    ('left.position', [0.0, 0.0, 0.5], 'left.position'),          # above the surface
    ('right.housing.indices', [1.0, 1.49, 1.5], 'right.housing.indices'),
    ('right.housing.distances', [-0.005, 0.008], 'right.housing'),
    ('left.rpy', [0.0, 'x', 0.0], 'left.rpy'),
    ('cameras', [], 'cameras'),
    ('cameras', ['left', 'left'], 'cameras'),
    ('frame_id', 3, 'frame_id'),
])
def test_bad_parameters_name_the_parameter(repo: Path, key: str, value: object, named: str) -> None:
    params = copy.deepcopy(_params(repo))
    params[key] = value
    with pytest.raises((ValueError, ParameterError), match=named.replace('.', r'\.')):
        parse_rig(params)


def test_missing_position_is_reported(repo: Path) -> None:
    params = _params(repo)
    del params['right.position']
    with pytest.raises(ParameterError, match=r'right\.position is missing'):
        parse_rig(params)


def test_parameter_file_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match='not found'):
        read_parameter_file(tmp_path / 'nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('a: [1, 2\n')
    with pytest.raises(ParameterError, match='not valid YAML'):
        read_parameter_file(bad)
    two = tmp_path / 'two.yaml'
    two.write_text(yaml.safe_dump({'a': {'ros__parameters': {}}, 'b': {'ros__parameters': {}}}))
    with pytest.raises(ParameterError, match='name one of'):
        read_parameter_file(two)


def test_pressure_gives_the_surface_height(repo: Path) -> None:
    water = load_rig(repo / 'config' / 'pool_rig.yaml').water
    p = water.atmospheric_pressure + water.density * GRAVITY * 0.2
    assert water.surface_height_from_pressure(p) == pytest.approx(0.2)
    with pytest.raises(ValueError, match='not under water'):
        water.surface_height_from_pressure(water.atmospheric_pressure - 10.0)
    with pytest.raises(ValueError, match='FluidPressure'):
        water.surface_height_from_pressure(float('nan'))


def test_build_cameras_needs_every_camera_info(repo: Path) -> None:
    rig = load_rig(repo / 'config' / 'pool_rig.yaml')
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


def test_distortion_parameters_are_read_and_validated(tmp_path) -> None:
    from wavy_triangulation.rig import parse_rig

    base = {'cameras': ['left'], 'left.position': [0.0, 0.0, 0.0]}
    rig = parse_rig(base)
    assert rig.cameras[0].distortion.kind.value == 'mixture'
    assert np.allclose(rig.cameras[0].distortion.covariance, np.eye(2) * 9.0)
    rig = parse_rig({**base, 'left.distortion.covariance': [4.0, 1.0, 1.0, 2.0], 'distortion.kind': 'gaussian'})
    assert np.allclose(rig.cameras[0].distortion.covariance, [[4.0, 1.0], [1.0, 2.0]])
    assert rig.cameras[0].distortion.kind.value == 'gaussian'
    with pytest.raises(ParameterError, match='left.distortion.covariance'):
        parse_rig({**base, 'left.distortion.covariance': [1.0, 2.0, 2.0, 1.0]})  # not positive definite
    with pytest.raises(ParameterError, match='distortion.kind'):
        parse_rig({**base, 'distortion.kind': 'cauchy'})


@pytest.mark.parametrize(('text', 'named'), [
    ('n:\n  ros__parameters:\n    a: &p [1.0, 2.0]\n    b: *p\n', r'anchor &p at n\.ros__parameters\.a'),
    ('n:\n  ros__parameters:\n    base: {x: 1}\n    c:\n      <<: {y: 2}\n', r'merge key << at n\.ros__parameters\.c'),
    ('n:\n  ros__parameters:\n    big: [' + ', '.join(['1'] * 10_001) + ']\n',
     r'list at n\.ros__parameters\.big has more than 10000'),
    ('n:\n  ros__parameters:\n    deep: ' + '[' * 70 + ']' * 70 + '\n', 'nested deeper'),
    ('# ' + 'x' * (1 << 20) + '\nn:\n  ros__parameters:\n    a: 1\n', 'larger than 1 MB'),
], ids=['list-alias', 'merge-key', 'long-list', 'deep', 'huge-file'])
def test_parameter_files_that_would_eat_the_machine_are_refused(tmp_path: Path, text: str, named: str) -> None:
    path = tmp_path / 'hostile.yaml'
    path.write_text(text)
    with pytest.raises(InputError, match=named) as err:
        read_parameter_file(path)
    assert str(path) in str(err.value) and '\n' not in str(err.value)


def test_limits_leave_ordinary_files_alone(tmp_path: Path) -> None:
    path = tmp_path / 'ok.yaml'
    path.write_text('n:\n  ros__parameters:\n    big: [' + ', '.join(['1'] * 10_000) + ']\n    "<<": 3\n')
    params = read_parameter_file(path)
    assert len(params['big']) == 10_000 and params['<<'] == 3


def test_flatten_refuses_a_shared_mapping_instead_of_expanding_it() -> None:
    from wavy_triangulation.rig import flatten_parameters

    leaf = {'x': 1, 'y': 2}
    assert flatten_parameters({'a': leaf, 'b': {'c': 3}}) == {'a.x': 1, 'a.y': 2, 'b.c': 3}
    with pytest.raises(ParameterError, match='appears twice'):
        flatten_parameters({'a': leaf, 'b': leaf})


def test_yaml_errors_and_non_utf8_are_one_line_naming_the_file(tmp_path: Path) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text('n:\n  ros__parameters:\n    a: [1, 2\n')
    with pytest.raises(ParameterError, match=r'not valid YAML .*line \d+') as err:
        read_parameter_file(bad)
    assert '\n' not in str(err.value)
    latin = tmp_path / 'latin.yaml'
    latin.write_bytes('n:\n  ros__parameters:\n    frame_id: caf\xe9\n'.encode('latin-1'))
    with pytest.raises(InputError, match='not UTF-8') as err:
        read_parameter_file(latin)
    assert str(latin) in str(err.value)


def test_a_namespaced_node_key_is_found_as_rcl_would_match_it(tmp_path: Path, repo: Path) -> None:
    # '/**/triangulation_node' (any namespace) or '/rig1/triangulation_node': the node's parameters
    from wavy_triangulation.rig import read_parameter_file
    base = (repo / 'config' / 'pool_rig.yaml').read_text()
    plain = read_parameter_file(repo / 'config' / 'pool_rig.yaml', node_name='triangulation_node')
    for key in ('/**/triangulation_node', '/rig1/triangulation_node'):
        f = tmp_path / 'p.yaml'
        f.write_text(base.replace('\ntriangulation_node:', f'\n{key}:'))
        assert read_parameter_file(f, node_name='triangulation_node') == plain

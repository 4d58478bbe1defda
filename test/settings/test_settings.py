"""Dotted parameters validated once: the rig, the pipeline, pairing, inputs, outputs, the node;
errors that name the parameter; unknown names; the table as the one source of the defaults."""
from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from wavy_triangulation.errors import ParameterError
from wavy_triangulation.frames.pairing import ApproximateTimePairer
from wavy_triangulation.frames.pose_buffer import PoseBufferParams
from wavy_triangulation.pipeline import PipelineParams
from wavy_triangulation.settings.parameter_file import read_parameter_file
from wavy_triangulation.settings.settings import load_settings, parameter_names, settings_from_dotted
from wavy_triangulation.settings.table import BY_NAME, CAMERA_PARAMETERS, PARAMETERS, Group
from wavy_triangulation.vision.front_end import FrontEndParams

REPO = Path(__file__).resolve().parents[2]
POOL = REPO / 'config' / 'pool_rig.yaml'


def _params() -> dict:
    return read_parameter_file(POOL)


def test_the_pool_file_gives_every_group() -> None:
    s = load_settings(POOL)
    assert [c.name for c in s.rig.cameras] == ['left', 'right'] and s.rig.frame_id == 'rig'
    assert s.rig.water.index == 1.333 and s.rig.cameras[1].housing.indices == (1.0, 1.49, 1.333)
    np.testing.assert_array_equal(s.rig.cameras[0].position, [-0.1375, 0.0, 0.0])
    assert s.pairing.slop_ns == 10_000_000 and s.pairing.queue_size == 10 and s.pairing.jump_ns == 500_000_000
    assert s.pipeline.min_frames == 3 and s.pipeline.front_end.max_tracks == 300 and s.pipeline.max_gap_s == 1.0
    assert not s.pipeline.front_end.async_births  # replay: every frame deterministic
    assert s.inputs.pressure_topic == '/rig/pressure' and s.inputs.use_pressure and not s.inputs.use_imu
    assert s.pressure_topic == '/rig/pressure' and s.frame_id == 'rig'
    assert s.outputs.box_color_scale == 0.2 and s.node.processing_queue == 1
    # every parameter of the table is in the validated values except those whose default depends on others
    assert set(s.values) == {n for n in parameter_names(['left', 'right'])
                             if not n.endswith(('housing.distances', 'housing.indices', 'distortion.shape'))} | {
        f'{c}.housing.{k}' for c in ('left', 'right') for k in ('distances', 'indices')}


def test_groups_are_read_from_the_file_values() -> None:
    s = settings_from_dotted({**_params(), 'slop': 0.02, 'queue_size': 5, 'min_frames': 2, 'max_tracks': 100,
                              'time_jump': 2.0, 'max_frame_gap': 5.0, 'use_pressure': False,
                              'output_frame_id': 'world', 'warn_period': 3})
    assert s.pairing == type(s.pairing)(slop_ns=20_000_000, queue_size=5, jump_ns=2_000_000_000)
    assert s.pipeline.min_frames == 2 and s.pipeline.front_end.max_tracks == 100
    assert s.pipeline.time_jump_s == 2.0 and s.pipeline.max_gap_s == 5.0
    assert s.pressure_topic is None and s.frame_id == 'world' and s.node.warn_period == 3.0
    s = settings_from_dotted({**_params(), 'landmarks.publish_lost': 2.5, 'landmarks.retain': 60,
                              'landmarks.max_landmarks': 500})
    lm = s.pipeline.landmarks
    assert (lm.publish_lost_s, lm.retain_s, lm.max_landmarks) == (2.5, 60.0, 500)
    assert settings_from_dotted({**_params(), 'landmarks.publish_lost': 4.0,
                                 'landmarks.retain': 4.0}).pipeline.landmarks.retain_s == 4.0  # equal is fine


@pytest.mark.parametrize(('key', 'value', 'message'), [
    ('water.surface_height', 'high', "parameter water.surface_height must be a number, got 'high'"),
    ('water.index', 0.9, 'parameter water.index = 0.9 is out of range [1.0, 2.0]'),
    ('water.index', 2.5, 'parameter water.index = 2.5 is out of range [1.0, 2.0]'),
    ('water.density', float('nan'), 'parameter water.density must be finite, got nan'),
    ('max_tracks', 10000, 'parameter max_tracks = 10000 is out of range [1, 5000]'),
    ('max_tracks', True, 'parameter max_tracks must be an integer, got True'),
    ('queue_size', 500, 'parameter queue_size = 500 is out of range [1, 100]'),
    ('landmarks.publish_lost', -1.0, 'parameter landmarks.publish_lost = -1.0 is out of range [0.0, 3600.0]'),
    ('landmarks.max_landmarks', 0, 'parameter landmarks.max_landmarks = 0 is out of range [1, 100000]'),
    ('min_frames', 1.5, 'parameter min_frames must be an integer, got 1.5'),
    ('slop', 2.0, 'parameter slop = 2.0 is out of range [0.0, 1.0]'),
    ('distortion.alpha', 0.0, 'parameter distortion.alpha = 0.0 is out of range (0.0, 1.0]'),
    ('distortion.kind', 'cauchy', 'parameter distortion.kind must be one of gaussian, mixture'),
    ('use_pressure', 1, 'parameter use_pressure must be true or false, got 1'),
    ('pressure_topic', '/rig/pres sure', "parameter pressure_topic = '/rig/pres sure' is not a valid topic name"),
    ('left.image_topic', '/a//b', "parameter left.image_topic = '/a//b' is not a valid topic name: topic name "
     "must not contain repeated '/'"),
    ('left.position', [0.0, 0.0], 'parameter left.position must have 3 numbers, got 2'),
    ('left.position', [0.0, 0.0, 0.5], 'parameter left.position is at or above the water surface'),
    ('right.housing.indices', [1.0, 1.49, 1.5], 'parameter right.housing.indices must end with the water index'),
    ('right.housing.distances', [-0.005, 0.008], 'parameters right.housing.*'),
    ('left.rpy', [0.0, 'x', 0.0], 'parameter left.rpy must be a list of numbers'),
    ('left.distortion.covariance', [1.0, 2.0, 2.0, 1.0], 'parameters left.distortion.covariance'),
    ('cameras', [], 'parameter cameras must name at least two cameras'),
    ('cameras', ['left'], 'parameter cameras must name at least two cameras'),
    ('cameras', ['left', 'left'], 'parameter cameras has duplicate names'),
    ('cameras', ['left', 'water'], "parameter cameras: 'water' cannot be a camera name"),
    ('frame_id', 3, 'parameter frame_id must be a string, got 3'),
    ('time_jump', 0.005, 'parameter time_jump = 0.005 is out of range [0.05, 3600.0]'),
    ('pose_source', 'gps', "parameter pose_source must be one of none, imu, odometry, got 'gps'"),
    ('odom_topic', 'rig odom', "parameter odom_topic = 'rig odom' is not a valid topic name"),
    ('imu.rpy', [0.0, 0.1], 'parameter imu.rpy must have 3 numbers, got 2'),
    ('imu.use_yaw', 'no', "parameter imu.use_yaw must be true or false, got 'no'"),
    ('pose.max_age', 0.0, 'parameter pose.max_age = 0.0 is out of range (0.0, 10.0]'),
    ('pose.max_gap', 20.0, 'parameter pose.max_gap = 20.0 is out of range (0.0, 10.0]'),
    ('cameras', ['left', 'imu'], "parameter cameras: 'imu' cannot be a camera name"),
])
def test_a_bad_value_is_one_line_naming_the_parameter(key: str, value: object, message: str) -> None:
    params = copy.deepcopy(_params())
    params[key] = value
    with pytest.raises(ParameterError) as err:
        settings_from_dotted(params)
    assert str(err.value).startswith(message) and '\n' not in str(err.value), str(err.value)


def test_rules_between_parameters() -> None:
    with pytest.raises(ParameterError, match=r'^parameter time_jump \(0.1 s\) must be larger than slop \(0.2 s\)$'):
        settings_from_dotted({**_params(), 'slop': 0.2, 'time_jump': 0.1})
    with pytest.raises(ParameterError, match=r'^parameter landmarks\.retain \(2 s\) must be at least '
                                             r'landmarks\.publish_lost \(5 s\)$'):
        settings_from_dotted({**_params(), 'landmarks.publish_lost': 5.0, 'landmarks.retain': 2.0})
    params = _params()
    del params['right.position']
    with pytest.raises(ParameterError, match=r'^parameter right\.position is missing$'):
        settings_from_dotted(params)
    # the housing's default indices are the water's own: a bare lens is in the water
    s = settings_from_dotted({'cameras': ['left', 'right'], 'left.position': [0.0, 0.0, 0.0],
                              'right.position': [0.2, 0.0, 0.0], 'water.index': 1.34})
    assert s.rig.cameras[0].housing.indices == (1.34,) and s.rig.cameras[0].housing.distances == ()


def test_a_pose_source_gives_its_params_and_the_outputs_the_world_frame() -> None:
    static = load_settings(POOL)
    assert static.pose is None and static.frame_id == 'rig' and static.imu_topic is None
    assert static.odom_topic is None and static.pose_topics == {'imu_topic': None, 'odom_topic': None}
    s = settings_from_dotted({**_params(), 'pose_source': 'odometry', 'pose.max_age': 0.05, 'pose.jump_m': 2,
                              'imu.rpy': [0.1, 0.0, 0.0]})
    assert s.pose is not None and s.pose.source == 'odometry' and s.pose.world_frame_id == 'odom'
    assert s.frame_id == 'odom'  # output_frame_id empty: the world frame
    assert s.pose.buffer == PoseBufferParams(max_age_s=0.05, max_gap_s=0.5, jump_m=2.0, jump_rad=0.35)
    assert s.pose.imu_rpy == (0.1, 0.0, 0.0) and s.pose.use_yaw
    assert s.odom_topic == '/rig/odom' and s.imu_topic is None
    assert s.pose_topics == {'imu_topic': None, 'odom_topic': '/rig/odom'}
    assert settings_from_dotted({**_params(), 'pose_source': 'odometry', 'output_frame_id': 'map',
                                 'world_frame_id': 'map'}).frame_id == 'map'
    # pose_source imu reads the IMU whether or not use_imu
    s = settings_from_dotted({**_params(), 'pose_source': 'imu', 'use_imu': False, 'imu.use_yaw': False})
    assert s.pose.source == 'imu' and not s.pose.use_yaw and s.imu_topic == '/rig/imu'
    assert s.pose_topics == {'imu_topic': '/rig/imu', 'odom_topic': None}
    assert settings_from_dotted({**_params(), 'use_imu': True}).imu_topic == '/rig/imu'
    # the defaults of the pose buffer are the table's
    assert PoseBufferParams() == PoseBufferParams(*(BY_NAME[f'pose.{k}'].default
                                                    for k in ('max_age', 'max_gap', 'jump_m', 'jump_rad')))


@pytest.mark.parametrize(('extra', 'message'), [
    ({'world_frame_id': 'rig'}, r"^parameter world_frame_id \('rig'\) must differ from frame_id with pose_source "
                                'odometry'),
    ({'world_frame_id': ''}, '^parameter world_frame_id is empty: pose_source odometry needs the world frame$'),
    ({'output_frame_id': 'rig'}, "^parameter output_frame_id = 'rig' names the rig body frame, but with "
                                 'pose_source odometry the outputs are in the world frame'),
])
def test_the_frame_rules_of_a_pose_source(extra: dict, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        settings_from_dotted({**_params(), 'pose_source': 'odometry', **extra})
    settings_from_dotted({**_params(), **extra})  # without a pose source the world frame is not used


def test_with_odometry_the_surface_height_is_a_world_z() -> None:
    """A rig 5 m under the world's origin: its cameras are above the parameter's z, which is no error."""
    params = {**_params(), 'water.surface_height': -5.0}
    with pytest.raises(ParameterError, match='at or above the water surface'):
        settings_from_dotted(params)
    with pytest.raises(ParameterError, match='at or above the water surface'):
        settings_from_dotted({**params, 'pose_source': 'imu'})  # the world origin: the rig at rest
    assert settings_from_dotted({**params, 'pose_source': 'odometry'}).rig.water.surface_height == -5.0


@pytest.mark.parametrize(('key', 'message'), [
    ('water.surface_hieght', 'parameter water.surface_hieght is not a parameter of wavy_triangulation '
     '(did you mean water.surface_height?)'),
    ('left.housing.normals', 'parameter left.housing.normals is not a parameter of wavy_triangulation '
     '(did you mean left.housing.normal?)'),
    ('middle.position', 'parameter middle.position is not a parameter of wavy_triangulation '
     '(did you mean left.position?)'),
    ('slopp', 'parameter slopp is not a parameter of wavy_triangulation (did you mean slop?)'),
    ('zzzzzzzz', 'parameter zzzzzzzz is not a parameter of wavy_triangulation'),
])
def test_an_unknown_name_is_refused_naming_the_closest(key: str, message: str) -> None:
    with pytest.raises(ParameterError) as err:
        settings_from_dotted({**_params(), key: 1.0})
    assert str(err.value) == message


def test_ros_own_parameters_are_allowed() -> None:
    s = settings_from_dotted({**_params(), 'use_sim_time': True, 'start_type_description_service': False,
                              'qos_overrides./wavy_triangulation/points.publisher.depth': 5})
    assert 'use_sim_time' not in s.values


def test_distortion_parameters_are_read() -> None:
    base = {'cameras': ['left', 'right'], 'left.position': [0.0, 0.0, 0.0], 'right.position': [0.2, 0.0, 0.0]}
    cam = settings_from_dotted(base).rig.cameras[0]
    assert cam.distortion.kind.value == 'mixture' and np.allclose(cam.distortion.covariance, np.eye(2) * 9.0)
    cam = settings_from_dotted({**base, 'left.distortion.covariance': [4.0, 1.0, 1.0, 2.0],
                                'distortion.kind': 'gaussian'}).rig.cameras[0]
    assert np.allclose(cam.distortion.covariance, [[4.0, 1.0], [1.0, 2.0]]) and cam.distortion.kind.value == 'gaussian'


def test_the_distortion_correlations_reach_the_accumulator() -> None:
    """distortion.lag1 (the prior of the boxes' correlation correction) and distortion.cross_view; the
    accumulator's own defaults (estimation does not import the settings) are the table's."""
    assert settings_from_dotted({**_params(), 'distortion.lag1': 0.35}).pipeline.accumulator.lag1 == 0.35
    assert PipelineParams().accumulator.lag1 == BY_NAME['distortion.lag1'].default
    with pytest.raises(ParameterError, match=r'distortion.lag1 = 1.0 is out of range \[0.0, 0.99\]'):
        settings_from_dotted({**_params(), 'distortion.lag1': 1.0})
    given = settings_from_dotted({**_params(), 'distortion.cross_view': [0.7, -0.2]}).pipeline.accumulator
    assert given.cross_view == (0.7, -0.2)
    assert PipelineParams().accumulator.cross_view == tuple(BY_NAME['distortion.cross_view'].default)
    with pytest.raises(ParameterError, match=r'distortion.cross_view = \[0.5, 1.0\] must be correlations in'):
        settings_from_dotted({**_params(), 'distortion.cross_view': [0.5, 1.0]})


def test_integers_for_doubles_and_nested_or_dotted_files(tmp_path: Path) -> None:
    s = settings_from_dotted({**_params(), 'water.density': 1000, 'left.position': [-1, 0, 0]})
    assert isinstance(s.values['water.density'], float) and s.rig.water.density == 1000.0
    path = tmp_path / 'dotted.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': _params()}}))
    a, b = load_settings(POOL), load_settings(path)
    assert a.rig.cameras[1].housing == b.rig.cameras[1].housing and dict(a.values).keys() == dict(b.values).keys()


def test_file_errors_are_prefixed_with_the_path(tmp_path: Path) -> None:
    path = tmp_path / 'typo.yaml'
    path.write_text(POOL.read_text().replace('surface_height:', 'surface_hieght:'))
    with pytest.raises(ParameterError) as err:
        load_settings(path)
    assert str(err.value) == (f'{path}: parameter water.surface_hieght is not a parameter of wavy_triangulation '
                              '(did you mean water.surface_height?)')


def test_the_table_is_the_source_of_the_defaults() -> None:
    """The dataclasses' own defaults are the table's (an independent reading of the table)."""
    params, fe, pairer = PipelineParams(), FrontEndParams(), ApproximateTimePairer(2)
    assert params.min_frames == BY_NAME['min_frames'].default and fe.max_tracks == BY_NAME['max_tracks'].default
    assert params.time_jump_s == BY_NAME['time_jump'].default and params.max_gap_s == BY_NAME['max_frame_gap'].default
    assert pairer.slop_ns == round(BY_NAME['slop'].default * 1e9) and pairer.queue_size == BY_NAME['queue_size'].default
    assert pairer.jump_ns == round(BY_NAME['time_jump'].default * 1e9)
    assert (params.landmarks.publish_lost_s, params.landmarks.retain_s, params.landmarks.max_landmarks) == tuple(
        BY_NAME[f'landmarks.{k}'].default for k in ('publish_lost', 'retain', 'max_landmarks'))
    minimal = settings_from_dotted({'cameras': ['c', 'd'], 'c.position': [0.0, 0.0, 0.0],
                                    'd.position': [0.2, 0.0, 0.0]})
    for p in PARAMETERS:
        name = f'c.{p.name}' if p.group is Group.CAMERA else p.name
        if p.default is not None and name != 'cameras':
            assert minimal.values[name] == p.default_for('c'), name
    assert minimal.values['c.image_topic'] == '/stereo/c/image_raw'
    assert np.allclose(minimal.rig.cameras[0].distortion.covariance.ravel(),
                       CAMERA_PARAMETERS['distortion.covariance'].default)


def test_every_table_entry_is_well_formed() -> None:
    names = [p.name for p in PARAMETERS]
    assert len(names) == len(set(names))
    for p in PARAMETERS:
        assert p.description and (p.low is None) == (p.high is None), p.name
        if p.low is not None:
            assert p.low < p.high and (p.default is None or p.low <= p.default <= p.high), p.name
        if p.choices:
            assert p.default in p.choices, p.name


def test_settings_are_frozen() -> None:
    s = load_settings(POOL)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.pairing.slop_ns = 0  # type: ignore[misc]
    with pytest.raises(TypeError):
        s.values['slop'] = 0.5  # type: ignore[index]


def test_the_distortion_models_own_defaults_are_the_tables() -> None:
    """estimation/ may not import the settings (layers), so DistortionModel keeps defaults of its own for
    direct use; the mixture's shape must be the table's. (Its default kind is the plain Gaussian of
    eq. 13, the estimators' tests' model; the rig's cameras always get the table's kind, ``mixture``.)"""
    from wavy_triangulation.estimation.distortion_model import DistortionModel
    model = DistortionModel(covariance=np.eye(2), kind=BY_NAME['distortion.kind'].default)
    assert model.alpha == BY_NAME['distortion.alpha'].default
    assert model.tail_scale == BY_NAME['distortion.tail_scale'].default

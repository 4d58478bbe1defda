"""Parameters of triangulation_node: descriptors with the table's ranges, params files, validation, changes."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

DOMAIN = 100 + (os.getpid() + 37) % 100
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402
from sensor_msgs.msg import FluidPressure  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from wavy_triangulation.errors import ParameterError  # noqa: E402
from wavy_triangulation.rig import GRAVITY  # noqa: E402
from wavy_triangulation.ros.node import TriangulationNode  # noqa: E402
from wavy_triangulation.ros.parameters import ROS_TYPES  # noqa: E402
from wavy_triangulation.settings.parameter_file import read_parameter_file  # noqa: E402
from wavy_triangulation.settings.settings import describe, parameter_names, settings_from_dotted  # noqa: E402
from wavy_triangulation.settings.table import Kind, is_ros_parameter  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
PARAMS = REPO / 'config' / 'pool_rig.yaml'


def _bad_file(tmp_path: Path, old: str, new: str) -> Path:
    text = PARAMS.read_text()
    assert old in text
    path = tmp_path / 'bad.yaml'
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.fixture
def ctx_factory():
    made = []

    def make(args: list[str]) -> rclpy.Context:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=DOMAIN, args=['test', '--ros-args', *args])
        made.append(ctx)
        return ctx
    yield make
    for ctx in made:
        rclpy.try_shutdown(context=ctx)


def test_pool_file_is_valid_and_declared_with_ranges(ctx_factory):
    settings = settings_from_dotted(read_parameter_file(PARAMS))
    assert [c.name for c in settings.rig.cameras] == ['left', 'right'] and settings.pairing.slop_ns == 10_000_000
    node = TriangulationNode(context=ctx_factory(['--params-file', str(PARAMS)]))
    try:
        assert node.get_parameter('left.position').value == pytest.approx([-0.1375, 0.0, 0.0])
        d = node.describe_parameter('slop')
        assert d.floating_point_range[0].to_value == 1.0 and d.description
        assert node.describe_parameter('queue_size').integer_range[0].to_value == 100
    finally:
        node.destroy_node()


@pytest.mark.parametrize('old,new,message', [
    ('density: 1000.0', 'density: "heavy"', 'parameter water.density must be a number'),
    ('index: 1.333\n', 'index: 7.5\n', 'parameter water.index = 7.5 is out of range [1.0, 2.0]'),
    ('cameras: [left, right]', 'cameras: [left, right]\n    queue_size: 0', 'parameter queue_size = 0 is out of range'),
    ('cameras: [left, right]', 'cameras: [left, right]\n    image_transport: magic', 'image_transport must be one of'),
    ('cameras: [left, right]', 'cameras: [left, right]\n    pressure_topic: /rig/pres sure',
     'pressure_topic = .* is not a valid topic name'),
    ('cameras: [left, right]', 'cameras: [left, right]\n    time_jump: 0.05\n    slop: 0.1',
     'time_jump .* must be larger than slop'),
])
def test_bad_file_is_one_clear_error(tmp_path, ctx_factory, old, new, message):
    path = _bad_file(tmp_path, old, new)
    pattern = message if '.*' in message else message.replace('[', r'\[').replace(']', r'\]')
    with pytest.raises(ParameterError, match=pattern):
        settings_from_dotted(read_parameter_file(path))
    with pytest.raises(ParameterError, match='parameter '):
        TriangulationNode(context=ctx_factory(['--params-file', str(path)]))


def test_bad_file_exits_2_with_one_line(tmp_path):
    path = _bad_file(tmp_path, 'density: 1000.0', 'density: -5.0')
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    for cmd in (['-m', 'wavy_triangulation.cli', 'run', '--params', str(path)],
                ['-m', 'wavy_triangulation.ros.node', '--ros-args', '--params-file', str(path)]):
        out = subprocess.run([sys.executable, *cmd], env=env, capture_output=True, text=True, timeout=30)
        lines = [ln for ln in (out.stdout + out.stderr).splitlines() if ln.strip()]
        assert out.returncode == 2, out
        assert len(lines) == 1 and 'water.density = -5.0 is out of range' in lines[0], lines


def test_changes_are_validated(ctx_factory):
    node = TriangulationNode(context=ctx_factory(['--params-file', str(PARAMS)]))
    try:
        assert not node.set_parameters([Parameter('slop', value=5.0)])[0].successful
        bad = node.set_parameters([Parameter('water.index', value=1.2)])[0]  # housings end in 1.333
        assert not bad.successful and 'housing.indices' in bad.reason
        assert node.set_parameters([Parameter('slop', value=0.02)])[0].successful
        assert node.frames.pairer.slop_ns == 20_000_000
        assert node.set_parameters([Parameter('min_frames', value=5)])[0].successful
        assert node.pipeline.params.min_frames == 5
        # the time rules reach the pairer and the pipeline alike, without restarting the tracks
        pipeline, drops = node.pipeline, node.frames.pairer.stats
        assert node.set_parameters([Parameter('time_jump', value=0.1), Parameter('max_frame_gap', value=3.0)])[
            0].successful
        assert node.pipeline is pipeline and node.pipeline.params.time_jump_s == 0.1
        assert node.pipeline.params.max_gap_s == 3.0 and node.frames.pairer.jump_ns == 100_000_000
        assert node.frames.pairer.stats is drops  # the diagnostics' counters go on, never backwards
        # a static rig: no pose source, no rig pose published
        assert node.frames.pose_source is None and 'rig_pose' not in {t.key for t in node.output_pubs}
        assert node.diagnostics_values()['pose_source'] == 'none'
    finally:
        node.destroy_node()


def test_a_pose_source_is_subscribed_and_its_settings_reach_it(ctx_factory):
    """pose_source odometry: the node subscribes to odom_topic (best effort: reliable odometry matches),
    publishes rig_pose, takes an Odometry into the pose source, applies the pose limits at once, and a
    new world frame rebuilds the pipeline (the landmarks of the old one are forgotten)."""
    from nav_msgs.msg import Odometry
    node = TriangulationNode(context=ctx_factory(['--params-file', str(PARAMS), '-p', 'pose_source:=odometry',
                                                  '-p', 'odom_topic:=/auv/odom']))
    try:
        src = node.frames.pose_source
        assert src is not None and src.params.source == 'odometry' and node.settings.frame_id == 'odom'
        assert [name for name, _ in node.get_subscriber_names_and_types_by_node(node.get_name(), '/')
                if name == '/auv/odom'] == ['/auv/odom']
        assert 'rig_pose' in {t.key for t in node.output_pubs}
        msg = Odometry()
        msg.header.stamp.sec, msg.header.frame_id, msg.child_frame_id = 12, 'odom', 'rig'
        msg.pose.pose.orientation.w = 1.0
        node.on_odometry(msg)
        assert src.newest_ns == 12_000_000_000
        msg.header.frame_id = 'map'
        node.on_odometry(msg)  # another frame's odometry: one line, the node goes on
        assert node.stats.pose_problems == 1 and "header.frame_id 'map'" in node.log_lines[-1]
        pipeline = node.pipeline
        assert node.set_parameters([Parameter('pose.max_age', value=0.3)])[0].successful
        assert src.params.buffer.max_age_s == 0.3 and node.pipeline is pipeline  # applied at once
        assert node.set_parameters([Parameter('world_frame_id', value='map')])[0].successful
        assert src.params.world_frame_id == 'map' and node.pipeline is not pipeline and src.epoch == 1
        assert node.settings.frame_id == 'map'
        bad = node.set_parameters([Parameter('world_frame_id', value='rig')])[0]
        assert not bad.successful and 'must differ from frame_id' in bad.reason
        assert node.set_parameters([Parameter('pose_source', value='imu')])[0].successful
        assert node.log_lines[-1] == 'pose_source: takes effect when the node restarts'
        assert node.frames.pose_source is src and src.params.source == 'odometry'
    finally:
        node.destroy_node()


def test_a_live_change_of_the_water_reaches_the_pressure_conversion(ctx_factory):
    """water.density and pressure_sensor_z rebuild the pipeline and convert the next reading: height =
    z_sensor + (p - p_atm) / (rho g), against that closed form (before, the frames kept the old constants)."""
    node = TriangulationNode(context=ctx_factory(['--params-file', str(PARAMS)]))
    try:
        reading = FluidPressure(fluid_pressure=101325.0 + 2942.0)
        node.on_pressure(reading)
        assert node.frames.surface_height == pytest.approx(2942.0 / (1000.0 * GRAVITY))
        assert node.set_parameters([Parameter('water.density', value=1500.0),
                                    Parameter('water.pressure_sensor_z', value=-1.0)])[0].successful
        node.on_pressure(reading)
        assert node.frames.surface_height == pytest.approx(-1.0 + 2942.0 / (1500.0 * GRAVITY))
        pipeline = node.pipeline  # a camera's topic needs new subscriptions: applied at the next start
        assert node.set_parameters([Parameter('left.image_topic', value='/other/left')])[0].successful
        assert node.pipeline is pipeline
        assert node.log_lines[-1] == 'left.image_topic: takes effect when the node restarts'
    finally:
        node.destroy_node()


def test_every_parameter_is_declared_with_the_tables_type_range_and_default(ctx_factory):
    node = TriangulationNode(context=ctx_factory(['--params-file', str(PARAMS)]))
    try:
        cameras = ['left', 'right']
        names = parameter_names(cameras)
        declared = set(node.get_parameters_by_prefix(''))
        # nothing declared beyond the table but rclpy's own parameters
        assert {n for n in declared if not is_ros_parameter(n)} == set(names)
        file_values = read_parameter_file(PARAMS)
        for name in names:
            entry = describe(name, cameras)
            d = node.describe_parameter(name)
            assert d.type == ROS_TYPES[entry.kind].value and d.read_only == entry.read_only, name
            assert d.description.startswith(entry.description), name
            if entry.low is not None and entry.kind is Kind.DOUBLE:
                r = d.floating_point_range[0]
                assert (r.from_value, r.to_value) == (entry.low, entry.high), name
            elif entry.low is not None:
                r = d.integer_range[0]
                assert (r.from_value, r.to_value, r.step) == (entry.low, entry.high, 1), name
            else:
                assert not d.floating_point_range and not d.integer_range, name
            expected = file_values.get(name, entry.default_for(name.partition('.')[0]))
            if expected is None:  # no default and not in the file (a camera's distortion.shape): declared, unset
                assert node.describe_parameter(name).type == ROS_TYPES[entry.kind].value, name
                continue
            value = node.get_parameter(name).value
            if expected is not None:
                assert list(value) == expected if isinstance(expected, list) else value == expected, name
        assert node.describe_parameter('max_tracks').integer_range[0].to_value == 5000
        assert node.describe_parameter('water.index').floating_point_range[0].to_value == 2.0
    finally:
        node.destroy_node()


def test_an_unknown_override_stops_the_node_with_the_settings_wording(tmp_path, ctx_factory):
    path = _bad_file(tmp_path, 'surface_height:', 'surface_hieght:')
    expected = ('parameter water.surface_hieght is not a parameter of wavy_triangulation '
                '(did you mean water.surface_height?)')
    with pytest.raises(ParameterError) as err:
        TriangulationNode(context=ctx_factory(['--params-file', str(path)]))
    assert str(err.value) == expected
    with pytest.raises(ParameterError, match=r'parameter max_trakcs is not a parameter .*did you mean max_tracks\?'):
        TriangulationNode(context=ctx_factory(['--params-file', str(PARAMS), '-p', 'max_trakcs:=10']))
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    out = subprocess.run([sys.executable, '-m', 'wavy_triangulation.ros.node', '--ros-args', '--params-file', str(path)],
                         env=env, capture_output=True, text=True, timeout=60)
    lines = [ln for ln in (out.stdout + out.stderr).splitlines() if ln.strip()]
    assert out.returncode == 2 and len(lines) == 1 and lines[0].endswith(expected), out
    assert 'Traceback' not in out.stderr


def test_rclpys_own_parameters_may_be_set(ctx_factory):
    node = TriangulationNode(context=ctx_factory(['--params-file', str(PARAMS), '-p', 'use_sim_time:=true']))
    try:
        assert node.get_parameter('use_sim_time').value is True
    finally:
        node.destroy_node()

"""A second node instance, or another publisher of the node's outputs, is warned about (issue 13.7).

One node runs in this process (its warnings are read from ``log_lines``), the second one is
``wavy-triangulation run`` in a subprocess (its output is read after Ctrl-C): both must say
that another node has their name, once (the warning repeats at most every minute). Then a
plain node publishing on /wavy_triangulation/points under another name is named.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

DOMAIN = 20 + (os.getpid() + 17) % 70
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
from wavy_triangulation.ros.dds_profile import apply_profile  # noqa: E402
apply_profile()  # as run does: before any participant exists in this process

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from wavy_triangulation.outputs.topics import POINTS  # noqa: E402
from wavy_triangulation.ros.node import TriangulationNode  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
PARAMS = REPO / 'config' / 'pool_rig.yaml'
DUPLICATE = 'another node named /triangulation_node'


def _graph_lines(node: TriangulationNode) -> list[str]:
    return [line for line in node.log_lines if line.startswith('another ')]


def _wait_for(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return predicate()


def test_two_instances_and_a_foreign_publisher_are_warned():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN, args=['test', '--ros-args', '--params-file', str(PARAMS)])
    node = TriangulationNode(context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    other = None
    try:
        time.sleep(4.5)  # two graph checks alone: nothing to say
        assert _graph_lines(node) == []
        env = {**os.environ, 'PYTHONPATH': str(REPO), 'ROS_DOMAIN_ID': str(DOMAIN)}  # other test modules set theirs
        other = subprocess.Popen([sys.executable, '-m', 'wavy_triangulation.cli', 'run', '--params', str(PARAMS)],
                                 cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        assert _wait_for(lambda: any(DUPLICATE in line for line in _graph_lines(node)), 30.0), \
            f'no warning about the second instance: {list(node.log_lines)}'
        time.sleep(5.0)  # more graph checks on both sides: the warning is not repeated
        assert sum(DUPLICATE in line for line in _graph_lines(node)) == 1, _graph_lines(node)
    finally:
        if other is not None:
            other.send_signal(signal.SIGINT)
            out, _ = other.communicate(timeout=20)
    assert sum(DUPLICATE in line for line in out.splitlines()) == 1, out
    assert 'Traceback' not in out

    impostor = Node('impostor', context=ctx)
    executor.add_node(impostor)
    impostor.create_publisher(PointCloud2, POINTS.name, 10)
    try:
        foreign = f'another publisher on {POINTS.bag_name}: /impostor'
        assert _wait_for(lambda: any(line.startswith(foreign) for line in _graph_lines(node)), 15.0), \
            _graph_lines(node)
    finally:
        executor.shutdown()
        node.destroy_node()
        impostor.destroy_node()
        rclpy.try_shutdown(context=ctx)
        spinner.join(timeout=2.0)

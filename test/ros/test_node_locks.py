"""The node's two locks never wait for each other: a parameter change while the worker is inside the
pipeline with a frame it skips (a duplicate stamp) returns, and the frame is counted as skipped.

Before the fix the worker took ``_lock`` (to count the skip) while holding ``_pipeline_lock``, and
``_on_set_parameters`` took them the other way round: both waited forever and the node published
nothing again."""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path

DOMAIN = 100 + (os.getpid() + 83) % 100
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from wavy_triangulation.frames import StereoFrame  # noqa: E402
from wavy_triangulation.pipeline import FrameEstimates  # noqa: E402
from wavy_triangulation.ros.node import TriangulationNode  # noqa: E402

PARAMS = Path(__file__).resolve().parents[2] / 'config' / 'pool_rig.yaml'


def test_a_parameter_change_while_the_worker_skips_a_frame_does_not_deadlock() -> None:
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN, args=['test', '--ros-args', '--params-file', str(PARAMS)])
    node = TriangulationNode(context=ctx)
    inside, done = threading.Event(), threading.Event()

    def slow_skip(frame: StereoFrame, lookahead: StereoFrame | None = None) -> FrameEstimates:
        inside.set()
        time.sleep(0.5)  # the worker holds _pipeline_lock meanwhile
        est = FrameEstimates.empty(frame.stamp_ns)
        est.measured, est.skipped = False, True
        return est

    try:
        node.pipeline.process = slow_skip
        with node._lock:
            node._pending.append(StereoFrame([1, 2], [None, None], {}, None))
            node._wake.notify()
        assert inside.wait(5.0)

        def change() -> None:
            node._on_set_parameters([Parameter('warn_period', value=2.0)])  # what `ros2 param set` runs
            done.set()

        threading.Thread(target=change, daemon=True).start()
        assert done.wait(5.0), 'the parameter change and the worker wait for each other'
        assert node.wait_idle(5.0)
        assert node.stats.frames_skipped == 1 and node.stats.frames_processed == 0
    finally:
        if done.is_set():  # deadlocked, destroy_node would wait forever too: leave it to the process exit
            node.destroy_node()
            rclpy.shutdown(context=ctx)

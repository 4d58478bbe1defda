"""The output topics: one table for the live node, the replay's output bag and the report.

Each output has a ``key``, a ``name`` as the node publishes it -- relative to the node's
namespace (``wavy_triangulation/points``: under ``-r __ns:=/rig1`` it is
``/rig1/wavy_triangulation/points``), except ``/diagnostics``, which is absolute because every
diagnostics aggregator listens there -- its message type and what it carries. A replay writes
every output under :attr:`OutputTopic.bag_name`, the name a node in the root namespace
publishes (``/wavy_triangulation/points``), so a recording of a live node and a replay's bag
read alike.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class OutputTopic:
    """One output: ``key``, ``name`` (relative to the node's namespace, or absolute when it starts
    with '/'), ``msgtype`` (``pkg/msg/Type``) and a one-line ``description``."""

    key: str
    name: str
    msgtype: str
    description: str

    @property
    def bag_name(self) -> str:
        """The topic's name in a replay's output bag (the node's name in the root namespace)."""
        return self.name if self.name.startswith('/') else '/' + self.name


POINTS = OutputTopic(
    'points', 'wavy_triangulation/points', 'sensor_msgs/msg/PointCloud2',
    'one point per published track: float32 x y z x_min x_max y_min y_max z_min z_max, uint32 n_frames id')
BOXES = OutputTopic(
    'boxes', 'wavy_triangulation/boxes', 'visualization_msgs/msg/MarkerArray',
    'DELETEALL, then one CUBE per published track: its uncertainty box, green (small) to red (box_color_scale)')
TRACK_PIXELS = OutputTopic(
    'track_pixels', 'wavy_triangulation/track_pixels', 'sensor_msgs/msg/PointCloud2',
    'every live track (published or not): uint32 id, float32 u0 v0 u1 v1 (its pixels in views 0 and 1)')
RIG_POSE = OutputTopic(
    'rig_pose', 'wavy_triangulation/rig_pose', 'geometry_msgs/msg/PoseStamped',
    "with a pose source, each frame that had a pose: the rig body frame's pose in the world frame "
    "(header.frame_id world_frame_id, the frame's stamp)")
DIAGNOSTICS = OutputTopic(
    'diagnostics', '/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray',
    'one status: the node\'s rate, tracks alive, latency, drops and errors; in a replay the pipeline\'s per frame')

OUTPUT_TOPICS: tuple[OutputTopic, ...] = (POINTS, BOXES, TRACK_PIXELS, RIG_POSE, DIAGNOSTICS)
"""Every output, in the order a frame's outputs are published and written."""

# keys of a replay output bag's metadata.yaml custom_data: what the output was made from (report shows them)
INPUT_BAG_KEY, PARAMS_KEY = 'wavy_triangulation.input_bag', 'wavy_triangulation.params'


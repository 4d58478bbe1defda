"""The output topic table: relative names under the node's namespace, absolute bag names, known types."""
from __future__ import annotations

import re

from wavy_triangulation.outputs.topics import BOXES, DIAGNOSTICS, OUTPUT_TOPICS, POINTS, RIG_POSE, TRACK_PIXELS
from wavy_triangulation.outputs.typestore import TYPESTORE

# a ROS 2 topic name (design article "Topic and Service name mapping"): tokens of [A-Za-z0-9_], not
# starting with a digit, separated by '/', optionally absolute
_TOPIC = re.compile(r'/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*')


def test_names_are_relative_except_diagnostics_and_the_bag_names_are_the_root_namespaces() -> None:
    assert [t.name for t in OUTPUT_TOPICS] == ['wavy_triangulation/points', 'wavy_triangulation/boxes',
                                               'wavy_triangulation/track_pixels', 'wavy_triangulation/rig_pose',
                                               '/diagnostics']
    assert [t.bag_name for t in OUTPUT_TOPICS] == ['/wavy_triangulation/points', '/wavy_triangulation/boxes',
                                                   '/wavy_triangulation/track_pixels', '/wavy_triangulation/rig_pose',
                                                   '/diagnostics']
    assert all(_TOPIC.fullmatch(t.name) and _TOPIC.fullmatch(t.bag_name) for t in OUTPUT_TOPICS)


def test_keys_are_unique_and_every_type_is_in_the_typestore() -> None:
    assert len({t.key for t in OUTPUT_TOPICS}) == len({t.name for t in OUTPUT_TOPICS}) == len(OUTPUT_TOPICS)
    assert (POINTS.msgtype, BOXES.msgtype, TRACK_PIXELS.msgtype, RIG_POSE.msgtype, DIAGNOSTICS.msgtype) == (
        'sensor_msgs/msg/PointCloud2', 'visualization_msgs/msg/MarkerArray', 'sensor_msgs/msg/PointCloud2',
        'geometry_msgs/msg/PoseStamped', 'diagnostic_msgs/msg/DiagnosticArray')
    assert all(t.msgtype in TYPESTORE.types and t.description for t in OUTPUT_TOPICS)

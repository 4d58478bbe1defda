"""Topic names checked without ROS, against rclpy's own checks as the truth."""
from __future__ import annotations

import random

import pytest

rclpy_names = pytest.importorskip('rclpy.validate_topic_name')
from rclpy.exceptions import InvalidTopicNameException  # noqa: E402
from rclpy.expand_topic_name import expand_topic_name  # noqa: E402
from rclpy.validate_full_topic_name import validate_full_topic_name  # noqa: E402

from wavy_triangulation.settings.topic_name import rcl_topic_name_problem, topic_name_problem  # noqa: E402

NAMES = ['/stereo/left/image_raw', 'image', '~/image', '~', '/a_b/c1', '{node}/x', '/x/{node}', '_a', 'a__b',
         '', '/', 'a/', 'a b', 'a-b', 'caf\u00e9', '1a', '/a/1b', 'a~', '/~', '~a', '~ab', '~{node}', '{a', 'a}',
         '{1a}', '{a/b}', '{~}', '{a{b}}', 'a/{', '/a//b', '~//a', '//a', '{a}', '{}', 'a{b}c', 'a' * 300,
         '/x' + 'y' * 250]


def _rcl(name: str) -> str | None:
    """rclpy's validate_topic_name: None or its reason."""
    try:
        rclpy_names.validate_topic_name(name)
    except InvalidTopicNameException as exc:
        return str(exc).splitlines()[0].removeprefix('Invalid topic name: ').rstrip(':')
    return None


def _usable(name: str) -> bool:
    """rclpy's validation, then the expansion and full-name check a node at the root makes."""
    if _rcl(name) is not None:
        return False
    try:
        validate_full_topic_name(expand_topic_name(name, 'triangulation_node', '/'))
    except (InvalidTopicNameException, ValueError):
        return False
    return True


@pytest.mark.parametrize('name', NAMES)
def test_a_name_is_refused_as_rclpy_refuses_it(name: str) -> None:
    assert rcl_topic_name_problem(name) == _rcl(name)
    assert (topic_name_problem(name) is None) == _usable(name), topic_name_problem(name)


def test_random_names_agree_with_rclpy() -> None:
    rng = random.Random(14)
    alphabet = 'a1_/~{}- .\u00e9'
    refused = 0
    for _ in range(20_000):
        name = ''.join(rng.choice(alphabet) for _ in range(rng.randint(0, 9)))
        assert rcl_topic_name_problem(name) == _rcl(name), name
        assert (topic_name_problem(name) is None) == _usable(name), name
        refused += _rcl(name) is not None
    assert 1000 < refused < 19_900  # both kinds were tried

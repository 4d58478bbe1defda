"""Start-up and periodic checks of the ROS graph: is this node alone with its name and its topics?

Two instances of the node (a second ``run`` forgotten in another shell, a launch file started
twice) publish two track sets with overlapping ids on one topic under one node name, and a
consumer cannot tell them apart. :class:`GraphWatch` looks at the graph every ``period``
seconds (discovery takes a moment, and the other may start later) and warns, one line per
finding, again at most every ``repeat_s`` while it lasts: another node with this node's full
name, another publisher on one of its output topics.
"""
from __future__ import annotations

import time
from collections.abc import Callable, MutableSequence, Sequence
from dataclasses import dataclass, field
from typing import Any

CHECK_PERIOD_S = 2.0
REPEAT_S = 60.0


@dataclass(frozen=True)
class GraphFinding:
    """One problem in the graph: ``key`` identifies it for rate limiting, ``text`` is the line."""

    key: str
    text: str


def full_name(name: str, namespace: str) -> str:
    return namespace.rstrip('/') + '/' + name


def find_problems(node: Any, topics: Sequence[str]) -> list[GraphFinding]:
    """Another node with ``node``'s full name; publishers of ``topics`` that are not ``node``'s.

    ``node`` is an rclpy Node (only its graph queries are used)."""
    me = (node.get_name(), node.get_namespace())
    found: list[GraphFinding] = []
    twins = sum(1 for n, ns in node.get_node_names_and_namespaces() if (n, ns) == me) - 1
    if twins > 0:
        found.append(GraphFinding(
            'name', f'another node named {full_name(*me)} is running ({twins + 1} in the graph): two instances '
            'publish interleaved track sets with overlapping ids; stop one, or give each its own name '
            '(--ros-args -r __node:=NAME) and topics'))
    for topic in topics:
        infos = node.get_publishers_info_by_topic(topic)
        mine = sum(1 for i in infos if (i.node_name, i.node_namespace) == me)
        others = sorted({full_name(i.node_name, i.node_namespace) for i in infos
                         if (i.node_name, i.node_namespace) != me})
        if mine > 1 and twins <= 0:  # a second publisher under our own name, not told by the node names
            others.append(full_name(*me))
        if others:
            found.append(GraphFinding(
                'publisher:' + topic, f'another publisher on {topic}: {", ".join(others)}; its messages '
                f'interleave with this node\'s (remap one of them: -r {topic}:=NEW_TOPIC)'))
    return found


@dataclass
class GraphWatch:
    """Periodic :func:`find_problems`, each finding logged through ``warn`` at most every ``repeat_s``."""

    node: Any
    topics: Sequence[str]
    warn: Callable[[str], None]
    repeat_s: float = REPEAT_S
    _last: dict[str, float] = field(default_factory=dict)

    def check(self) -> list[str]:
        """Look at the graph now; returns (and logs) the lines that are due."""
        try:
            found = find_problems(self.node, self.topics)
        except Exception:  # noqa: BLE001 - the graph is gone (shutting down): nothing to report
            return []
        now, lines = time.monotonic(), []
        for finding in found:
            if now - self._last.get(finding.key, -1e18) >= self.repeat_s:
                self._last[finding.key] = now
                lines.append(finding.text)
                self.warn(finding.text)
        current = {f.key for f in found}
        for key in [k for k in self._last if k not in current]:
            del self._last[key]  # resolved: a later recurrence is reported at once
        return lines


def watch(node: Any, topics: Sequence[str], log_lines: MutableSequence[str] | None = None,
          period_s: float = CHECK_PERIOD_S) -> GraphWatch:
    """Start a :class:`GraphWatch` on ``node`` (a timer every ``period_s``) and return it.

    Findings go to the node's logger as warnings, and to ``log_lines`` if given."""
    def warn(line: str) -> None:
        if log_lines is not None:
            log_lines.append(line)
        node.get_logger().warning(line)

    graph = GraphWatch(node, topics, warn)
    node.create_timer(period_s, graph.check)
    return graph

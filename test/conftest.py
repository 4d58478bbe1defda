"""Shared test fixtures: paths to the repository, its bags and the shared external data.

The third-party test data (rosbag2's own bags, real through-water video, refractive data sets,
OpenCV's stereo samples) is read in place from ``../shared/external`` beside the checkout, or
from the directory named by ``WAVY_TRIANGULATION_EXTERNAL``; its README there gives each item's
source and licence. Without it those tests skip, and the run ends with one line per reason
saying how many skipped and why (:func:`pytest_terminal_summary`).
"""
from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXTERNAL = Path(os.environ.get('WAVY_TRIANGULATION_EXTERNAL') or REPO.parent / 'shared' / 'external')
EXTERNAL_ABSENT = (f'third-party test data not found at {EXTERNAL} (../shared/external beside the checkout, '
                   'or WAVY_TRIANGULATION_EXTERNAL; README: "Test data")')


@pytest.fixture
def repo() -> Path:
    return REPO


@pytest.fixture
def external() -> Path:
    if not EXTERNAL.is_dir():
        pytest.skip(EXTERNAL_ABSENT)
    return EXTERNAL


def skip_reason(report: pytest.TestReport) -> str:
    """The reason of a skipped test's report, the external-data ones as one group."""
    longrepr = report.longrepr
    reason = longrepr[2] if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)
    reason = str(reason).removeprefix('Skipped: ')
    if str(EXTERNAL) in reason or 'shared/external' in reason:
        return EXTERNAL_ABSENT
    return reason


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """One line per skip reason: '<n> skipped: <reason>' (a silent skip hides missing test data)."""
    reasons = Counter(skip_reason(r) for r in terminalreporter.stats.get('skipped', []))
    for reason, count in reasons.most_common():
        terminalreporter.write_line(f'{count} skipped: {reason}')


# Modules that stand ROS participants up (nodes, players, `run`): one xdist group, run one after another
# in one worker, so no two of them share the DDS graph at once whatever their domain ids. Every other
# module is a group of its own (its module fixtures are built once, in one worker).
ROS_MODULES = ('test/ros/', 'test/settings/test_readers.py', 'test/test_parameter_file_limits.py',
               'test/test_readme.py')


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Each test's xdist group (``-n``/``--dist loadgroup`` in setup.cfg): its module, or 'ros'."""
    for item in items:
        module = item.nodeid.split('::', 1)[0]
        group = 'ros' if module.startswith(ROS_MODULES) else module
        item.add_marker(pytest.mark.xdist_group(group))

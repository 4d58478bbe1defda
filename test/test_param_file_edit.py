"""Parameters set in a parameter file's text: the YAML loads with the new values, and every
other line (comments, layout, number formats) is byte-identical."""
from __future__ import annotations

import difflib

import pytest
import yaml

from wavy_triangulation.param_file_edit import set_parameters
from wavy_triangulation.settings.parameter_file import flatten_parameters
from wavy_triangulation.errors import ParameterError

FILE = """\
# my rig: measured 2024-05-02   (a comment the user wrote)
triangulation_node:
  ros__parameters:
    frame_id: rig      # REP 103
    cameras: [left, right, third]
    left:
      image_topic: /stereo/left/image_raw
      distortion:
        model: gaussian   # or mixture
        covariance:       # a first guess, px^2
          - 4.0
          - 0.0
          - 0.0
          - 4.0
      housing:
        distances: [0.005, 0.008]   # 5 mm air gap, 8 mm acrylic
    right.distortion.covariance: [1.0e+00, 0, 0, 1]  # dotted, scientific notation
    right:
      image_topic: /stereo/right/image_raw
    third: {image_topic: /t}
    # trailing comment inside ros__parameters
other_node:
  ros__parameters:
    left.distortion.covariance: [9, 9, 9, 9]  # another node's: untouched
"""
NEW = {'left.distortion.covariance': [11.4875, -3.4135, -3.4135, 7.1186],
       'right.distortion.covariance': [9.7913, 0.2834, 0.2834, 8.2982],
       'third.distortion.covariance': [2.0, 0.5, 0.5, 3.0],
       'water.index': 1.34}


def _params(text: str, node: str) -> dict:
    return flatten_parameters(yaml.safe_load(text)[node]['ros__parameters'])


def test_values_set_and_every_other_line_kept() -> None:
    out = set_parameters(FILE, NEW, node='triangulation_node')
    assert _params(out, 'triangulation_node') == {**_params(FILE, 'triangulation_node'), **NEW}
    assert _params(out, 'other_node') == _params(FILE, 'other_node')
    diff = [d for d in difflib.ndiff(FILE.splitlines(), out.splitlines()) if d[:1] in '+-']
    removed = [d[2:] for d in diff if d.startswith('-')]
    added = [d[2:] for d in diff if d.startswith('+')]
    # only the lines that held the old values changed; nothing else, comments included
    assert removed == ['          - 4.0', '          - 0.0', '          - 0.0', '          - 4.0',
                       '    right.distortion.covariance: [1.0e+00, 0, 0, 1]  # dotted, scientific notation'], diff
    assert added == ['          [11.4875, -3.4135, -3.4135, 7.1186]',  # below its key's comment, as the list was
                     '    right.distortion.covariance: [9.7913, 0.2834, 0.2834, 8.2982]  # dotted, scientific notation',
                     # absent: added to the deepest block mapping on the path, at its indentation
                     '    third.distortion.covariance: [2.0, 0.5, 0.5, 3.0]', '    water.index: 1.34'], diff
    for line in FILE.splitlines():
        if '#' in line:
            assert line.split('#', 1)[1] in out, line  # every comment survives


def test_a_camera_without_distortion_gets_one_line_at_its_indentation() -> None:
    text = 'n:\n  ros__parameters:\n    left:\n      image_topic: /l   # raw\n      rpy: [0, 0, 0]\n    x: 1\n'
    out = set_parameters(text, {'left.distortion.covariance': [1.5, 0.0, 0.0, 2.5]})
    assert out == ('n:\n  ros__parameters:\n    left:\n      image_topic: /l   # raw\n      rpy: [0, 0, 0]\n'
                   '      distortion.covariance: [1.5, 0.0, 0.0, 2.5]\n    x: 1\n')


def test_crlf_and_a_missing_final_newline_are_kept() -> None:
    text = 'n:\r\n  ros__parameters:\r\n    a: 1  # one\r\n    b: [1, 2]'
    out = set_parameters(text, {'a': 2, 'c': [3.0]})
    assert out == 'n:\r\n  ros__parameters:\r\n    a: 2  # one\r\n    b: [1, 2]\r\n    c: [3.0]'
    assert yaml.safe_load(out)['n']['ros__parameters'] == {'a': 2, 'b': [1, 2], 'c': [3.0]}


def test_no_such_node_is_one_line() -> None:
    with pytest.raises(ParameterError, match="no ros__parameters for node 'x'"):
        set_parameters(FILE, {'a': 1}, node='x')


def test_the_block_is_found_as_every_reader_finds_it() -> None:
    # a key rcl matches in any namespace: learn-distortion writes where load_settings read
    text = FILE.replace('\ntriangulation_node:', '\n/**/triangulation_node:') if '\ntriangulation_node:' in FILE \
        else FILE.replace('triangulation_node:', '/**/triangulation_node:', 1)
    out = set_parameters(text, NEW, node='triangulation_node')
    assert _params(out, '/**/triangulation_node') == {**_params(text, '/**/triangulation_node'), **NEW}

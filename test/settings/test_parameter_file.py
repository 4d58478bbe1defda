"""Parameter files read into dotted names: errors naming the file, hostile files refused, node keys."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from wavy_triangulation.errors import ParameterError
from wavy_triangulation.settings.parameter_file import flatten_parameters, read_parameter_file


def test_parameter_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match='parameter file not found'):
        read_parameter_file(tmp_path / 'nope.yaml')
    with pytest.raises(ParameterError, match='is a directory'):
        read_parameter_file(tmp_path)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('a: [1, 2\n')
    with pytest.raises(ParameterError, match='not valid YAML'):
        read_parameter_file(bad)
    two = tmp_path / 'two.yaml'
    two.write_text(yaml.safe_dump({'a': {'ros__parameters': {}}, 'b': {'ros__parameters': {}}}))
    with pytest.raises(ParameterError, match='name one of'):
        read_parameter_file(two)
    empty = tmp_path / 'empty.yaml'
    empty.write_text('n:\n  ros__parameters:\n')
    with pytest.raises(ParameterError, match=r'n\.ros__parameters is not a mapping'):
        read_parameter_file(empty)


@pytest.mark.parametrize(('text', 'named'), [
    ('n:\n  ros__parameters:\n    a: &p [1.0, 2.0]\n    b: *p\n', r'anchor &p at n\.ros__parameters\.a'),
    ('n:\n  ros__parameters:\n    base: {x: 1}\n    c:\n      <<: {y: 2}\n', r'merge key << at n\.ros__parameters\.c'),
    ('n:\n  ros__parameters:\n    big: [' + ', '.join(['1'] * 10_001) + ']\n',
     r'list at n\.ros__parameters\.big has more than 10000'),
    ('n:\n  ros__parameters:\n    deep: ' + '[' * 70 + ']' * 70 + '\n', 'nested deeper'),
    ('# ' + 'x' * (1 << 20) + '\nn:\n  ros__parameters:\n    a: 1\n', 'larger than 1 MB'),
], ids=['list-alias', 'merge-key', 'long-list', 'deep', 'huge-file'])
def test_parameter_files_that_would_eat_the_machine_are_refused(tmp_path: Path, text: str, named: str) -> None:
    path = tmp_path / 'hostile.yaml'
    path.write_text(text)
    with pytest.raises(ParameterError, match=named) as err:
        read_parameter_file(path)
    assert str(path) in str(err.value) and '\n' not in str(err.value)


def test_limits_leave_ordinary_files_alone(tmp_path: Path) -> None:
    path = tmp_path / 'ok.yaml'
    path.write_text('n:\n  ros__parameters:\n    big: [' + ', '.join(['1'] * 10_000) + ']\n    "<<": 3\n')
    params = read_parameter_file(path)
    assert len(params['big']) == 10_000 and params['<<'] == 3


def test_flatten_refuses_a_shared_mapping_instead_of_expanding_it() -> None:
    leaf = {'x': 1, 'y': 2}
    assert flatten_parameters({'a': leaf, 'b': {'c': 3}}) == {'a.x': 1, 'a.y': 2, 'b.c': 3}
    with pytest.raises(ParameterError, match='appears twice'):
        flatten_parameters({'a': leaf, 'b': leaf})


def test_yaml_errors_and_non_utf8_are_one_line_naming_the_file(tmp_path: Path) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text('n:\n  ros__parameters:\n    a: [1, 2\n')
    with pytest.raises(ParameterError, match=r'not valid YAML .*line \d+') as err:
        read_parameter_file(bad)
    assert '\n' not in str(err.value)
    latin = tmp_path / 'latin.yaml'
    latin.write_bytes('n:\n  ros__parameters:\n    frame_id: caf\xe9\n'.encode('latin-1'))
    with pytest.raises(ParameterError, match='not UTF-8') as err:
        read_parameter_file(latin)
    assert str(latin) in str(err.value)


def test_a_namespaced_node_key_is_found_as_rcl_would_match_it(tmp_path: Path, repo: Path) -> None:
    # '/**/triangulation_node' (any namespace) or '/rig1/triangulation_node': the node's parameters
    base = (repo / 'config' / 'pool_rig.yaml').read_text()
    plain = read_parameter_file(repo / 'config' / 'pool_rig.yaml', node_name='triangulation_node')
    for key in ('/**/triangulation_node', '/rig1/triangulation_node'):
        f = tmp_path / 'p.yaml'
        f.write_text(base.replace('\ntriangulation_node:', f'\n{key}:'))
        assert read_parameter_file(f, node_name='triangulation_node') == plain


REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(('old', 'new', 'message'), [
    ('index: 1.333', 'index:', 'parameter water.index has no value'),
    ('position: [-0.1375, 0.0, 0.0]', 'position: [-0.1375, 0, 0]', 'parameter left.position mixes integers and '
     'decimals'),
])
def test_what_rcl_would_refuse_is_refused_by_every_reader(tmp_path: Path, old: str, new: str, message: str) -> None:
    """An empty value (before: silently the default) and a list of ints and floats (rcl: "Sequence should
    be of same type") are one ParameterError naming the parameter, for replay as for the node."""
    from wavy_triangulation.settings.settings import load_settings
    text = (REPO / 'config' / 'pool_rig.yaml').read_text()
    assert old in text
    path = tmp_path / 'p.yaml'
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ParameterError, match=message):
        load_settings(path)

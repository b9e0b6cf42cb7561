"""Finding and parsing .msg files (no ROS needed; the comparison with rosidl on every installed
.msg is in tests/wire/test_codec_from_msg.py)."""

from __future__ import annotations

import pytest

from maisac_ros.errors import MaisacInputError
from maisac_ros.resources import project_root
from maisac_ros.wire.definitions import MsgConstant, MsgDefinitions, MsgField, msg_dependencies, parse_msg


def test_parse_fields_arrays_defaults_constants():
    text = (
        '# a file comment\n'
        'std_msgs/Header header   # stamp\n'
        'Header other\n'
        'Part[] parts\n'
        'float64[3]  xyz\n'
        'int32[<=4] some [1, 2]\n'
        'string<=8 name "a b"\n'
        'string[<=2] names\n'
        'uint8 N_MAX = 7\n'
        'bool flag true\n'
        '\tuint32 count  5 # tab-indented\n'
    )
    d = parse_msg(text, 'demo_msgs/msg/Thing')
    assert d.msg_type == 'demo_msgs/msg/Thing'
    assert d.fields == (
        MsgField('header', 'std_msgs/msg/Header'),
        MsgField('other', 'std_msgs/msg/Header'),
        MsgField('parts', 'demo_msgs/msg/Part', 'sequence'),
        MsgField('xyz', 'float64', 'fixed', 3),
        MsgField('some', 'int32', 'sequence', 4, default='[1, 2]'),
        MsgField('name', 'string', string_bound=8, default='"a b"'),
        MsgField('names', 'string', 'sequence', 2),
        MsgField('flag', 'bool', default='true'),
        MsgField('count', 'uint32', default='5'),
    )
    assert d.constants == (MsgConstant('N_MAX', 'uint8', '7'),)
    assert d.field('xyz').is_message is False and d.field('parts').is_message
    with pytest.raises(KeyError, match='nope'):
        d.field('nope')
    assert msg_dependencies(text, 'demo_msgs') == ['std_msgs/Header', 'demo_msgs/Part']


def test_project_messages_found_in_the_checkout(tmp_path):
    """maisac_msgs not installed under the search paths: msg_defs/msg/ of the checkout."""
    defs = MsgDefinitions([tmp_path])
    text = (project_root() / 'msg_defs' / 'msg' / 'Observation.msg').read_text()
    assert defs.get('maisac_msgs/msg/Observation') == parse_msg(text, 'maisac_msgs/Observation')
    assert defs.get('maisac_msgs/Observation') is defs.get('maisac_msgs/msg/Observation')
    with pytest.raises(MaisacInputError, match='msg_defs'):
        defs.get('maisac_msgs/msg/Nothing')
    with pytest.raises(MaisacInputError, match='msg_type'):
        defs.get('std_msgs/msg/Header')  # only the search paths hold other packages


def test_search_paths_first_match_wins(tmp_path):
    first, second = tmp_path / 'a', tmp_path / 'b'
    for prefix, body in ((first, 'int8 a\n'), (second, 'int16 b\n')):
        (prefix / 'share' / 'p' / 'msg').mkdir(parents=True)
        (prefix / 'share' / 'p' / 'msg' / 'T.msg').write_text(body)
    assert [f.name for f in MsgDefinitions([first, second]).get('p/msg/T').fields] == ['a']
    assert [f.name for f in MsgDefinitions([second, first]).get('p/msg/T').fields] == ['b']


def test_definitions_from_a_bags_schema_text(tmp_path):
    """A ros2msg schema (a bag's: the type's text, then each dependency after a line of '=' and
    'MSG: pkg/Type') gives the definitions it holds, the installed ones for what it lacks."""
    from maisac_ros.wire.definitions import SEPARATOR, ros2msg_schema_text

    installed = MsgDefinitions()
    for name in ('Pulse', 'Observation', 'CpiStatus', 'Design'):
        text = ros2msg_schema_text(f'maisac_msgs/msg/{name}')
        defs = MsgDefinitions.from_schema(f'maisac_msgs/msg/{name}', text, search_paths=[tmp_path])
        for dep in [f'maisac_msgs/msg/{name}', 'std_msgs/msg/Header', 'builtin_interfaces/msg/Time']:
            assert defs.get(dep) == installed.get(dep), dep
    old = 'uint32 cpi\n' + SEPARATOR + '\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n'
    defs = MsgDefinitions.from_schema('maisac_msgs/msg/Old', 'std_msgs/Header header\n' + old)
    assert [f.name for f in defs.get('maisac_msgs/msg/Old').fields] == ['header', 'cpi']
    assert defs.get('builtin_interfaces/msg/Time') == installed.get('builtin_interfaces/msg/Time')  # not in it
    with pytest.raises(MaisacInputError):
        MsgDefinitions.from_schema('maisac_msgs/msg/Old', old, search_paths=[tmp_path]).get('pkg/msg/Missing')

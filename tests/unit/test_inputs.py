"""The shared input plumbing: YAML numbers as a user means them, atomic outputs, argument types."""

from __future__ import annotations

import argparse
import math
import os

import pytest
import yaml

from maisac_ros.commands import options
from maisac_ros.config import default_config_path, load_config
from maisac_ros.errors import MaisacInputError
from maisac_ros.storage.atomic import atomic_output, write_text_atomic
from maisac_ros.yamlio import dump_ros_params, load_yaml


# ------------------------------------------------------------------------------------ YAML
@pytest.mark.parametrize(
    'text,value',
    [
        ('1e-3', 1e-3),
        ('1E6', 1e6),
        ('-1.5e3', -1500.0),
        ('+2e+2', 200.0),
        ('-.5e2', -50.0),
        ('1.0e3', 1000.0),  # YAML 1.1 wants a signed exponent: a string there too
        ('1_000e-3', 1.0),
    ],
)
def test_exponent_floats_are_numbers(text, value):
    assert yaml.safe_load(text) == text  # what PyYAML (YAML 1.1) makes of it: the bug
    got = load_yaml(text)
    assert isinstance(got, float) and math.isclose(got, value, rel_tol=1e-15)


@pytest.mark.parametrize(
    'text,value',
    [
        ('1', 1),
        ('-7', -7),
        ('1.5', 1.5),
        ('yes', True),
        ("'1e-3'", '1e-3'),
        ('e3', 'e3'),
        ('1e', '1e'),
        ('x1e3', 'x1e3'),
    ],
)
def test_everything_else_loads_as_pyyaml_does(text, value):
    got = load_yaml(text)
    assert got == value and type(got) is type(value) and got == yaml.safe_load(text)


def test_ros_params_text_has_no_aliases():
    """A list handed to two nodes is written out twice: rcl refuses a params file with YAML
    aliases ("Will not support aliasing"), which yaml.safe_dump writes for a shared object."""
    shared = ['']
    params = {'channel': {'ros__parameters': {'x': shared}}, 'eve_paper': {'ros__parameters': {'x': shared}}}
    assert '*id' in yaml.safe_dump(params)  # what PyYAML writes by default
    text = dump_ros_params(params)
    assert '&' not in text and '*' not in text
    assert load_yaml(text) == params and list(load_yaml(text)) == ['channel', 'eve_paper']


def test_nested_values_and_config_overrides():
    assert load_yaml('{a: [1e-3, 2], b: {c: 5E2}}') == {'a': [0.001, 2], 'b': {'c': 500.0}}
    config = load_config(overrides={'optimizer.convergence_rtol': load_yaml('1e-3')})
    assert config.optimizer.convergence_rtol == 1e-3


def test_config_file_with_exponent_numbers(tmp_path):
    path = tmp_path / 'c.yaml'
    path.write_text(f'extends: {default_config_path()}\nscenario:\n  noise_power: 1e-3\n')
    assert load_config(path).scenario.noise_power == 1e-3


# ------------------------------------------------------------------------------------ atomic
def test_atomic_output_replaces_only_on_success(tmp_path):
    path = tmp_path / 'sub' / 'r.json'
    write_text_atomic(path, 'good')
    with pytest.raises(RuntimeError), atomic_output(path) as tmp:
        tmp.write_text('partial')
        assert tmp.parent == path.parent and tmp.suffix == '.json' and tmp != path
        raise RuntimeError('failed half way')
    assert path.read_text() == 'good'
    assert sorted(p.name for p in path.parent.iterdir()) == ['r.json']  # no temporary left
    write_text_atomic(path, 'better')
    assert path.read_text() == 'better'


def test_atomic_output_keeps_the_default_permissions(tmp_path):
    plain, atomic = tmp_path / 'plain.txt', tmp_path / 'atomic.txt'
    plain.write_text('x')
    write_text_atomic(atomic, 'x')
    assert os.stat(atomic).st_mode == os.stat(plain).st_mode


# ------------------------------------------------------------------------------- arg types
def _rejects(kind, text, *needles):
    with pytest.raises(argparse.ArgumentTypeError) as info:
        kind(text)
    message = str(info.value)
    assert message.startswith('must be ') and repr(text) in message, message
    for needle in needles:
        assert needle in message, message


@pytest.mark.parametrize('text', ['0', '-5', 'nan', '1.5', 'x', ''])
def test_positive_int(text):
    _rejects(options.positive_int, text, '>= 1')


def test_number_types():
    assert options.positive_int('3') == 3 and options.non_negative_int('0') == 0
    assert options.seed_int('0') == 0
    _rejects(options.seed_int, '-1', '[0, ')
    _rejects(options.seed_int, str(2**63), '[0, ')
    assert options.rho_value('100') == 100.0 and options.rho_value('1e-3') == 1e-3
    for text in ('0', '-1', '100.5', 'nan', 'inf', '-inf', 'abc'):
        _rejects(options.rho_value, text, '(0, 100]')
    assert options.non_negative_float('0') == 0.0
    _rejects(options.non_negative_float, '-0.1', '>= 0')
    _rejects(options.positive_float, '0', '> 0')
    _rejects(options.non_negative_float, 'nan', '>= 0')


def test_paths_are_absolute_against_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'in.txt').write_text('x')
    assert options.existing_file('in.txt') == tmp_path / 'in.txt'
    assert options.output_file('.npz')('sub/d.npz') == tmp_path / 'sub' / 'd.npz'
    assert not (tmp_path / 'sub').exists()  # checked, not made
    assert options.output_dir('o/p') == tmp_path / 'o' / 'p'
    assert options.shown(tmp_path / 'sub' / 'd.npz') == os.path.join('sub', 'd.npz')
    assert options.shown('/elsewhere/x') == '/elsewhere/x'


def test_bad_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'file').write_text('x')
    (tmp_path / 'folder').mkdir()
    _rejects(options.existing_file, 'missing', 'an existing file')
    _rejects(options.existing_file, 'folder', 'not a folder')
    _rejects(options.output_file('.npz'), 'd.png', '.npz')
    _rejects(options.output_file(), 'folder', 'not a folder')
    with pytest.raises(argparse.ArgumentTypeError, match='is a file, not a folder'):
        options.output_file('.npz')('file/d.npz')
    with pytest.raises(argparse.ArgumentTypeError, match='a folder, not a file'):
        options.output_dir('file')
    with pytest.raises(argparse.ArgumentTypeError, match='is a file, not a folder'):
        options.output_dir('file/deeper')


def test_unwritable_folder_is_refused(unwritable_dir):
    with pytest.raises(argparse.ArgumentTypeError, match='not writable'):
        options.output_file('.json')(str(unwritable_dir / 'x.json'))
    with pytest.raises(argparse.ArgumentTypeError, match='not writable'):
        options.output_dir(str(unwritable_dir / 'out'))
    with pytest.raises(MaisacInputError, match='not writable'):
        options.check_output_file(unwritable_dir / 'x.json', '--json')


def test_image_suffixes_are_matplotlibs():
    suffixes = options.image_suffixes()
    assert {'.png', '.pdf', '.svg'} <= set(suffixes)
    _rejects(options.image_file, 'maps.xyz', '.png')
    _rejects(options.image_file, 'maps', '.png')


def test_config_override_pairs():
    assert options.config_override('scenario.p_sen=1e-1') == ('scenario.p_sen', 0.1)
    assert options.config_override('a.b=[1, 2e3]') == ('a.b', [1, 2000.0])
    for bad, needle in (('scenario.p_sen', 'KEY=VALUE'), ('=3', 'KEY=VALUE'), ('a.b=[1', 'valid YAML')):
        with pytest.raises(argparse.ArgumentTypeError, match=needle):
            options.config_override(bad)
    assert options.parse_overrides(['a.b=1e3', ('c', 2)]) == {'a.b': 1000.0, 'c': 2}

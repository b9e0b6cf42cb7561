"""The test tiers (tests/helpers/tiers.py): every collected test is selected by exactly one of
``-m unit``, ``-m wire``, ``-m proc``, ``-m ros`` (pytest's own mark expressions, evaluated on
every test of the session before ``-m`` deselects), its folder's, none marked by hand; the marks
are the ones pyproject registers; and a unit test can import no ROS package and start no process."""

from __future__ import annotations

import importlib
import importlib.util
import multiprocessing
import os
import subprocess
import sys
import tomllib

import pytest
from _pytest.mark import MarkMatcher
from _pytest.mark.expression import Expression

from maisac_ros.resources import project_root
from tests.helpers.tiers import COLLECTED, GUARD, TIERS, TierViolation, file_ros_chain, tier_of

TESTS = project_root() / 'tests'


def test_every_test_is_in_exactly_one_tier_its_folders(request):
    collected = request.config.stash[COLLECTED]
    assert collected, 'the collection hook of tests/conftest.py did not run'
    selectors = {tier: Expression.compile(tier) for tier in TIERS}
    selected = {tier: set() for tier in TIERS}
    wrong = []
    for nodeid, (item, by_hand) in collected.items():
        tiers = [t for t, expr in selectors.items() if expr.evaluate(MarkMatcher.from_markers(item.iter_markers()))]
        for t in tiers:
            selected[t].add(nodeid)
        if tiers != [tier_of(item.path)] or by_hand:
            wrong.append(f'{nodeid}: selected by -m {tiers}, its folder is {tier_of(item.path)}, by hand {by_hand}')
    assert not wrong, '\n'.join(wrong[:20])
    # the four selections partition the session's tests
    assert sum(len(s) for s in selected.values()) == len(set().union(*selected.values())) == len(collected)


def test_a_folder_is_a_tier_and_anything_else_is_unit():
    assert tier_of(TESTS / 'ros' / 'test_nodes.py') == 'ros'
    assert tier_of(TESTS / 'wire' / 'test_msgs.py') == 'wire'
    assert tier_of(TESTS / 'proc' / 'deeper' / 'test_x.py') == 'proc'
    assert tier_of(TESTS / 'unit' / 'test_ddmap.py') == 'unit'
    assert tier_of(TESTS / 'test_new_at_the_top.py') == 'unit'  # a new file anywhere else: held to unit
    assert tier_of(TESTS / 'helpers' / 'test_like.py') == 'unit'


def test_the_marks_are_the_ones_pyproject_registers():
    ini = tomllib.loads((project_root() / 'pyproject.toml').read_text())['tool']['pytest']['ini_options']
    registered = dict(m.split(': ', 1) for m in ini['markers'])
    assert {t: registered[t] for t in TIERS} == TIERS
    assert '--strict-markers' in ini['addopts'].split()  # a misspelt mark is an error, not a new mark


@pytest.mark.parametrize('name', ['rclpy', 'rclpy.serialization', 'maisac_msgs.msg', 'std_msgs.msg', 'rosidl_parser'])
def test_a_unit_test_can_import_no_ros_package(name):
    with pytest.raises(ModuleNotFoundError, match='not importable in a unit test'):
        importlib.import_module(name)


def test_nor_a_project_module_that_loads_one():
    with pytest.raises(ModuleNotFoundError, match=r'maisac_ros.nodes.monitor \(line \d+\) -> '):
        importlib.import_module('maisac_ros.nodes.monitor')
    with pytest.raises(ImportError):  # `from maisac_ros.ros import qos`: the package's attribute is hidden too
        exec('from maisac_ros.ros import qos', {})
    assert importlib.util.find_spec('maisac_ros.nodes.monitor') is not None  # its file is there
    with pytest.raises(ModuleNotFoundError, match='not importable in a unit test'):
        importlib.import_module('maisac_ros.nodes.monitor')  # and a second try fails the same way
    importlib.import_module('maisac_ros.graph.supervisor')  # one that loads none: as usual


def test_a_unit_test_file_that_imports_one_is_named_with_the_chain(tmp_path):
    path = tmp_path / 'test_x.py'
    path.write_text('import numpy\n\n\ndef test_x():\n    from maisac_ros.ros.qos import PULSE_QOS\n')
    chain = file_ros_chain(path)
    assert chain is not None and chain[0] == 'test_x.py (line 5)' and chain[1].startswith('maisac_ros.ros.qos (line ')
    path.write_text('from maisac_ros.model.ddmap import dd_map\n')
    assert file_ros_chain(path) is None


def _refused(start) -> str:
    """What the guard said when ``start()`` tried to start a process (its violation, taken back so
    that this test, which provoked it, passes)."""
    with pytest.raises(TierViolation, match='starts no child process'):
        start()
    assert GUARD.violations, 'the guard recorded nothing'
    said = GUARD.violations.pop()
    assert not GUARD.violations
    return said


def test_a_unit_test_starts_no_process(tmp_path):
    said = _refused(lambda: subprocess.run([sys.executable, '-c', 'pass'], check=False))
    assert said.startswith(f'{os.environ["PYTEST_CURRENT_TEST"].split(" ")[0]} is a unit test')
    assert "started a child process (subprocess.Popen('" in said and said.endswith('tests/ros (a live graph)')
    assert 'os.system' in _refused(lambda: os.system('true'))
    assert 'os.fork' in _refused(os.fork)
    for method in ('fork', 'spawn', 'forkserver'):
        process = multiprocessing.get_context(method).Process(target=print)
        assert 'started a child process' in _refused(process.start), method

"""Fixtures shared by every tier, and the tiers: each test's mark comes from its folder
(tests/helpers/tiers.py says which and what each tier may use), applied here before ``-m``
selects, and each test is held to its tier while it runs."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import pytest

from tests.helpers.tiers import COLLECTED, GUARD, TIERS, file_ros_chain, tier_of, where_it_belongs

# The tests' own cache folder (design times the optimizer records, maisac_ros.storage.design_times):
# a test run neither reads nor writes the user's ~/.cache, and every process it starts inherits this.
os.environ['XDG_CACHE_HOME'] = tempfile.mkdtemp(prefix='maisac-test-cache-')
# matplotlib's font cache: kept in the project, so that its `fc-list` runs once, not every session
os.environ.setdefault('MPLCONFIGDIR', str(Path(__file__).resolve().parents[1] / '.pytest_cache' / 'matplotlib'))

_TIER = pytest.StashKey[str]()

#: How the suite shares both cores (``-n 2``, pyproject's ``--dist loadgroup``): each group's
#: tests run one after another on one xdist worker, in order, as when their tier runs alone - the
#: Dask clusters of ``proc`` start workers of their own, and a ROS module's graphs are timed against
#: the wall clock. The ROS tier is two groups, so that its two slowest modules (the faults injected
#: into real runs, the slow-host runs: about 40 % of its time) run beside the other ROS modules on
#: the other core, each module on its own ROS_DOMAIN_ID (tests/ros/conftest.py); the unit and wire
#: tests fill whichever worker is free. Without ``-n`` the marks do nothing.
_WORKER_GROUPS = {'proc': 'proc', 'ros': 'ros'}
_SECOND_ROS_GROUP = frozenset({'test_faults.py', 'test_busy.py'})


def _worker_group(tier: str, path: Path) -> str | None:
    """The xdist group of a test of ``tier`` in file ``path`` (None = any worker)."""
    if tier == 'ros' and path.name in _SECOND_ROS_GROUP:
        return 'ros_faults'
    return _WORKER_GROUPS.get(tier)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(session, config, items):
    """Each test gets the mark of its folder's tier (before -m deselects); every collected test,
    and the tier marks it had before (by hand: a tier mark comes from the folder only), are kept
    for tests/unit/test_tiers.py."""
    collected = config.stash.setdefault(COLLECTED, {})
    for item in items:
        tier = tier_of(item.path)
        by_hand = tuple(m.name for m in item.iter_markers() if m.name in TIERS)
        item.stash[_TIER] = tier
        item.add_marker(getattr(pytest.mark, tier))
        group = _worker_group(tier, item.path)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
        collected[item.nodeid] = (item, by_hand)


def pytest_collection_finish(session):
    """What a library does once per process with a child process is done before the first test
    that may start none: `platform.processor()` runs `uname -p` (host facts of `evaluate`,
    `reproduce`, `sweep`), matplotlib builds its font list with `fc-list`."""
    if any(item.stash.get(_TIER, None) in ('unit', 'wire') for item in session.items):
        import platform

        import matplotlib.font_manager  # noqa: F401

        platform.processor()


@contextlib.contextmanager
def _phase(item, when: str):
    """One phase of a test, held to its tier; a use its tier refuses fails the test."""
    tier = item.stash.get(_TIER, None) or tier_of(item.path)
    GUARD.violations.clear()
    if tier == 'unit' and when == 'setup':
        chain = file_ros_chain(item.path)
        if chain:
            pytest.fail(
                f'{item.nodeid} is a unit test ({TIERS["unit"]}) but its file imports a ROS package: '
                f'{" -> ".join(chain)}; it belongs in {where_it_belongs("a ROS package")}',
                pytrace=False,
            )
    with GUARD.holding(tier, item.nodeid):
        try:
            yield
        except BaseException:
            if GUARD.violations:
                pytest.fail('\n'.join(GUARD.violations), pytrace=False)
            raise
    if GUARD.violations:
        pytest.fail('\n'.join(GUARD.violations), pytrace=False)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    with _phase(item, 'setup'):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    with _phase(item, 'call'):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item, nextitem):
    with _phase(item, 'teardown'):
        return (yield)


def _can_create_in(folder: Path) -> bool:
    probe = folder / f'.probe-{os.getpid()}'
    try:
        probe.touch()
    except OSError:
        return False
    probe.unlink()
    return True


@pytest.fixture()
def unwritable_dir(tmp_path):
    """A folder in which files cannot be created: a mode-0500 folder, or for root (whom modes do
    not stop) /sys, which refuses new files to everyone. Skips if neither is unwritable here."""
    folder = tmp_path / 'read_only'
    folder.mkdir()
    folder.chmod(0o500)
    try:
        if not _can_create_in(folder):
            yield folder
        elif Path('/sys').is_dir() and not _can_create_in(Path('/sys')):
            yield Path('/sys')
        else:
            pytest.skip('no unwritable folder on this machine (root without a read-only /sys)')
    finally:
        folder.chmod(0o700)

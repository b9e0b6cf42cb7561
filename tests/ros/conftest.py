"""Fixtures for the ROS 2 side: every test here runs on loopback, its own ROS_DOMAIN_ID, and
logs into the project's .ros/log.

No skipping: if rclpy or maisac_msgs is missing (msg_defs not built), these tests must fail.
"""

from __future__ import annotations

import os

import pytest

from maisac_ros.graph.environment import apply_ros_environment, domain_id_for, ros_environment


def _session_domain_id() -> int:
    """The first ROS_DOMAIN_ID of this pytest process: MAISAC_TEST_DOMAIN_ID if set (e.g. in CI),
    else one derived from the pid, so parallel test runs on one machine stay apart. Under
    pytest-xdist both workers run ROS tests at once (tests/conftest.py), so each starts from the
    run's own (the controller's pid) plus half the domain range per worker: their modules' domains
    (one each, `module_domain`) never meet."""
    worker = os.environ.get('PYTEST_XDIST_WORKER', '')
    base = int(os.environ.get('MAISAC_TEST_DOMAIN_ID', domain_id_for(os.getppid() if worker else os.getpid())))
    index = int(worker[2:]) if worker.startswith('gw') and worker[2:].isdigit() else 0
    return domain_id_for(base + index * DOMAINS_PER_WORKER)


#: Domains a worker may use before it meets the next one's (more than the ROS test modules).
DOMAINS_PER_WORKER = 50
TEST_DOMAIN_ID = _session_domain_id()


@pytest.fixture(scope='session', autouse=True)
def ros_env() -> dict[str, str]:
    """Apply the project's ROS environment (plus a unique ROS_DOMAIN_ID) for the session.

    Returns the environment to hand to subprocesses. os.environ is restored afterwards.
    """
    saved = dict(os.environ)
    os.environ['ROS_DOMAIN_ID'] = str(TEST_DOMAIN_ID)
    apply_ros_environment()
    env = ros_environment()
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    try:
        yield env
    finally:
        os.environ.clear()
        os.environ.update(saved)


def pytest_collection_modifyitems(config, items):
    """Only tests marked ``timing_sensitive(reason=...)`` are retried (twice, pytest-rerunfailures):
    they race other processes on a shared 2-core machine (discovery, late joiners, back-pressure,
    wall-clock bounds), and the reason says which. A real fault fails all three runs; a test
    without the mark is never retried, so a race there shows."""
    for item in items:
        mark = item.get_closest_marker('timing_sensitive')
        if mark is None:
            continue
        if not mark.kwargs.get('reason'):
            raise pytest.UsageError(f'{item.nodeid}: timing_sensitive needs reason="why it is"')
        item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=2))


_MODULES_SEEN: list[str] = []


@pytest.fixture(scope='module', autouse=True)
def module_domain(request, ros_env) -> str:
    """A ROS_DOMAIN_ID of each test module's own (next after the session's), so processes a
    previous module left shutting down, or its transient-local samples, cannot reach this one.

    Autouse and module-scoped: set before any module fixture starts nodes. Restored afterwards.
    """
    _MODULES_SEEN.append(request.module.__name__)
    domain = str(domain_id_for(TEST_DOMAIN_ID + len(_MODULES_SEEN)))
    saved_env, saved_dict = os.environ.get('ROS_DOMAIN_ID'), ros_env.get('ROS_DOMAIN_ID')
    os.environ['ROS_DOMAIN_ID'] = ros_env['ROS_DOMAIN_ID'] = domain
    try:
        yield domain
    finally:
        os.environ['ROS_DOMAIN_ID'], ros_env['ROS_DOMAIN_ID'] = saved_env, saved_dict


@pytest.fixture
def rclpy_context():
    """An initialised rclpy Context of its own, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()

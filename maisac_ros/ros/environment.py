"""The one place that sets the project's ROS 2 environment (no rclpy import here).

Every rclpy process of the project (nodes, CLI, tests, launchers) must run with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: without it, Kilted multicasts DDS discovery out of
every network interface (``ROS_LOCALHOST_ONLY`` is ignored by Kilted). ``ROS_LOG_DIR`` keeps the
per-process log files inside the project instead of ``~/.ros/log``. The Fast DDS profile shortens
discovery of late joiners (≈ 3 s → < 1 s).

Values already set by the user always win. Call :func:`apply_ros_environment` before
``rclpy.init()`` in-process, or pass ``env=ros_environment()`` to a subprocess.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Mapping
from pathlib import Path

from maisac_ros.resources import project_root, shipped_config

FASTDDS_PROFILE_NAME = 'fastdds_fast_discovery.xml'

#: ROS_DOMAIN_ID values handed out by :func:`domain_id_for` (0 is the ROS default: avoided).
DOMAIN_ID_MIN = 1
DOMAIN_ID_MAX = 101


def fastdds_profile_path() -> Path | None:
    """Path of the project's Fast DDS profile (checkout or installed share), or None."""
    return shipped_config(FASTDDS_PROFILE_NAME)


def ros_defaults() -> dict[str, str]:
    """The project's default ROS environment variables."""
    defaults = {
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'ROS_LOG_DIR': str(project_root() / '.ros' / 'log'),
    }
    profile = fastdds_profile_path()
    if profile is not None:
        defaults['FASTDDS_DEFAULT_PROFILES_FILE'] = str(profile)
    return defaults


def ros_environment(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """Return a copy of ``env`` (default ``os.environ``) with the project's ROS defaults added.

    Values already present in ``env`` are kept (user overrides win).
    """
    out = dict(os.environ if env is None else env)
    for key, value in ros_defaults().items():
        out.setdefault(key, value)
    return out


def apply_ros_environment() -> dict[str, str]:
    """Set the project's ROS defaults on ``os.environ`` (setdefault) and create the log dir.

    Must run before ``rclpy.init()``. Returns the variables now in force.
    """
    for key, value in ros_defaults().items():
        os.environ.setdefault(key, value)
    Path(os.environ['ROS_LOG_DIR']).mkdir(parents=True, exist_ok=True)
    return {key: os.environ[key] for key in ros_defaults()}


#: Scheduling policy of node processes: ``batch`` (default) or ``other`` (Linux's normal policy).
SCHED_POLICY_ENV = 'MAISAC_SCHED_POLICY'


def prepare_node_process() -> dict[str, str]:
    """Entry of every node process: :func:`apply_ros_environment`, then the scheduling policy.

    Node processes run ``SCHED_BATCH`` unless ``MAISAC_SCHED_POLICY=other``: every DDS write wakes
    the reader's threads, and under the normal policy a woken reader preempts the writer in the
    middle of its burst of per-pulse messages, so each message costs two context switches. A batch
    thread is not preempted by wake-ups and the readers take the burst in one go (the gain is in
    docs/ros.md, Performance). Any process may select it (no privilege). Set here before rclpy
    starts its threads (they inherit it), and on the threads already running (numpy's BLAS pool).
    """
    env = apply_ros_environment()
    policy = os.environ.get(SCHED_POLICY_ENV, 'batch')
    if policy not in ('batch', 'other'):
        print(
            f'{SCHED_POLICY_ENV}: must be batch or other, got {policy!r}; keeping the default policy', file=sys.stderr
        )
    elif policy == 'batch' and hasattr(os, 'SCHED_BATCH'):
        try:
            threads = [int(t) for t in os.listdir('/proc/self/task')]
        except OSError:
            threads = [0]
        for tid in threads:
            with contextlib.suppress(OSError):  # e.g. a sandbox without the syscall: run as is
                os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0))
    return env


def domain_id_for(token: int) -> int:
    """Map an integer (e.g. a pid) to a ROS_DOMAIN_ID in ``DOMAIN_ID_MIN..DOMAIN_ID_MAX``."""
    span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
    return DOMAIN_ID_MIN + int(token) % span

"""The proc tier (tests/helpers/tiers.py): its tests start child processes, none of which can be a
ROS node: they get an RMW_IMPLEMENTATION that names no middleware, so rclpy.init fails there."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.helpers.tiers import PROC_RMW


def test_a_child_process_runs():
    r = subprocess.run([sys.executable, '-c', 'print(6 * 7)'], capture_output=True, text=True, timeout=60)
    assert (r.returncode, r.stdout) == (0, '42\n')


def test_but_no_ros_node_starts_in_it():
    assert os.environ['RMW_IMPLEMENTATION'] == PROC_RMW
    code = 'import rclpy\nrclpy.init()\nprint("a node could start")'
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and 'a node could start' not in r.stdout
    assert PROC_RMW in r.stderr, r.stderr[-2000:]

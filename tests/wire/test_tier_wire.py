"""The wire tier (tests/helpers/tiers.py): its tests have the ROS message packages and
rclpy.serialization, but start no DDS participant (rclpy.init is refused) and no child process."""

from __future__ import annotations

import subprocess
import sys

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String

from tests.helpers.tiers import GUARD, TierViolation


def _taken_back() -> str:
    """The violation the test provoked, taken back so that it passes."""
    assert len(GUARD.violations) == 1, GUARD.violations
    return GUARD.violations.pop()


def test_a_wire_test_serialises_messages():
    assert deserialize_message(serialize_message(String(data='x')), String).data == 'x'


def test_but_starts_no_node():
    import rclpy
    from rclpy.context import Context

    with pytest.raises(TierViolation, match='starts no ROS node'):
        rclpy.init(context=Context())
    said = _taken_back()
    assert ' is a wire test ' in said and 'but called rclpy.init' in said and said.endswith('tests/ros (a live graph)')


def test_nor_a_process():
    with pytest.raises(TierViolation, match='starts no child process'):
        subprocess.run([sys.executable, '-c', 'pass'], check=False)
    assert 'started a child process' in _taken_back()

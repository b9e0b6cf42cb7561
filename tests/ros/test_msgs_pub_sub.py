"""maisac_msgs over DDS: two processes exchange Pulse messages over loopback, a latched Design
reaches a late subscriber, and the project's ROS environment is the session's. (The messages' CDR
round trips and wire/values.py's checks: tests/wire/test_msgs.py.)"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from maisac_msgs import msg as M

from maisac_ros.resources import project_root
from maisac_ros.ros import convert
from maisac_ros.ros.qos import DESIGN_QOS, PULSE_QOS
from maisac_ros.wire import values
from tests.helpers.messages import N_TX, RNG_SEED, build, complex_values


def test_session_environment_applied(ros_env):
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 1 <= int(os.environ['ROS_DOMAIN_ID']) <= 101
    assert Path(os.environ['ROS_LOG_DIR']).is_dir()
    assert ros_env['ROS_DOMAIN_ID'] == os.environ['ROS_DOMAIN_ID']


def test_in_process_pub_sub_design_latched(rclpy_context):
    """DESIGN_QOS is latched: a subscriber created after publishing still gets the design."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    node = rclpy.create_node('design_latch_test', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        pub = node.create_publisher(M.Design, 'design', DESIGN_QOS)
        sent = build('Design', np.random.default_rng(3))
        pub.publish(sent)
        got = []
        node.create_subscription(M.Design, 'design', got.append, DESIGN_QOS)
        deadline = time.monotonic() + 10
        while not got and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert got and got[0] == sent
    finally:
        executor.shutdown()
        node.destroy_node()


SUBSCRIBER = r"""
import json, os, sys, time
import rclpy
from maisac_msgs.msg import Pulse
from maisac_ros.wire.values import complex_from_msg
from maisac_ros.ros.qos import PULSE_QOS

n_expected, topic, timeout_s = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
rclpy.init()
node = rclpy.create_node('pulse_listener')
got = []

def on_pulse(msg):
    x = complex_from_msg(msg.x, (None,), 'Pulse.x')
    got.append({'pulse': msg.pulse, 're': x.real.tolist(), 'im': x.imag.tolist()})

sub = node.create_subscription(Pulse, topic, on_pulse, PULSE_QOS)
deadline = time.monotonic() + timeout_s
while sub.get_publisher_count() == 0 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
print('READY ' + json.dumps({k: os.environ.get(k) for k in
      ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID', 'ROS_LOG_DIR')}), flush=True)
while len(got) < n_expected and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
print('RESULT ' + json.dumps(got), flush=True)
node.destroy_node()
rclpy.shutdown()
"""


def _lines(stream, q):
    for line in stream:
        q.put(line)
    q.put(None)


def _wait_line(q, prefix, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            line = q.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            break
        if line is None:
            break
        if line.startswith(prefix):
            return line[len(prefix) :].strip()
    raise AssertionError(f'subscriber did not print {prefix!r} within {timeout_s} s')


@pytest.mark.timing_sensitive(reason='two processes must discover each other on loopback (0.3-3 s, ROS recipes)')
def test_two_process_pulses_arrive(ros_env, rclpy_context):
    import rclpy

    n, topic, timeout_s = 50, 'pulses_test', 30.0
    proc = subprocess.Popen(
        [sys.executable, '-c', SUBSCRIBER, str(n), topic, str(timeout_s)],
        env=ros_env,
        cwd=str(project_root()),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(proc.stdout, lines), daemon=True).start()
    node = rclpy.create_node('pulse_talker', context=rclpy_context)
    try:
        pub = node.create_publisher(M.Pulse, topic, PULSE_QOS)
        deadline = time.monotonic() + 15
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert pub.get_subscription_count() > 0, 'subscriber never matched'
        child_env = json.loads(_wait_line(lines, 'READY', 15))
        assert child_env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
        assert child_env['ROS_DOMAIN_ID'] == os.environ['ROS_DOMAIN_ID']
        rng = np.random.default_rng(RNG_SEED)
        sent = []
        for pulse in range(n):
            msg = build('Pulse', rng)
            msg.pulse = pulse
            msg.x = convert.complex_to_msg(complex_values(rng, N_TX) * (pulse + 1))
            sent.append(values.complex_from_msg(msg.x))
            pub.publish(msg)
        got = json.loads(_wait_line(lines, 'RESULT', timeout_s + 5))
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
    assert proc.returncode == 0, proc.stderr.read()
    assert [g['pulse'] for g in got] == list(range(n))
    for g, x in zip(got, sent, strict=True):
        np.testing.assert_array_equal(np.array(g['re']) + 1j * np.array(g['im']), x)

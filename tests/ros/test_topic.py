"""`maisac topic list | echo | hz` against a running publisher process (this module's
ROS_DOMAIN_ID, LOCALHOST discovery), and the pure pieces: `RateMeter` against the plain
formulas, `message_text` of nested messages and arrays."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from maisac_ros.ros.introspection import RateMeter, message_text

MAISAC = [sys.executable, '-m', 'maisac_ros.commands.main']
RATE_HZ = 40.0

#: A publisher process: /t/chatter (String, RATE_HZ, reliable volatile), /t/latched (String,
#: transient-local, once), /t/status (maisac_msgs/CpiStatus, 5 Hz).
PUBLISHER = textwrap.dedent(
    f"""
    from maisac_ros.graph.environment import apply_ros_environment
    apply_ros_environment()
    import rclpy
    from rclpy.qos import QoSProfile, QoSDurabilityPolicy, QoSReliabilityPolicy
    from std_msgs.msg import String
    from maisac_msgs.msg import CpiStatus

    rclpy.init()
    node = rclpy.create_node('topic_test_publisher')
    chatter = node.create_publisher(String, '/t/chatter', 10)
    latched_qos = QoSProfile(depth=1, durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=QoSReliabilityPolicy.RELIABLE)
    latched = node.create_publisher(String, '/t/latched', latched_qos)
    latched.publish(String(data='published once, before anyone listened'))
    status = node.create_publisher(CpiStatus, '/t/status', 10)
    count = [0]

    def tick():
        count[0] += 1
        chatter.publish(String(data=f'hello {{count[0]}}'))
        if count[0] % 8 == 0:
            status.publish(CpiStatus(cpi=count[0] // 8, node='/pub', pulses_expected=16, pulses_received=16,
                                     complete=True))

    node.create_timer({1 / RATE_HZ}, tick)
    print('publishing', flush=True)
    rclpy.spin(node)
    """
)


@pytest.fixture(scope='module')
def publisher(ros_env, module_domain):
    proc = subprocess.Popen(
        [sys.executable, '-c', PUBLISHER], env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == 'publishing', proc.stderr.read()
        yield proc
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def _maisac(args, env, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run(MAISAC + args, env=env, capture_output=True, text=True, timeout=timeout)


# ---------------------------------------------------------------------------- live graph
@pytest.mark.timing_sensitive(reason='discovery of the publisher process within the 3 s listing wait')
def test_topic_list(publisher, ros_env):
    r = _maisac(['topic', 'list', '--wait', '3'], ros_env)
    assert r.returncode == 0, r.stderr
    rows = {line.split()[0]: line for line in r.stdout.splitlines()}
    assert rows['/t/chatter'].split()[1] == 'std_msgs/msg/String'
    assert rows['/t/chatter'].endswith('1 publisher, 0 subscribers')
    assert rows['/t/status'].split()[1] == 'maisac_msgs/msg/CpiStatus'


def test_topic_list_honours_the_domain(publisher, ros_env):
    other = dict(ros_env, ROS_DOMAIN_ID=str((int(ros_env['ROS_DOMAIN_ID']) + 57) % 101 + 1))
    r = _maisac(['topic', 'list', '--wait', '2'], other)
    assert '/t/chatter' not in r.stdout
    if r.returncode == 1:  # the other domain is empty: one line naming it
        assert (r.stdout, r.stderr) == (
            '',
            f'no topics on ROS_DOMAIN_ID={other["ROS_DOMAIN_ID"]} (is a graph running on this domain?)\n',
        )
    else:  # another session's graph on this host uses that domain: its topics are listed, not ours
        assert r.returncode == 0 and r.stdout.strip(), r.stderr


@pytest.mark.timing_sensitive(reason='discovery of the publisher process before the echo timeout')
def test_topic_echo_count_and_once(publisher, ros_env):
    r = _maisac(['topic', 'echo', '/t/chatter', '--count', '3', '--timeout', '20'], ros_env)
    assert r.returncode == 0, r.stderr
    blocks = [b.strip() for b in r.stdout.split('---') if b.strip()]
    assert len(blocks) == 3
    numbers = [int(b.removeprefix('data: hello ')) for b in blocks]
    assert numbers == sorted(numbers) and len(set(numbers)) == 3
    r = _maisac(['topic', 'echo', 't/latched', '--once', '--timeout', '20'], ros_env)  # no leading slash
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == 'data: published once, before anyone listened\n---'
    r = _maisac(['topic', 'echo', '/t/status', '--once', '--timeout', '20'], ros_env)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[:2] == ['header:', '  stamp:'] and 'node: /pub' in lines and 'complete: True' in lines
    assert 'pulses_expected: 16' in lines


def test_topic_echo_times_out_on_a_silent_topic(publisher, ros_env):
    t0 = time.monotonic()
    r = _maisac(['topic', 'echo', '/t/nobody', '--timeout', '2'], ros_env)
    assert r.returncode == 1 and 'no publisher of /t/nobody within 2 s' in r.stderr
    assert time.monotonic() - t0 < 30


@pytest.mark.timing_sensitive(reason='measures a 40 Hz timer of another process on a shared 2-core machine')
def test_topic_hz(publisher, ros_env):
    r = _maisac(['topic', 'hz', '/t/chatter', '--duration', '4', '--window', '50'], ros_env)
    assert r.returncode == 0, r.stderr
    last = r.stdout.strip().splitlines()[-1]
    rate = float(last.split('average rate ')[1].split(' Hz')[0])
    assert rate == pytest.approx(RATE_HZ, rel=0.25), last
    window = int(last.split('window ')[1].split()[0])
    assert 2 <= window <= 50


def test_topic_echo_and_hz_say_they_wait_and_time_out_on_a_known_silent_topic(publisher, ros_env):
    """/maisac/pulse is in the graph's catalogue (its type is known without a publisher): before,
    echo waited in silence and hz printed 'fewer than 2 messages so far' every second, forever."""
    for verb in ('echo', 'hz'):
        r = _maisac(['topic', verb, '/maisac/pulse', '--timeout', '2'], ros_env)
        assert r.returncode == 1, (verb, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 2, (verb, lines)
        assert lines[0].startswith(f'maisac topic {verb}: waiting for messages on /maisac/pulse (no publisher yet')
        assert lines[0].endswith('giving up after 2 s')
        assert lines[1].startswith(f'maisac topic {verb}: no message on /maisac/pulse within 2 s'), lines
        assert r.stdout == ''


#: A publisher of /t/burst: BURST messages at RATE_HZ, then silence.
BURST = 60
BURST_PUBLISHER = textwrap.dedent(
    f"""
    import time
    from maisac_ros.graph.environment import apply_ros_environment
    apply_ros_environment()
    import rclpy
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node('topic_test_burst')
    pub = node.create_publisher(String, '/t/burst', 10)
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    for i in range({BURST}):
        pub.publish(String(data=str(i)))
        time.sleep({1 / RATE_HZ})
    print('done', flush=True)
    time.sleep(30)
    """
)


@pytest.mark.timing_sensitive(reason='a 40 Hz burst of another process on a shared 2-core machine')
def test_topic_hz_says_once_that_the_stream_stopped(ros_env):
    """Before: after the stream ended, hz printed the same rate line every second until Ctrl-C."""
    pub = subprocess.Popen([sys.executable, '-c', BURST_PUBLISHER], env=ros_env, stdout=subprocess.PIPE, text=True)
    try:
        r = _maisac(['topic', 'hz', '/t/burst', '--duration', '12'], ros_env)
    finally:
        pub.kill()
        pub.wait()
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    stops = [i for i, line in enumerate(lines) if 'the stream stopped' in line]
    assert len(stops) == 1, lines
    # after the stop line only the final summary (the rate over the stream's messages)
    assert len(lines) - 1 - stops[0] <= 1, lines
    rate = float(lines[stops[0]].split('average rate ')[1].split(' Hz')[0])
    assert rate == pytest.approx(RATE_HZ, rel=0.3), lines[stops[0]]
    assert f'(messages {BURST})' in lines[stops[0]]


# ---------------------------------------------------------------------------- pure pieces
def test_rate_meter_counts_only_periods_within_a_stream():
    """A silence longer than the stop threshold ends a stream: the next message starts a new
    one and the silence is no period (before, it entered the rate)."""
    rng = np.random.default_rng(5)
    first = np.cumsum(rng.uniform(0.01, 0.05, size=30))
    second = first[-1] + 10.0 + np.cumsum(rng.uniform(0.2, 0.3, size=20))
    meter = RateMeter(window=None, stop_min_s=3.0, stop_factor=3.0)
    for t in first:
        meter.add(t)
    assert not meter.stopped(first[-1] + 2.9) and meter.stopped(first[-1] + 3.1)
    for t in second:
        meter.add(t)
    s = meter.stats()
    assert meter.streams == 2 and s.total == 50 and s.window == 20
    assert s.rate_hz == pytest.approx(19 / (second[-1] - second[0]), rel=1e-12)
    assert s.max_s == max(second[i + 1] - second[i] for i in range(19))
    # the longest period seen within a stream (0.3 s) raises the threshold only above the floor
    assert meter.stop_threshold_s() == 3.0
    bursty = RateMeter(window=None, stop_min_s=3.0, stop_factor=3.0)
    for t in (0.0, 0.01, 2.0, 2.01):  # a 2 s wait inside a stream
        bursty.add(t)
    assert bursty.streams == 1 and bursty.stop_threshold_s() == pytest.approx(3 * 1.99)


def test_rate_meter_against_the_formulas():
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.01, 0.05, size=40))
    meter = RateMeter(window=None)
    assert meter.stats() is None
    for t in times:
        meter.add(t)
    s = meter.stats()
    periods = [times[i + 1] - times[i] for i in range(len(times) - 1)]
    mean = sum(periods) / len(periods)
    assert s.rate_hz == pytest.approx(1 / mean, rel=1e-12)
    assert s.rate_hz == pytest.approx((len(times) - 1) / (times[-1] - times[0]), rel=1e-12)
    assert s.min_s == min(periods) and s.max_s == max(periods)
    assert s.std_s == pytest.approx(math.sqrt(sum((p - mean) ** 2 for p in periods) / len(periods)), rel=1e-12)
    assert s.window == 40 and s.total == 40
    windowed = RateMeter(window=10)
    for t in times:
        windowed.add(t)
    w = windowed.stats()
    assert w.window == 10 and w.total == 40
    assert w.rate_hz == pytest.approx(9 / (times[-1] - times[-10]), rel=1e-12)
    with pytest.raises(ValueError):
        RateMeter(window=1)


def test_message_text_of_nested_messages_and_arrays():
    from maisac_msgs.msg import ComplexArray, CpiStatus

    text = message_text(CpiStatus(cpi=3, node='/n', complete=True))
    lines = text.splitlines()
    assert lines[0] == 'header:' and lines[1] == '  stamp:' and lines[2] == '    sec: 0'
    assert 'cpi: 3' in lines and 'node: /n' in lines and 'complete: True' in lines
    values = ComplexArray(shape=[20], re=[float(i) for i in range(20)], im=[0.5] * 20)
    assert message_text(values, max_items=3).splitlines() == [
        'shape: [20]',
        're: [0.0, 1.0, 2.0, ... (20 in all)]',
        'im: [0.5, 0.5, 0.5, ... (20 in all)]',
    ]
    assert message_text(values, max_items=0).splitlines()[1] == 're: [... (20 in all)]'
    assert message_text(ComplexArray(re=[1.5], im=[]), max_items=3).splitlines() == ['shape: []', 're: [1.5]', 'im: []']

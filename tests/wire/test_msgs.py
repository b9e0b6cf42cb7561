"""maisac_msgs: every message type round-trips through CDR; convert.py validates; two processes
exchange Pulse messages over loopback; the project's ROS environment is applied."""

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
from rclpy.serialization import deserialize_message, serialize_message

from maisac_ros.resources import project_root
from maisac_ros.ros import convert
from maisac_ros.ros.codec import MalformedMessage
from maisac_ros.ros.environment import ros_environment
from maisac_ros.ros.qos import DESIGN_QOS, PULSE_QOS, REPORT_QOS, qos_to_dict

N_TX, N_RX, K_DL, K_UL, L = 6, 6, 2, 2, 16
RNG_SEED = 7

# Values that a lossy text or float32 path would change.
AWKWARD = np.array([0.0, -0.0, 1e-300, -1e300, 5e-324, np.pi, -1 / 3, 2.0**52 + 1])


def _c(rng: np.random.Generator, *shape: int) -> np.ndarray:
    z = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    flat = z.ravel()
    k = min(flat.size, AWKWARD.size)
    flat[:k] = AWKWARD[:k] + 1j * AWKWARD[::-1][:k]
    return flat.reshape(shape)


def _state(rng: np.random.Generator) -> M.MAState:
    return convert.ma_state_to_msg(
        rng.uniform(-0.1, 0.1, (N_TX, 3)),
        rng.uniform(-0.1, 0.1, (N_RX, 3)),
        cpi=3,
        pulse=5,
        design_id='d-1',
        stamp_s=0.0123,
    )


def build(name: str, rng: np.random.Generator):
    """A message of type ``name`` with every field set to a non-default value."""
    hdr = convert.header(1.25e-3)
    if name == 'ComplexArray':
        return convert.complex_to_msg(_c(rng, 3, 4))
    if name == 'MAState':
        return _state(rng)
    if name == 'Pulse':
        return M.Pulse(
            header=hdr,
            cpi=2,
            pulse=7,
            n_pulses=L,
            design_id='d-1',
            x=convert.complex_to_msg(_c(rng, N_TX)),
            dl_symbols=convert.complex_to_msg(_c(rng, K_DL)),
            ul_symbols=convert.complex_to_msg(_c(rng, K_UL)),
            state=_state(rng),
        )
    if name == 'ProbingReference':
        return M.ProbingReference(
            header=hdr,
            design_id='d-1',
            cpi=2,
            design_held=True,
            code=convert.complex_to_msg(np.exp(2j * np.pi * rng.random(L))),
            sensing_norm=np.sqrt(0.2),
            pri_s=1e-4,
        )
    if name == 'DlReference':
        return M.DlReference(
            header=hdr, design_id='d-1', cpi=2, design_held=True, symbols=convert.complex_to_msg(_c(rng, L, K_DL))
        )
    if name == 'Observation':
        return M.Observation(
            header=hdr,
            cpi=2,
            pulse=7,
            n_pulses=L,
            observer='bs',
            observer_index=0,
            observer_position_m=[0.0, 0.0, 0.0],
            samples=convert.complex_to_msg(_c(rng, N_RX)),
            combined=convert.complex_to_msg(_c(rng, 1)),
            design_id='d-1',
            reference=convert.complex_to_msg(np.zeros(0, complex)),  # the BS has no reference channel
        )
    if name == 'DDMap':
        return convert.ddmap_to_msg(
            rng.random((7, 7)),
            np.arange(7),
            625.0 * np.arange(-3, 4),
            cpi=2,
            observer='eve',
            observer_index=11,
            design_id='d-1',
            complete=False,
            pulses_used=15,
            stamp_s=1.6e-3,
            reference='direct',  # the reference-channel Eve's map
        )
    if name == 'Detection':
        return M.Detection(
            header=hdr,
            cpi=2,
            detector='paper',
            observer='eve',
            outcome='dummy',
            delay_index=1,
            doppler_index=5,
            delay_lag=1,
            doppler_hz=1250.0,
            threshold=0.25,
            peak=1.5,
            detected_cells=[1, 5, 5, 3],
            complete=True,
            reference='direct',
        )
    if name == 'Design':
        return M.Design(
            header=hdr,
            design_id='d-1',
            scheme='proposed',
            rho=0.5,
            valid_from_cpi=4,
            held=True,
            w=convert.complex_to_msg(_c(rng, N_TX, K_DL)),
            tx_trajectory_m=convert.positions_to_seq(rng.random((L, N_TX, 3))),
            rx_trajectory_m=convert.positions_to_seq(rng.random((L, N_RX, 3))),
            n_pulses=L,
            n_tx=N_TX,
            n_rx=N_RX,
            code=convert.complex_to_msg(np.exp(2j * np.pi * rng.random(L))),
            metrics_json=json.dumps({'sinr_bs': 5.1}),
            feasible=False,
            violations=['V_DL k=1', 'd_min tx'],
            config_sha256='ab' * 32,
            seed=42,
        )
    if name == 'LinkReport':
        return M.LinkReport(
            header=hdr,
            cpi=2,
            design_id='d-1',
            sinr_dl_measured=[0.3, 0.2],
            sinr_dl_min_pulse=[0.1, 0.05],
            sinr_dl_design=[0.31, 0.19],
            complete=True,
            sinr_dl_measured_se=[0.01, 0.004],
            sinr_dl_design_mean=[0.32, 0.21],
            floor_dl_measured_w=[1.0e-3, 1.1e-3],
        )
    if name == 'CpiStatus':
        return M.CpiStatus(
            header=hdr,
            cpi=2,
            node='/bs_rx',
            pulses_expected=L,
            pulses_received=14,
            pulses_dropped_malformed=1,
            pulses_out_of_order=1,
            complete=False,
            design_held=True,
        )
    if name == 'NodeActivity':
        return M.NodeActivity(
            header=hdr,
            run_id='20261215-004312-3fa2c1',
            node='/optimizer',
            activity='replan of the design for CPI 4 (paper)',
            detail='AO iteration 1 of at most 1 (stage bcp 1, objective 8.1)',
            cpi=4,
            elapsed_s=2.5,
            cpu_s=1.25,
            done=True,
        )
    raise KeyError(name)


MESSAGE_TYPES = [
    'ComplexArray',
    'MAState',
    'Pulse',
    'ProbingReference',
    'DlReference',
    'Observation',
    'DDMap',
    'Detection',
    'Design',
    'LinkReport',
    'CpiStatus',
    'NodeActivity',
]


def _complex_fields(msg, prefix=''):
    """(path, ComplexArray) for every ComplexArray nested in msg."""
    if isinstance(msg, M.ComplexArray):
        yield prefix or 'self', msg
        return
    for field in msg.get_fields_and_field_types():
        value = getattr(msg, field)
        if hasattr(value, 'get_fields_and_field_types'):
            yield from _complex_fields(value, f'{prefix}{field}.')


def test_msg_defs_match_the_list():
    defs = sorted(p.stem for p in (project_root() / 'msg_defs' / 'msg').glob('*.msg'))
    assert defs == sorted(MESSAGE_TYPES)


@pytest.mark.parametrize('name', MESSAGE_TYPES)
def test_roundtrip_cdr(name):
    rng = np.random.default_rng(RNG_SEED)
    msg = build(name, rng)
    data = serialize_message(msg)
    back = deserialize_message(data, type(msg))
    assert back == msg
    for path, ca in _complex_fields(msg):
        got = dict(_complex_fields(back))[path]
        a, b = convert.msg_to_complex(ca), convert.msg_to_complex(got)
        assert a.shape == b.shape
        # bit-exact, including -0.0 and subnormals
        assert a.tobytes() == b.tobytes(), path


def test_complex_roundtrip_shape_and_order():
    z = np.arange(24).reshape(2, 3, 4) * (1 - 0.5j)
    msg = convert.complex_to_msg(z)
    assert list(msg.shape) == [2, 3, 4]
    assert list(msg.re) == z.real.ravel().tolist()  # row-major
    back = convert.msg_to_complex(msg, expected_shape=(2, None, 4))
    np.testing.assert_array_equal(back, z)
    assert list(convert.complex_to_msg(1 + 2j).shape) == [1]


def test_convert_rejects_nan():
    msg = convert.complex_to_msg(np.ones(4, complex))
    msg.im[2] = float('nan')
    with pytest.raises(MalformedMessage, match='non-finite'):
        convert.msg_to_complex(msg)
    msg = convert.complex_to_msg(np.ones(4, complex))
    msg.re[0] = float('inf')
    with pytest.raises(MalformedMessage):
        convert.msg_to_complex(msg)


def test_convert_rejects_wrong_length_and_shape():
    msg = convert.complex_to_msg(np.ones(4, complex))
    msg.re.append(1.0)
    with pytest.raises(MalformedMessage, match='prod'):
        convert.msg_to_complex(msg)
    with pytest.raises(MalformedMessage, match='shape'):
        convert.msg_to_complex(convert.complex_to_msg(np.ones(4, complex)), expected_shape=(6,))
    with pytest.raises(MalformedMessage):
        convert.msg_to_complex(M.ComplexArray())  # unset field: empty shape
    with pytest.raises(MalformedMessage, match='MAState.tx_positions_m'):
        state = _state(np.random.default_rng(0))
        state.tx_positions_m.pop()
        convert.msg_to_ma_state(state)
    dd = build('DDMap', np.random.default_rng(0))
    dd.power.pop()
    with pytest.raises(MalformedMessage, match='DDMap.power'):
        convert.msg_to_ddmap(dd)


def test_ddmap_and_positions_roundtrip():
    rng = np.random.default_rng(1)
    power = rng.random((7, 7))
    msg = convert.ddmap_to_msg(power, range(7), 625.0 * np.arange(-3, 4), cpi=0, observer='bs')
    back = convert.msg_to_ddmap(deserialize_message(serialize_message(msg), M.DDMap), (7, 7))
    np.testing.assert_array_equal(back.power, power)
    np.testing.assert_array_equal(back.delays, np.arange(7))
    traj = rng.random((L, N_TX, 3))
    np.testing.assert_array_equal(convert.seq_to_positions(convert.positions_to_seq(traj), (L, N_TX)), traj)
    tx, rx = convert.msg_to_ma_state(_state(rng), n_tx=N_TX, n_rx=N_RX)
    assert tx.shape == (N_TX, 3) and rx.shape == (N_RX, 3)


def test_stamp_from_seconds():
    t = convert.stamp_from_seconds(12.3456789012)
    assert (t.sec, t.nanosec) == (12, 345678901)
    assert convert.seconds_from_stamp(convert.stamp_from_seconds(1.5e-4)) == pytest.approx(1.5e-4)
    with pytest.raises(ValueError):
        convert.stamp_from_seconds(-1.0)


def test_qos_profiles():
    d = qos_to_dict(PULSE_QOS)
    assert d['history'] == 'keep_last' and d['depth'] == 1024 and d['reliability'] == 'reliable'
    assert d['durability'] == 'volatile' and d['deadline'] == {'sec': 0, 'nsec': 0}
    assert qos_to_dict(DESIGN_QOS)['durability'] == 'transient_local'
    assert qos_to_dict(DESIGN_QOS)['depth'] == 1
    assert qos_to_dict(REPORT_QOS)['depth'] == 100
    assert PULSE_QOS.depth >= 4 * L


def test_ros_environment_defaults_and_overrides(tmp_path):
    env = ros_environment({})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert Path(env['ROS_LOG_DIR']) == project_root() / '.ros' / 'log'
    assert Path(env['FASTDDS_DEFAULT_PROFILES_FILE']).is_file()
    user = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_LOG_DIR': str(tmp_path), 'X': '1'}
    env = ros_environment(user)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert env['ROS_LOG_DIR'] == str(tmp_path) and env['X'] == '1'
    assert user == {
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
        'ROS_LOG_DIR': str(tmp_path),
        'X': '1',
    }  # input not modified


def test_session_environment_applied(ros_env):
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 1 <= int(os.environ['ROS_DOMAIN_ID']) <= 101
    assert Path(os.environ['ROS_LOG_DIR']).is_dir()
    assert ros_env['ROS_DOMAIN_ID'] == os.environ['ROS_DOMAIN_ID']


@pytest.mark.ros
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
from maisac_ros.ros.convert import msg_to_complex
from maisac_ros.ros.qos import PULSE_QOS

n_expected, topic, timeout_s = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
rclpy.init()
node = rclpy.create_node('pulse_listener')
got = []

def on_pulse(msg):
    x = msg_to_complex(msg.x, (None,), 'Pulse.x')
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


@pytest.mark.ros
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
            msg.x = convert.complex_to_msg(_c(rng, N_TX) * (pulse + 1))
            sent.append(convert.msg_to_complex(msg.x))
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

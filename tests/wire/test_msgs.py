"""maisac_msgs: every message type round-trips through CDR; wire/values.py validates; the QoS profiles
and the project's ROS environment. (Two processes exchanging messages over DDS:
tests/ros/test_msgs_pub_sub.py.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from maisac_msgs import msg as M
from rclpy.serialization import deserialize_message, serialize_message

from maisac_ros.graph.environment import ros_environment
from maisac_ros.resources import project_root
from maisac_ros.ros import convert
from maisac_ros.ros.qos import DESIGN_QOS, PULSE_QOS, REPORT_QOS, qos_to_dict
from maisac_ros.wire import values
from maisac_ros.wire.values import MalformedMessage
from tests.helpers.messages import MESSAGE_TYPES, N_TX, RNG_SEED, L, build, ma_state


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
        a, b = values.complex_from_msg(ca), values.complex_from_msg(got)
        assert a.shape == b.shape
        # bit-exact, including -0.0 and subnormals
        assert a.tobytes() == b.tobytes(), path


def test_complex_roundtrip_shape_and_order():
    z = np.arange(24).reshape(2, 3, 4) * (1 - 0.5j)
    msg = convert.complex_to_msg(z)
    assert list(msg.shape) == [2, 3, 4]
    assert list(msg.re) == z.real.ravel().tolist()  # row-major
    back = values.complex_from_msg(msg, expected_shape=(2, None, 4))
    np.testing.assert_array_equal(back, z)
    assert list(convert.complex_to_msg(1 + 2j).shape) == [1]


def test_convert_rejects_nan():
    msg = convert.complex_to_msg(np.ones(4, complex))
    msg.im[2] = float('nan')
    with pytest.raises(MalformedMessage, match='non-finite'):
        values.complex_from_msg(msg)
    msg = convert.complex_to_msg(np.ones(4, complex))
    msg.re[0] = float('inf')
    with pytest.raises(MalformedMessage):
        values.complex_from_msg(msg)


def test_convert_rejects_wrong_length_and_shape():
    msg = convert.complex_to_msg(np.ones(4, complex))
    msg.re.append(1.0)
    with pytest.raises(MalformedMessage, match='prod'):
        values.complex_from_msg(msg)
    with pytest.raises(MalformedMessage, match='shape'):
        values.complex_from_msg(convert.complex_to_msg(np.ones(4, complex)), expected_shape=(6,))
    with pytest.raises(MalformedMessage):
        values.complex_from_msg(M.ComplexArray())  # unset field: empty shape
    with pytest.raises(MalformedMessage, match='MAState.tx_positions_m'):
        state = ma_state(np.random.default_rng(0))
        state.tx_positions_m.pop()
        values.positions(state.tx_positions_m, (state.n_tx,), 'MAState.tx_positions_m')
    dd = build('DDMap', np.random.default_rng(0))
    dd.power.pop()
    with pytest.raises(MalformedMessage, match='DDMap.power'):
        values.ddmap_arrays(dd)


def test_ddmap_and_positions_roundtrip():
    rng = np.random.default_rng(1)
    power = rng.random((7, 7))
    msg = convert.ddmap_to_msg(power, range(7), 625.0 * np.arange(-3, 4), cpi=0, observer='bs')
    back = values.ddmap_arrays(deserialize_message(serialize_message(msg), M.DDMap), (7, 7))
    np.testing.assert_array_equal(back.power, power)
    np.testing.assert_array_equal(back.delays, np.arange(7))
    traj = rng.random((L, N_TX, 3))
    np.testing.assert_array_equal(values.positions(convert.positions_to_seq(traj), (L, N_TX)), traj)
    state = ma_state(rng)
    tx = values.positions(state.tx_positions_m, (N_TX,), 'MAState.tx_positions_m')
    assert tx.shape == (N_TX, 3) and tx.tobytes() == np.asarray(state.tx_positions_m).tobytes()


def test_stamp_from_seconds():
    t = convert.stamp_from_seconds(12.3456789012)
    assert (t.sec, t.nanosec) == (12, 345678901)
    assert values.seconds(convert.stamp_from_seconds(1.5e-4)) == pytest.approx(1.5e-4)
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

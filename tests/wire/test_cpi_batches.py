"""The CPI transport's messages (PulseCpi, MAStateCpi, ObservationCpi) against the per-pulse ones: a
batch built from a CPI's arrays, sent through rclpy's CDR, reads back as exactly the L PulseData
/ ObservationScalar the fast per-pulse decoders give for the same CPI's L messages; what the
nodes send (the fast encoders' bytes) is the typed builders' message; a malformed batch is
refused naming the field; a recorded batch stands for the per-pulse messages a bag of the
per-pulse transport holds (`per_pulse_messages`)."""

from __future__ import annotations

import numpy as np
import pytest
from maisac_msgs.msg import MAStateCpi, Observation, ObservationCpi, Pulse, PulseCpi
from rclpy.serialization import deserialize_message, serialize_message

from maisac_ros.ros import convert
from maisac_ros.wire import cpi_batches as batches
from maisac_ros.wire import messages as wire
from maisac_ros.wire.values import MalformedMessage
from tests.helpers import messages

N_TX, N_RX, K_DL, L = 6, 6, 2, 16
PRI_S = 1e-4
SIZES = dict(n_pulses=L, n_tx=N_TX, n_rx=N_RX, k_dl=K_DL, k_ul=2)
CPI, T0 = 7, 7 * L * PRI_S


def _c(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def _through_cdr(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def _cpi_arrays(seed=3):
    rng = np.random.default_rng(seed)
    return dict(
        x=_c(rng, L, N_TX),
        dl=_c(rng, L, K_DL),
        ul=np.zeros((L, 0), complex),  # bs_tx draws no UL symbols
        tx=rng.uniform(-0.05, 0.05, (L, N_TX, 3)),
        rx=rng.uniform(-0.05, 0.05, (L, N_RX, 3)),
    )


def _common():
    pulses = np.arange(L)
    return dict(
        stamps=wire.sim_stamps((CPI * L + pulses) * PRI_S),
        frame_id=wire.FRAME_ID,
        cpi=CPI,
        pulses=pulses,
        design_id='d-7',
        run_id='run-a',
    )


def test_a_pulse_cpi_reads_back_as_the_cpis_pulses():
    a = _cpi_arrays()
    msg = _through_cdr(messages.pulse_cpi_to_msg(CPI, 'd-7', a['x'], a['dl'], a['ul'], a['tx'], a['rx'], T0, 'run-a'))
    got = batches.pulses_from_cpi(msg, **SIZES)
    per_pulse = wire.encode_pulses(
        n_pulses=L, x=a['x'], dl_symbols=a['dl'], ul_symbols=a['ul'], tx=a['tx'], rx=a['rx'], **_common()
    )
    want = [wire.decode_pulse(b, **SIZES) for b in per_pulse]
    assert len(got) == L
    for g, w in zip(got, want, strict=True):
        for name in w._fields:
            np.testing.assert_array_equal(getattr(g, name), getattr(w, name), err_msg=name)
    tx, rx = batches.ma_states_from_cpi(msg.state, n_pulses=L, n_tx=N_TX, n_rx=N_RX)
    assert np.array_equal(tx, a['tx']) and np.array_equal(rx, a['rx'])


def _observation_cpi(seed=4, reference=True):
    rng = np.random.default_rng(seed)
    z, r = _c(rng, L), _c(rng, L)
    msg = messages.observation_cpi_to_msg(
        CPI, 'eve', 5, [14.0, -2.0, 0.0], z[:, None], z, 'd-7', T0, 'run-a', reference=r if reference else None
    )
    return _through_cdr(msg), z, r


@pytest.mark.parametrize('reference', [True, False])
def test_an_observation_cpi_reads_back_as_the_cpis_observations(reference):
    msg, z, r = _observation_cpi(reference=reference)
    per_pulse = wire.encode_observations(
        n_pulses=L,
        observer='eve',
        observer_index=5,
        position_m=np.array([14.0, -2.0, 0.0]),
        samples=z[:, None],
        combined=z,
        **({'reference': r[:, None]} if reference else {}),
        **_common(),
    )
    want = [wire.decode_observation_scalar(b, n_pulses=L, n_samples=1, observer='eve') for b in per_pulse]
    assert batches.observations_from_cpi(msg, n_pulses=L, n_samples=1, observer='eve') == want


@pytest.mark.parametrize('run_id', ['', 'run-a'])
def test_the_fast_encoders_send_the_typed_builders_messages(run_id):
    """What the nodes send (`wire.messages.encode_*_cpi`, CDR bytes) is, read by rclpy, the message
    the typed builders (tests/helpers/messages.py) make: every field, UL symbols drawn or not, a reference or none."""
    a = _cpi_arrays()
    ul = _c(np.random.default_rng(5), L, 2)
    for ul_symbols in (a['ul'], ul):
        want = messages.pulse_cpi_to_msg(CPI, 'd-7', a['x'], a['dl'], ul_symbols, a['tx'], a['rx'], T0, run_id)
        got = wire.encode_pulse_cpi(CPI, 'd-7', a['x'], a['dl'], ul_symbols, a['tx'], a['rx'], T0, run_id)
        assert deserialize_message(got, PulseCpi) == want
    want = messages.ma_state_cpi_to_msg(CPI, 'd-7', a['tx'], a['rx'], T0, run_id)
    assert deserialize_message(wire.encode_ma_state_cpi(CPI, 'd-7', a['tx'], a['rx'], T0, run_id), MAStateCpi) == want
    rng = np.random.default_rng(6)
    for observer, samples, reference in (('eve', _c(rng, L, 1), _c(rng, L)), ('bs', _c(rng, L, N_RX), None)):
        args = (CPI, observer, 3, np.array([14.0, -2.0, 0.0]), samples, samples[:, 0], 'd-7', T0, run_id)
        want = messages.observation_cpi_to_msg(*args, reference=reference)
        got = deserialize_message(wire.encode_observation_cpi(*args, reference=reference), ObservationCpi)
        assert got == want, observer
        assert batches.observations_from_cpi(got, n_pulses=L, n_samples=samples.shape[1], observer=observer) == (
            batches.observations_from_cpi(want, n_pulses=L, n_samples=samples.shape[1], observer=observer)
        )


@pytest.mark.parametrize('reference', [False, True])
def test_the_receivers_of_one_kind_encoded_together_are_each_ones_message(reference):
    """`encode_observation_cpis` (the channel's DL users in one pass) sends, per receiver, the
    typed builder's message of its own index, position and samples."""
    rng = np.random.default_rng(8)
    n = 3
    samples, where = _c(rng, n, L, 1), rng.uniform(-20, 20, (n, 3))
    refs = _c(rng, n, L) if reference else None
    got = wire.encode_observation_cpis(
        CPI, 'ue', [2, 0, 1], where, samples, samples[..., 0], 'd-7', T0, 'run-a', reference=refs
    )
    assert len(got) == n
    for i, (index, buf) in enumerate(zip([2, 0, 1], got, strict=True)):
        args = (CPI, 'ue', index, where[i], samples[i], samples[i, :, 0], 'd-7', T0, 'run-a')
        want = messages.observation_cpi_to_msg(*args, reference=None if refs is None else refs[i])
        assert deserialize_message(buf, ObservationCpi) == want, i
        assert buf == wire.encode_observation_cpi(*args, reference=None if refs is None else refs[i])


def _broken(field: str):
    a = _cpi_arrays()
    msg = messages.pulse_cpi_to_msg(CPI, 'd-7', a['x'], a['dl'], a['ul'], a['tx'], a['rx'], T0, 'run-a')
    if field == 'n_pulses':
        msg.n_pulses = L - 1
    elif field == 'x':
        msg.x = convert.complex_to_msg(a['x'][:, :-1])
    elif field == 'nan':
        x = a['x'].copy()
        x[3, 2] = np.nan
        msg.x = convert.complex_to_msg(x)
    elif field == 'state':
        msg.state.cpi = CPI + 1
    elif field == 'positions':
        msg.state.tx_positions_m = convert.positions_to_seq(a['tx'][:-1])
    return msg


@pytest.mark.parametrize(
    ('field', 'named'),
    [
        ('n_pulses', 'PulseCpi.n_pulses'),
        ('x', 'PulseCpi.x'),
        ('nan', 'PulseCpi.x.re'),
        ('state', 'PulseCpi.state'),
        ('positions', 'PulseCpi.state.tx_positions_m'),
    ],
)
@pytest.mark.parametrize('as_bytes', [False, True])
def test_a_malformed_pulse_cpi_is_refused_naming_the_field(field, named, as_bytes):
    msg = _broken(field)
    with pytest.raises(MalformedMessage) as err:
        if as_bytes:  # what the channel reads: the bytes, past the fast reader to the exact one
            batches.pulse_batch_from_cpi_bytes(serialize_message(msg), **SIZES)
        else:
            batches.pulses_from_cpi(msg, **SIZES)
    assert str(err.value).startswith(named), str(err.value)


@pytest.mark.parametrize('as_bytes', [False, True])
def test_a_malformed_observation_cpi_is_refused_naming_the_field(as_bytes):
    def read(msg, observer):
        if as_bytes:
            return batches.observation_batch_from_cpi_bytes(
                serialize_message(msg), n_pulses=L, n_samples=1, observer=observer
            ).observations()
        return batches.observations_from_cpi(msg, n_pulses=L, n_samples=1, observer=observer)

    msg, z, _ = _observation_cpi()
    with pytest.raises(MalformedMessage, match='ObservationCpi.observer'):
        read(msg, 'bs')
    msg.combined = convert.complex_to_msg(z[:-1])
    with pytest.raises(MalformedMessage, match='ObservationCpi.combined'):
        read(msg, 'eve')
    with pytest.raises(MalformedMessage):  # cut short
        batches.observation_batch_from_cpi_bytes(serialize_message(msg)[:60], n_pulses=L, n_samples=1, observer='eve')


@pytest.mark.parametrize('run_id', ['', 'run-a'])
@pytest.mark.parametrize('sender', ['nodes', 'rclpy'])
def test_the_nodes_read_a_batchs_bytes_as_its_message(run_id, sender):
    """`*_from_cpi_bytes` (the consumers' fast path) give what the readers of the typed message
    give, for the bytes the nodes send and for rclpy's (other padding, trailing bytes)."""
    a = _cpi_arrays()
    args = (CPI, 'd-7', a['x'], a['dl'], a['ul'], a['tx'], a['rx'], T0, run_id)
    msg = messages.pulse_cpi_to_msg(*args)
    buf = wire.encode_pulse_cpi(*args) if sender == 'nodes' else serialize_message(msg)
    got, want = batches.pulse_batch_from_cpi_bytes(buf, **SIZES).pulses(), batches.pulses_from_cpi(msg, **SIZES)
    assert len(got) == L
    batch = batches.pulse_batch_from_cpi_bytes(buf, **SIZES)  # what the channel takes: the same, as arrays
    assert (batch.cpi, batch.design_id, batch.run_id) == (CPI, 'd-7', run_id)
    for name, value in (
        ('x', a['x']),
        ('dl_symbols', a['dl']),
        ('ul_symbols', a['ul']),
        ('tx', a['tx']),
        ('rx', a['rx']),
    ):
        np.testing.assert_array_equal(getattr(batch, name), value, err_msg=name)
    for g, w in zip(got, want, strict=True):
        for name in w._fields:
            np.testing.assert_array_equal(getattr(g, name), getattr(w, name), err_msg=name)
    rng = np.random.default_rng(8)
    for observer, samples, reference in (('eve', _c(rng, L, 1), _c(rng, L)), ('bs', _c(rng, L, N_RX), None)):
        args = (CPI, observer, 3, np.array([14.0, -2.0, 0.5]), samples, samples[:, 0], 'd-7', T0, run_id)
        msg = messages.observation_cpi_to_msg(*args, reference=reference)
        buf = wire.encode_observation_cpi(*args, reference=reference) if sender == 'nodes' else serialize_message(msg)
        n = samples.shape[1]
        batch = batches.observation_batch_from_cpi_bytes(buf, n_pulses=L, n_samples=n, observer=observer)
        got = batch.observations()
        assert got == batches.observations_from_cpi(msg, n_pulses=L, n_samples=n, observer=observer), observer
        assert batch.position_m.tolist() == [14.0, -2.0, 0.5]
        assert (batch.cpi, batch.observer_index, batch.design_id, batch.run_id) == (CPI, 3, 'd-7', run_id)
        np.testing.assert_array_equal(batch.combined, samples[:, 0])  # what ue_rx takes: the same, as arrays
        assert (batch.reference is None) == (reference is None)
        if reference is not None:
            np.testing.assert_array_equal(batch.reference, reference)


def _fields(msg) -> dict:
    out = {}
    for name in msg.get_fields_and_field_types() if hasattr(msg, 'get_fields_and_field_types') else vars(msg):
        value = getattr(msg, name)
        if hasattr(value, 'get_fields_and_field_types') or (hasattr(value, '__dict__') and not isinstance(value, type)):
            out[name] = _fields(value)
        elif isinstance(value, (str, int, float)):
            out[name] = value
        else:
            out[name] = list(value)
    return out


def test_a_recorded_batch_stands_for_the_per_pulse_messages():
    """`per_pulse_messages` of a PulseCpi / ObservationCpi: the per-pulse transport's Pulse and
    Observation messages of the CPI, field by field (stamps included)."""
    a = _cpi_arrays()
    pulse_cpi = _through_cdr(
        messages.pulse_cpi_to_msg(CPI, 'd-7', a['x'], a['dl'], a['ul'], a['tx'], a['rx'], T0, 'run-a')
    )
    pulse_bytes = wire.encode_pulses(
        n_pulses=L, x=a['x'], dl_symbols=a['dl'], ul_symbols=a['ul'], tx=a['tx'], rx=a['rx'], **_common()
    )
    got = batches.per_pulse_messages(batches.PULSE_CPI_TYPE, pulse_cpi, PRI_S)
    assert [t for t, _ in got] == [wire.PULSE_TYPE] * L
    for (_, g), b in zip(got, pulse_bytes, strict=True):
        assert _fields(g) == _fields(deserialize_message(b, Pulse))
    msg, z, r = _observation_cpi()
    per_pulse = wire.encode_observations(
        n_pulses=L,
        observer='eve',
        observer_index=5,
        position_m=np.array([14.0, -2.0, 0.0]),
        samples=z[:, None],
        combined=z,
        reference=r[:, None],
        **_common(),
    )
    got = batches.per_pulse_messages(batches.OBSERVATION_CPI_TYPE, msg, PRI_S)
    for (_, g), b in zip(got, per_pulse, strict=True):
        assert _fields(g) == _fields(deserialize_message(b, Observation))
    states = batches.per_pulse_messages(batches.MA_STATE_CPI_TYPE, pulse_cpi.state, PRI_S)
    assert [_fields(m) for _, m in states] == [_fields(deserialize_message(b, Pulse).state) for b in pulse_bytes]
    ddmap = object()
    assert batches.per_pulse_messages('maisac_msgs/msg/DDMap', ddmap, PRI_S) == [('maisac_msgs/msg/DDMap', ddmap)]


def test_the_batch_types_are_the_messages_the_readers_name():
    assert batches.PULSE_CPI_TYPE.endswith(PulseCpi.__name__)
    assert batches.MA_STATE_CPI_TYPE.endswith(MAStateCpi.__name__)
    assert batches.OBSERVATION_CPI_TYPE.endswith(ObservationCpi.__name__)

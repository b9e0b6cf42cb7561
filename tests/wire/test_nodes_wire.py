"""The nodes' fast CDR path and per-CPI assembly, without processes.

wire/messages.py must produce what rclpy produces and read what rclpy writes (checked through
rclpy.serialization both ways, with string lengths that exercise every alignment), and reject
what the rules of wire/values.py reject. CpiAssembler's accounting is checked on hand-made streams.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from maisac_msgs.msg import ComplexArray, MAState, Observation, Pulse
from rclpy.serialization import deserialize_message, serialize_message

from maisac_ros.graph.cpi_assembly import CpiAssembler
from maisac_ros.ros import convert
from maisac_ros.wire import messages as wire
from maisac_ros.wire.values import MalformedMessage

N_TX, N_RX, K_DL, K_UL, L = 6, 6, 2, 2, 16
SIZES = dict(n_pulses=L, n_tx=N_TX, n_rx=N_RX, k_dl=K_DL, k_ul=K_UL)


def _c(rng, shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def _typed_state(tx, rx, *, cpi, pulse, design_id, t):
    """rclpy's MAState of antenna positions tx (N_tx, 3), rx (N_rx, 3) [m] at simulated time t [s]."""
    return MAState(
        header=convert.header(t),
        cpi=cpi,
        pulse=pulse,
        design_id=design_id,
        tx_positions_m=convert.positions_to_seq(tx),
        rx_positions_m=convert.positions_to_seq(rx),
        n_tx=len(tx),
        n_rx=len(rx),
    )


def _typed_pulse(rng, design_id='d', frame='bs', ul=0, cpi=3, pulse=5, t=0.0123, run_id=''):
    x, dl, uls = _c(rng, N_TX), _c(rng, K_DL), _c(rng, ul)
    tx, rx = rng.uniform(-0.1, 0.1, (N_TX, 3)), rng.uniform(-0.1, 0.1, (N_RX, 3))
    state = _typed_state(tx, rx, cpi=cpi, pulse=pulse, design_id=design_id, t=t)
    state.header.frame_id = frame
    state.run_id = run_id
    msg = Pulse(
        header=convert.header(t, frame),
        run_id=run_id,
        cpi=cpi,
        pulse=pulse,
        n_pulses=L,
        design_id=design_id,
        x=convert.complex_to_msg(x),
        dl_symbols=convert.complex_to_msg(dl),
        ul_symbols=convert.complex_to_msg(uls),
        state=state,
    )
    return msg, (x, dl, uls, tx, rx)


@pytest.mark.parametrize('design_id', ['', 'a', 'ab', 'abc', 'proposed-0123456789ab', 'é'])
@pytest.mark.parametrize('ul', [0, K_UL])
@pytest.mark.parametrize('run_id', ['', 'r', '20261215-004312-3fa2c1'])
def test_pulse_bytes_equal_rclpy(design_id, ul, run_id):
    rng = np.random.default_rng(len(design_id) + ul)
    msg, (x, dl, uls, tx, rx) = _typed_pulse(rng, design_id, ul=ul, run_id=run_id)
    stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
    (data,) = wire.encode_pulses(
        stamps=(np.array([stamp[0]]), np.array([stamp[1]])),
        frame_id='bs',
        cpi=3,
        pulses=np.array([5]),
        n_pulses=L,
        design_id=design_id,
        x=x[None],
        dl_symbols=dl[None],
        ul_symbols=uls[None],
        tx=tx[None],
        rx=rx[None],
        run_id=run_id,
    )
    assert deserialize_message(data, Pulse) == msg
    back = wire.decode_pulse(serialize_message(msg), **SIZES)
    assert (back.cpi, back.pulse, back.design_id, back.run_id) == (3, 5, design_id, run_id)
    for got, want in ((back.x, x), (back.dl_symbols, dl), (back.ul_symbols, uls), (back.tx, tx), (back.rx, rx)):
        assert got.shape == want.shape and got.tobytes() == want.tobytes()


def test_pulse_with_odd_state_strings_takes_the_exact_path():
    rng = np.random.default_rng(1)
    msg, (x, *_rest) = _typed_pulse(rng, 'abc', run_id='r1')
    msg.state.header.frame_id = 'another_frame'  # fast layout assumes the outer one
    back = wire.decode_pulse(serialize_message(msg), **SIZES)
    np.testing.assert_array_equal(back.x, x)
    assert back.run_id == 'r1'
    msg.state.run_id = 'r2'  # a pulse whose state claims another run: malformed, on either path
    with pytest.raises(MalformedMessage, match='Pulse.state.run_id'):
        wire.decode_pulse(serialize_message(msg), **SIZES)
    msg.state.header.frame_id = 'bs'
    with pytest.raises(MalformedMessage, match='Pulse.state.run_id'):
        wire.decode_pulse(serialize_message(msg), **SIZES)


@pytest.mark.parametrize('observer,n', [('bs', N_RX), ('eve', 1), ('ue', 1)])
@pytest.mark.parametrize('design_id', ['', 'xy', 'proposed-0123456789ab'])
@pytest.mark.parametrize('run_id', ['', 'ru', '20261215-004312-3fa2c1'])
def test_observation_bytes_equal_rclpy(observer, n, design_id, run_id):
    rng = np.random.default_rng(n)
    samples, pos = _c(rng, n), rng.standard_normal(3)
    comb = complex(samples[0] * 0.5)
    ref = complex(_c(rng, 1)[0]) if observer == 'eve' else None  # Eve's direct-path sample
    msg = Observation(
        header=convert.header(1.5),
        run_id=run_id,
        cpi=7,
        pulse=15,
        n_pulses=L,
        observer=observer,
        observer_index=3,
        observer_position_m=convert.float64_to_seq(pos),
        samples=convert.complex_to_msg(samples),
        combined=convert.complex_to_msg(comb),
        design_id=design_id,
        reference=convert.complex_to_msg(np.zeros(0, complex) if ref is None else np.array([ref])),
    )
    data = wire.encode_observation(
        stamp=(1, 500_000_000),
        frame_id='bs',
        cpi=7,
        pulse=15,
        n_pulses=L,
        observer=observer,
        observer_index=3,
        position_m=pos,
        samples=samples,
        combined=comb,
        design_id=design_id,
        reference=ref,
        run_id=run_id,
    )
    assert deserialize_message(data, Observation) == msg
    back = wire.decode_observation(serialize_message(msg), n_pulses=L, n_samples=n, observer=observer)
    assert (back.cpi, back.pulse, back.observer_index, back.design_id, back.reference, back.run_id) == (
        7,
        15,
        3,
        design_id,
        ref,
        run_id,
    )
    scalar = wire.decode_observation_scalar(serialize_message(msg), n_pulses=L, n_samples=n, observer=observer)
    assert scalar == (7, 15, 3, comb, design_id, ref, run_id)
    assert wire.run_id_reader(wire.OBSERVATION_TYPE)(serialize_message(msg)) == run_id.encode()
    assert back.samples.tobytes() == samples.tobytes() and back.combined == comb
    np.testing.assert_array_equal(back.position_m, pos)
    assert wire.peek_cpi(data) == 7


def test_ma_state_bytes_equal_rclpy():
    rng = np.random.default_rng(2)
    tx, rx = rng.random((N_TX, 3)), rng.random((N_RX, 3))
    msg = _typed_state(tx, rx, cpi=1, pulse=2, design_id='d-1', t=0.5)
    msg.run_id = 'run-x'
    (data,) = wire.encode_ma_states(
        run_id='run-x',
        stamps=(np.array([0]), np.array([500_000_000])),
        frame_id='bs',
        cpi=1,
        pulses=np.array([2]),
        design_id='d-1',
        tx=tx[None],
        rx=rx[None],
    )
    assert deserialize_message(data, MAState) == msg


def test_batch_encoders_equal_rclpy_message_by_message():
    """One call encodes a CPI's messages of one kind; each equals rclpy's message for its pulse."""
    RUN = '20261215-004312-3fa2c1'
    rng = np.random.default_rng(4)
    n, t = 5, 0.25 + 1e-4 * np.arange(5)
    stamps, pulses = wire.sim_stamps(t), np.arange(3, 3 + n)
    x, dl = _c(rng, (n, N_TX)), _c(rng, (n, K_DL))
    tx, rx = rng.uniform(-0.1, 0.1, (n, N_TX, 3)), rng.uniform(-0.1, 0.1, (n, N_RX, 3))
    y, pos = _c(rng, (n, N_RX)), rng.standard_normal(3)
    got_pulses = wire.encode_pulses(
        stamps=stamps,
        frame_id='bs',
        cpi=9,
        pulses=pulses,
        n_pulses=L,
        design_id='d-7',
        run_id=RUN,
        x=x,
        dl_symbols=dl,
        ul_symbols=np.zeros((n, 0), complex),
        tx=tx,
        rx=rx,
    )
    got_states = wire.encode_ma_states(
        stamps=stamps, frame_id='bs', cpi=9, pulses=pulses, design_id='d-7', tx=tx, rx=rx, run_id=RUN
    )
    got_obs = wire.encode_observations(
        stamps=stamps,
        frame_id='bs',
        cpi=9,
        pulses=pulses,
        n_pulses=L,
        observer='bs',
        observer_index=0,
        position_m=pos,
        samples=y,
        combined=y[:, 2],
        design_id='d-7',
        run_id=RUN,
    )
    assert len(got_pulses) == len(got_states) == len(got_obs) == n
    for i in range(n):
        assert wire.sim_stamp(t[i]) == (stamps[0][i], stamps[1][i])
        state = _typed_state(tx[i], rx[i], cpi=9, pulse=int(pulses[i]), design_id='d-7', t=t[i])
        state.run_id = RUN
        assert deserialize_message(got_states[i], MAState) == state
        assert deserialize_message(got_pulses[i], Pulse) == Pulse(
            header=convert.header(t[i]),
            run_id=RUN,
            cpi=9,
            pulse=int(pulses[i]),
            n_pulses=L,
            design_id='d-7',
            x=convert.complex_to_msg(x[i]),
            dl_symbols=convert.complex_to_msg(dl[i]),
            ul_symbols=convert.complex_to_msg(np.zeros(0, complex)),
            state=state,
        )
        assert deserialize_message(got_obs[i], Observation) == Observation(
            header=convert.header(t[i]),
            run_id=RUN,
            cpi=9,
            pulse=int(pulses[i]),
            n_pulses=L,
            observer='bs',
            observer_index=0,
            observer_position_m=convert.float64_to_seq(pos),
            samples=convert.complex_to_msg(y[i]),
            combined=convert.complex_to_msg(y[i, 2:3]),
            design_id='d-7',
            reference=convert.complex_to_msg(np.zeros(0, complex)),
        )
    got_eve = wire.encode_observations(
        stamps=stamps,
        frame_id='bs',
        cpi=9,
        pulses=pulses,
        n_pulses=L,
        observer='eve',
        observer_index=4,
        position_m=pos,
        samples=y[:, :1],
        combined=y[:, 0],
        design_id='d-7',
        reference=y[:, 3:4],
    )
    for i in range(n):
        assert deserialize_message(got_eve[i], Observation).reference == convert.complex_to_msg(y[i, 3:4])
        back = wire.decode_observation_scalar(got_eve[i], n_pulses=L, n_samples=1, observer='eve')
        assert back.reference == y[i, 3] and back.combined == y[i, 0]


def _eve_observation(**changes) -> Observation:
    msg = Observation(
        header=convert.header(0.5),
        cpi=2,
        pulse=3,
        n_pulses=L,
        observer='eve',
        observer_index=1,
        observer_position_m=convert.float64_to_seq(np.array([14.0, 0.0, 0.0])),
        samples=convert.complex_to_msg(np.array([1 + 2j])),
        combined=convert.complex_to_msg(np.array([1 + 2j])),
        design_id='d',
        reference=convert.complex_to_msg(np.array([0.5 - 1j])),
    )
    for key, value in changes.items():
        setattr(msg, key, value)
    return msg


def test_observation_reference_unset_or_empty_reads_as_none_and_bad_ones_are_rejected():
    # a typed message that leaves the field unset (shape []) and one with no sample (shape [0])
    unset = serialize_message(_eve_observation(reference=ComplexArray()))
    with_ref = serialize_message(_eve_observation())
    without = serialize_message(_eve_observation(reference=convert.complex_to_msg(np.zeros(0, complex))))
    for data in (unset, without):
        for decode in (wire.decode_observation, wire.decode_observation_scalar):
            assert decode(data, n_pulses=L, n_samples=1, observer='eve').reference is None
    assert wire.decode_observation_scalar(with_ref, n_pulses=L, n_samples=1, observer='eve').reference == 0.5 - 1j
    two = serialize_message(_eve_observation(reference=convert.complex_to_msg(np.array([1.0, 2.0]))))
    nan = serialize_message(_eve_observation(reference=convert.complex_to_msg(np.array([complex('nan')]))))
    for data in (two, nan):
        with pytest.raises(MalformedMessage, match='reference'):
            wire.decode_observation_scalar(data, n_pulses=L, n_samples=1, observer='eve')


def _bad(mutate):
    msg, _ = _typed_pulse(np.random.default_rng(3), 'abc')
    mutate(msg)
    return serialize_message(msg)


@pytest.mark.parametrize(
    'mutate,field',
    [
        (lambda m: m.x.re.pop(), 'Pulse.x'),  # wrong array length
        (lambda m: m.x.im.__setitem__(2, float('nan')), 'Pulse.x'),  # NaN
        (lambda m: m.dl_symbols.re.__setitem__(0, float('inf')), 'Pulse.dl_symbols'),
        (lambda m: setattr(m, 'x', convert.complex_to_msg(np.ones(N_TX + 1))), 'Pulse.x'),  # wrong shape
        (lambda m: setattr(m, 'ul_symbols', convert.complex_to_msg(np.ones(K_UL + 3))), 'Pulse.ul_symbols'),
        (lambda m: m.state.tx_positions_m.pop(), 'Pulse.state.tx_positions_m'),
        (lambda m: m.state.rx_positions_m.__setitem__(4, float('nan')), 'Pulse.state.rx_positions_m'),
        (lambda m: setattr(m, 'pulse', L), 'Pulse.pulse'),
        (lambda m: setattr(m, 'n_pulses', L + 1), 'Pulse.n_pulses'),
        (lambda m: setattr(m.state, 'pulse', 0), 'Pulse.state'),
    ],
)
def test_malformed_pulse_rejected(mutate, field):
    with pytest.raises(MalformedMessage) as err:
        wire.decode_pulse(_bad(mutate), **SIZES)
    assert err.value.field.startswith(field)


def test_truncated_and_garbage_rejected():
    good = _bad(lambda m: None)
    for data in (good[:40], good[:-30], b'', b'\x01\x00\x00\x00' + good[4:], bytes(100)):
        with pytest.raises(MalformedMessage):
            wire.decode_pulse(data, **SIZES)
    obs = wire.encode_observation(
        stamp=(0, 0),
        frame_id='bs',
        cpi=0,
        pulse=0,
        n_pulses=L,
        observer='eve',
        observer_index=0,
        position_m=np.zeros(3),
        samples=np.ones(1),
        combined=1,
        design_id='d',
    )
    for data in (obs[:-5], obs[:30]):
        with pytest.raises(MalformedMessage):
            wire.decode_observation(data, n_pulses=L, n_samples=1)
    with pytest.raises(MalformedMessage, match='observer'):
        wire.decode_observation(obs, n_pulses=L, n_samples=1, observer='bs')
    with pytest.raises(MalformedMessage):
        wire.decode_observation(obs, n_pulses=L, n_samples=6)
    for data in (obs[:-5], obs[:30]):
        with pytest.raises(MalformedMessage):
            wire.decode_observation_scalar(data, n_pulses=L, n_samples=1, observer='eve')
    nan = wire.encode_observation(
        stamp=(0, 0),
        frame_id='bs',
        cpi=0,
        pulse=0,
        n_pulses=L,
        observer='eve',
        observer_index=0,
        position_m=np.zeros(3),
        samples=np.ones(1),
        combined=np.nan,
        design_id='d',
    )
    with pytest.raises(MalformedMessage, match='combined'):
        wire.decode_observation_scalar(nan, n_pulses=L, n_samples=1, observer='eve')
    with pytest.raises(MalformedMessage, match='observer'):
        wire.decode_observation_scalar(obs, n_pulses=L, n_samples=1, observer='ue')


# ------------------------------------------------------------------------------ CpiAssembler
def _feed(asm, cpi, pulses, part='p'):
    out = []
    for l in pulses:
        out += asm.add(cpi, l, part, (cpi, l))
    return out


def test_assembler_complete_cpis_close_at_once():
    asm = CpiAssembler(4, ('p',))
    assert _feed(asm, 0, range(3)) == []
    (c,) = _feed(asm, 0, [3])
    assert (c.cpi, c.received, c.complete, c.malformed, c.out_of_order) == (0, 4, True, 0, 0)
    assert [v for v in c.parts['p']] == [(0, l) for l in range(4)]


def test_assembler_losses_gaps_late_and_duplicates():
    asm = CpiAssembler(4, ('p',), max_open=2)
    _feed(asm, 0, [0, 1, 3])  # pulse 2 of CPI 0 lost
    out = _feed(asm, 1, [0, 0, 1, 2, 3])  # a duplicate; CPI 1 completes
    assert [(c.cpi, c.received, c.out_of_order) for c in out] == [(1, 4, 1)]
    out = _feed(asm, 3, [0])  # CPI 2 skipped entirely; CPI 0 now 3 behind: closed
    assert [(c.cpi, c.received, c.complete) for c in out] == [(0, 3, False)]
    out = _feed(asm, 4, [0])
    assert [(c.cpi, c.received) for c in out] == [(2, 0)]
    out = _feed(asm, 0, [2])  # too late: counted on the next CPI to close
    out += _feed(asm, 3, [1, 2, 3])
    assert [(c.cpi, c.complete, c.out_of_order) for c in out] == [(3, True, 1)]
    asm.malformed(4)
    asm.malformed(None)
    (c,) = asm.expire(now=1e18)
    assert (c.cpi, c.received, c.malformed) == (4, 1, 2)


def test_assembler_two_streams_one_lagging():
    """ue_rx: pulses run ahead of the channel's observations; CPIs wait for the slow stream."""
    asm = CpiAssembler(2, ('sym', 'obs'), max_open=2)
    out = []
    for k in range(6):
        out += _feed(asm, k, [0, 1], 'sym')
    assert out == []  # obs stream has not moved on: nothing closes
    out = []
    for k in range(6):
        out += _feed(asm, k, [0, 1], 'obs')
    assert [(c.cpi, c.complete) for c in out] == [(k, True) for k in range(6)]
    assert all(c.present().all() for c in out)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 7), st.sampled_from(('sym', 'obs')), st.sampled_from(('batch', 'malformed'))),
        max_size=40,
    )
)
def test_assembler_a_batch_is_its_pulses_in_order(events):
    """`add_cpi` (a CPI transport's batch, a reference's L symbols) closes the same CPIs with the
    same counts as the batch's L pulses added one by one in order, whatever came before: CPIs
    out of order, repeated (duplicates), too late, skipped, malformed messages between them."""
    L = 4
    batch, by_pulse = CpiAssembler(L, ('sym', 'obs'), max_open=2), CpiAssembler(L, ('sym', 'obs'), max_open=2)
    for cpi, part, kind in events:
        if kind == 'malformed':
            assert batch.malformed(cpi) == by_pulse.malformed(cpi) == []
            continue
        values = [(cpi, l) for l in range(L)]
        assert batch.add_cpi(cpi, part, values) == _feed(by_pulse, cpi, range(L), part), (cpi, part)
    assert batch.expire(now=1e18) == by_pulse.expire(now=1e18)


def test_assembler_keeps_a_batch_only_where_its_values_fill_the_part():
    """`add_cpi`'s ``batch`` comes out in the closed CPI's ``batches`` when its L values are the
    part's slots; not when a slot held another value first (a duplicate), nor for parts added
    pulse by pulse (the consumer then stacks the slots)."""
    L = 3
    asm = CpiAssembler(L, ('pulse', 'obs'))
    arrays = object()
    values = [('a', l) for l in range(L)]
    assert asm.add_cpi(0, 'pulse', values, batch=arrays) == []
    [closed] = _feed(asm, 0, range(L), 'obs')
    assert closed.complete and closed.batches == {'pulse': arrays}
    assert closed.parts['pulse'] == values
    asm.add(1, 0, 'pulse', 'first')  # pulse 0 of CPI 1 came alone before its batch
    asm.add_cpi(1, 'pulse', values, batch=arrays)
    [closed] = _feed(asm, 1, range(L), 'obs')
    assert closed.batches == {} and closed.parts['pulse'] == ['first', *values[1:]] and closed.out_of_order == 1


@pytest.mark.parametrize('design_id', ['x', 'b1-', 'proposed-0123456789ab'])
@pytest.mark.parametrize('scheme', ['b1', 'proposed', 'abc'])
def test_peek_design_reads_id_and_valid_from(design_id, scheme):
    from maisac_ros.config import load_config
    from maisac_ros.model.design import initial_design
    from maisac_ros.ros.convert import design_to_msg

    msg = design_to_msg(initial_design(load_config(), 0.2, 42), valid_from_cpi=77, stamp_s=0.5, design_id=design_id)
    msg.scheme = scheme
    assert wire.peek_design(serialize_message(msg)) == (design_id, 77, '', False)
    msg.run_id = scheme + '-run'
    assert wire.peek_design(serialize_message(msg)) == (design_id, 77, scheme + '-run', False)
    msg.held = True  # the design in force, re-sent for a late replan
    assert wire.peek_design(serialize_message(msg)) == (design_id, 77, scheme + '-run', True)
    assert wire.peek_design(b'\x00\x01\x00\x00') is None


@pytest.mark.parametrize('node', ['', '/a', '/channel', '/eve_paper', '/bs_sensing_2'])
@pytest.mark.parametrize('complete', [True, False])
@pytest.mark.parametrize('run_id', ['', '20261215-004312-3fa2c1'])
@pytest.mark.parametrize('held', [False, True])
def test_cpi_status_bytes_equal_rclpy(node, complete, run_id, held):
    from maisac_msgs.msg import CpiStatus

    msg = CpiStatus(
        header=convert.header(0.0032),
        run_id=run_id,
        foreign_messages=9,
        cpi=77,
        node=node,
        pulses_expected=L,
        pulses_received=14,
        pulses_dropped_malformed=1,
        pulses_out_of_order=2,
        complete=complete,
        design_held=held,
    )
    data = wire.encode_cpi_status(
        stamp=(msg.header.stamp.sec, msg.header.stamp.nanosec),
        frame_id='bs',
        cpi=77,
        node=node,
        pulses_expected=L,
        pulses_received=14,
        pulses_dropped_malformed=1,
        pulses_out_of_order=2,
        complete=complete,
        run_id=run_id,
        foreign_messages=9,
        design_held=held,
    )
    assert deserialize_message(data, CpiStatus) == msg
    assert wire.decode_cpi_status(serialize_message(msg)) == (77, node, L, 14, 1, 2, complete, run_id, 9, held)
    for bad in (data[:20], data[:-3], b'', bytes(60)):
        with pytest.raises(MalformedMessage):
            wire.decode_cpi_status(bad)


@pytest.mark.parametrize('design_id', ['', 'x', 'abc', 'proposed-0123456789ab'])
def test_peek_reference_reads_design_and_cpi(design_id):
    from maisac_msgs.msg import ProbingReference

    msg = ProbingReference(
        header=convert.header(1.0),
        design_id=design_id,
        cpi=123,
        code=convert.complex_to_msg(np.exp(1j * np.arange(L))),
        sensing_norm=0.4,
        pri_s=1e-4,
    )
    assert wire.peek_reference(serialize_message(msg)) == (design_id, 123, '', False)
    msg.run_id = 'r' + design_id
    assert wire.peek_reference(serialize_message(msg)) == (design_id, 123, 'r' + design_id, False)
    msg.design_held = True
    assert wire.peek_reference(serialize_message(msg)) == (design_id, 123, 'r' + design_id, True)
    assert wire.peek_reference(b'\x00\x01\x00\x00') is None

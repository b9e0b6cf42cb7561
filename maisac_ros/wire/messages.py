"""The per-message fast path: CDR encode/decode of the per-pulse messages (Pulse, MAState,
Observation) and of the per-CPI CpiStatus, the CPI transport's batches (PulseCpi, MAStateCpi,
ObservationCpi: encoded here, read by `maisac_ros.wire.cpi_batches`); header peeks of the
ProbingReference and Design.

The per-pulse topics carry five messages per pulse; through rclpy's typed path each costs
25-55 µs to build or deserialise plus as much again to convert to numpy, which caps the graph
at a few thousand pulses/s. The nodes therefore publish pre-serialised CDR bytes
(``publisher.publish(bytes)``) and subscribe with ``raw=True``, using this module. The bytes
are what rclpy produces for the same message (:mod:`maisac_ros.wire.layout`);
``tests/ros/test_nodes_wire.py`` checks both directions against ``rclpy.serialization``,
``tests/ros/test_codec_from_msg.py`` every message of maisac_msgs, ``benchmarks/bench_codec.py``
times them against rclpy, mcap-ros2-support and rosbags. The statuses (every consumer, every CPI)
and the probing reference (every CPI; its code changes only with the design) go the same way;
messages of every other type go through rclpy (:mod:`maisac_ros.ros.convert` builds them).

This is a thin layer on the layouts: what each message's layout is for the scenario's sizes
(`_pulse_spec`, `_observation_spec`, ...), and which fields the nodes fill or read. A field
added to a .msg needs no edit here: it is encoded as its default until an encoder fills it, and
skipped by the decoders until one reads it. The module's functions are those of `installed`, the
:class:`Codec` over the installed .msg files; a `Codec` over other files
(``Codec(MsgDefinitions([prefix, ...]))``) is how the tests try modified ones.

Encoding is per CPI: one numpy record per message, all L messages of one kind filled in one
pass, then sliced into bytes. Decoding takes the layout compiled for the buffer's string lengths
(remembered by buffer length, so the hot path reads none), checks every count and fixed content
and that every float is finite in one ``unpack``, and otherwise hands the buffer to the
field-by-field reader (:class:`~maisac_ros.wire.cdr.FieldReader`), whose values are checked by
the rules of :mod:`maisac_ros.wire.values` and raise :class:`MalformedMessage` naming the field;
trailing bytes are ignored (rclpy's own buffers may carry some).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np

from maisac_ros.config import Config
from maisac_ros.wire import cdr
from maisac_ros.wire.cdr import FieldReader
from maisac_ros.wire.definitions import MsgDefinitions
from maisac_ros.wire.layout import (
    ENCAPSULATION,
    U32,
    FastReader,
    Layout,
    Peeker,
    compile_layout,
    decode_text,
    spec_key,
)
from maisac_ros.wire.values import MalformedMessage, check_index, complex_array, positions

__all__ = [
    'CPI_STATUS_TYPE',
    'DESIGN_TYPE',
    'FRAME_ID',
    'MA_STATE_CPI_TYPE',
    'MA_STATE_TYPE',
    'OBSERVATION_CPI_TYPE',
    'OBSERVATION_TYPE',
    'PROBING_REFERENCE_TYPE',
    'PULSE_CPI_TYPE',
    'PULSE_TYPE',
    'Codec',
    'CpiStatusData',
    'ObservationData',
    'ObservationScalar',
    'PulseData',
    'cpi_end_stamp',
    'decode_cpi_status',
    'decode_message',
    'decode_observation',
    'decode_observation_scalar',
    'decode_pulse',
    'encode_cpi_status',
    'encode_ma_state_cpi',
    'encode_ma_states',
    'encode_message',
    'encode_observation',
    'encode_observation_cpi',
    'encode_observation_cpis',
    'encode_observations',
    'encode_pulse_cpi',
    'encode_pulses',
    'installed',
    'observation_cpi_spec',
    'peek_cpi',
    'peek_design',
    'peek_reference',
    'pulse_cpi_spec',
    'run_id_of',
    'run_id_reader',
    'sim_stamp',
    'sim_stamps',
]

PULSE_TYPE = 'maisac_msgs/msg/Pulse'
PULSE_CPI_TYPE = 'maisac_msgs/msg/PulseCpi'
MA_STATE_CPI_TYPE = 'maisac_msgs/msg/MAStateCpi'
OBSERVATION_CPI_TYPE = 'maisac_msgs/msg/ObservationCpi'
MA_STATE_TYPE = 'maisac_msgs/msg/MAState'
OBSERVATION_TYPE = 'maisac_msgs/msg/Observation'
CPI_STATUS_TYPE = 'maisac_msgs/msg/CpiStatus'
PROBING_REFERENCE_TYPE = 'maisac_msgs/msg/ProbingReference'
DESIGN_TYPE = 'maisac_msgs/msg/Design'

#: Frame of every position in the emulator: the BS at the origin (docs/model.md §2).
FRAME_ID = 'bs'


def sim_stamp(t_s: float) -> tuple[int, int]:
    """Simulated time [s] -> (sec, nanosec), rounded like ``convert.stamp_from_seconds``."""
    return divmod(round(float(t_s) * 1e9), 1_000_000_000)


def sim_stamps(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Simulated times [s] (n,) -> (sec, nanosec) arrays, rounded like `sim_stamp`."""
    sec, nsec = np.divmod(np.round(np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64), 1_000_000_000)
    return sec, nsec


def cpi_end_stamp(config: Config, cpi: int) -> float:
    """Simulated end of CPI ``cpi`` [s]: (cpi + 1) L T_r (msg_defs/README: stamps)."""
    sc = config.scenario
    return (cpi + 1) * sc.n_pulses * sc.pri_s


_STATUS_COUNTS = ('pulses_expected', 'pulses_received', 'pulses_dropped_malformed', 'pulses_out_of_order')
_STATUS_ENCODED = (
    'header.stamp.sec',
    'header.stamp.nanosec',
    'header.frame_id',
    'cpi',
    'node',
    *_STATUS_COUNTS,
    'complete',
)
#: Filled in by encode_cpi_status when the .msg has them (a Codec over older .msg files, e.g.
#: a bag's schemas, has neither; their values must then be the defaults).
_STATUS_EXTRA = ('run_id', 'foreign_messages', 'design_held')


def _run_sizes(defs: MsgDefinitions, msg_type: str, prefixes: Sequence[str], run_n: int) -> dict[str, int]:
    """The size of every ``<prefix>run_id`` string: none needed for '' (its default), but a
    non-empty run id on a definition without the field is a KeyError naming it."""
    if not run_n:
        return {}
    out = {}
    for prefix in prefixes:
        if not defs.has_field(msg_type, prefix + 'run_id'):
            raise KeyError(f'{msg_type} has no field {prefix + "run_id"!r} (a run id was given)')
        out[prefix + 'run_id'] = run_n
    return out


# ------------------------------------------------------------------------- layout specs
# What the nodes send: the sizes and fixed contents of each layout (everything else follows
# from the .msg files).


def _complex_1d(sizes: dict, fixed: dict, path: str, n: int) -> None:
    """A ComplexArray field of shape [n]."""
    fixed[path + '.shape'] = (n,)
    sizes[path + '.re'] = sizes[path + '.im'] = n


def _ma_state_spec(sizes: dict, fixed: dict, prefix: str, n_tx: int, n_rx: int) -> None:
    sizes[prefix + 'tx_positions_m'] = 3 * n_tx
    sizes[prefix + 'rx_positions_m'] = 3 * n_rx
    fixed[prefix + 'n_tx'] = n_tx
    fixed[prefix + 'n_rx'] = n_rx


def _pulse_spec(n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> tuple[dict, dict]:
    sizes: dict[str, int] = {}
    fixed: dict[str, Any] = {}
    _complex_1d(sizes, fixed, 'x', n_tx)
    _complex_1d(sizes, fixed, 'dl_symbols', k_dl)
    _complex_1d(sizes, fixed, 'ul_symbols', k_ul)
    _ma_state_spec(sizes, fixed, 'state.', n_tx, n_rx)
    return sizes, fixed


def _observation_spec(n_samples: int, n_reference: int | None = None) -> tuple[dict, dict]:
    """``n_reference``: 1 for Eve's direct-path sample (docs/model.md §9), 0 for the BS's and UEs';
    None (the readers): its sizes are read from the buffer and checked by `_reference_value`."""
    sizes: dict[str, int] = {'observer_position_m': 3}
    fixed: dict[str, Any] = {}
    _complex_1d(sizes, fixed, 'samples', n_samples)
    _complex_1d(sizes, fixed, 'combined', 1)
    if n_reference is not None:
        _complex_1d(sizes, fixed, 'reference', n_reference)
    return sizes, fixed


def _complex_nd(sizes: dict, fixed: dict, path: str, shape: tuple[int, ...]) -> None:
    """A ComplexArray field of any shape (the CPI transport's: pulses outermost)."""
    fixed[path + '.shape'] = shape
    sizes[path + '.re'] = sizes[path + '.im'] = int(np.prod(shape))


def _ma_state_cpi_spec(sizes: dict, fixed: dict, prefix: str, n_pulses: int, n_tx: int, n_rx: int) -> None:
    sizes[prefix + 'tx_positions_m'] = 3 * n_pulses * n_tx
    sizes[prefix + 'rx_positions_m'] = 3 * n_pulses * n_rx
    fixed[prefix + 'n_pulses'] = n_pulses
    fixed[prefix + 'n_tx'] = n_tx
    fixed[prefix + 'n_rx'] = n_rx


def pulse_cpi_spec(n_pulses: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> tuple[dict, dict]:
    """A PulseCpi's array sizes and fixed contents (shapes, counts) for these sizes."""
    sizes: dict[str, int] = {}
    fixed: dict[str, Any] = {'n_pulses': n_pulses}
    _complex_nd(sizes, fixed, 'x', (n_pulses, n_tx))
    _complex_nd(sizes, fixed, 'dl_symbols', (n_pulses, k_dl))
    _complex_nd(sizes, fixed, 'ul_symbols', (n_pulses, k_ul))
    _ma_state_cpi_spec(sizes, fixed, 'state.', n_pulses, n_tx, n_rx)
    return sizes, fixed


def observation_cpi_spec(n_pulses: int, n_samples: int, n_reference: int) -> tuple[dict, dict]:
    """An ObservationCpi's array sizes and fixed contents; ``n_reference``: L (Eve's direct-path
    samples) or 0 (the BS's and UEs')."""
    sizes: dict[str, int] = {'observer_position_m': 3}
    fixed: dict[str, Any] = {'n_pulses': n_pulses}
    _complex_nd(sizes, fixed, 'samples', (n_pulses, n_samples))
    _complex_nd(sizes, fixed, 'combined', (n_pulses,))
    _complex_nd(sizes, fixed, 'reference', (n_reference,))
    return sizes, fixed


def _strings(**byte_counts: int) -> dict[str, int]:
    """String sizes by path; ``__`` in a keyword stands for the path's dot."""
    return {name.replace('__', '.'): n for name, n in byte_counts.items()}


@lru_cache(maxsize=256)
def _pulse_layout(
    defs: MsgDefinitions, frame_n: int, design_n: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int, run_n: int = 0
) -> Layout:
    sizes, fixed = _pulse_spec(n_tx, n_rx, k_dl, k_ul)
    sizes |= _strings(
        header__frame_id=frame_n, design_id=design_n, state__header__frame_id=frame_n, state__design_id=design_n
    )
    sizes |= _run_sizes(defs, PULSE_TYPE, ('', 'state.'), run_n)
    return compile_layout(defs, PULSE_TYPE, spec_key(sizes), spec_key(fixed))


@lru_cache(maxsize=256)
def _ma_state_layout(defs: MsgDefinitions, frame_n: int, design_n: int, n_tx: int, n_rx: int, run_n: int = 0) -> Layout:
    sizes: dict[str, int] = _strings(header__frame_id=frame_n, design_id=design_n)
    sizes |= _run_sizes(defs, MA_STATE_TYPE, ('',), run_n)
    fixed: dict[str, Any] = {}
    _ma_state_spec(sizes, fixed, '', n_tx, n_rx)
    return compile_layout(defs, MA_STATE_TYPE, spec_key(sizes), spec_key(fixed))


@lru_cache(maxsize=256)
def _observation_layout(
    defs: MsgDefinitions,
    frame_n: int,
    observer_n: int,
    n_samples: int,
    design_n: int,
    n_reference: int,
    run_n: int = 0,
) -> Layout:
    sizes, fixed = _observation_spec(n_samples, n_reference)
    sizes |= _strings(header__frame_id=frame_n, observer=observer_n, design_id=design_n)
    sizes |= _run_sizes(defs, OBSERVATION_TYPE, ('',), run_n)
    return compile_layout(defs, OBSERVATION_TYPE, spec_key(sizes), spec_key(fixed))


@lru_cache(maxsize=256)
def _pulse_cpi_layout(
    defs: MsgDefinitions,
    frame_n: int,
    design_n: int,
    run_n: int,
    n_pulses: int,
    n_tx: int,
    n_rx: int,
    k_dl: int,
    k_ul: int,
) -> Layout:
    sizes, fixed = pulse_cpi_spec(n_pulses, n_tx, n_rx, k_dl, k_ul)
    sizes |= _strings(
        header__frame_id=frame_n, design_id=design_n, state__header__frame_id=frame_n, state__design_id=design_n
    )
    sizes |= _run_sizes(defs, PULSE_CPI_TYPE, ('', 'state.'), run_n)
    return compile_layout(defs, PULSE_CPI_TYPE, spec_key(sizes), spec_key(fixed))


@lru_cache(maxsize=256)
def _ma_state_cpi_layout(
    defs: MsgDefinitions, frame_n: int, design_n: int, run_n: int, n_pulses: int, n_tx: int, n_rx: int
) -> Layout:
    sizes: dict[str, int] = _strings(header__frame_id=frame_n, design_id=design_n)
    sizes |= _run_sizes(defs, MA_STATE_CPI_TYPE, ('',), run_n)
    fixed: dict[str, Any] = {}
    _ma_state_cpi_spec(sizes, fixed, '', n_pulses, n_tx, n_rx)
    return compile_layout(defs, MA_STATE_CPI_TYPE, spec_key(sizes), spec_key(fixed))


@lru_cache(maxsize=256)
def _observation_cpi_layout(
    defs: MsgDefinitions,
    frame_n: int,
    observer_n: int,
    design_n: int,
    run_n: int,
    n_pulses: int,
    n_samples: int,
    n_reference: int,
) -> Layout:
    sizes, fixed = observation_cpi_spec(n_pulses, n_samples, n_reference)
    sizes |= _strings(header__frame_id=frame_n, observer=observer_n, design_id=design_n)
    sizes |= _run_sizes(defs, OBSERVATION_CPI_TYPE, ('',), run_n)
    return compile_layout(defs, OBSERVATION_CPI_TYPE, spec_key(sizes), spec_key(fixed))


@lru_cache(maxsize=256)
def _cpi_status_packer(
    defs: MsgDefinitions, frame_n: int, node_n: int, run_n: int = 0
) -> tuple[Callable[..., bytes], tuple[str, ...]]:
    """(packer of `_STATUS_ENCODED` + the fields of `_STATUS_EXTRA` the .msg has, those fields)."""
    sizes = _strings(header__frame_id=frame_n, node=node_n) | _run_sizes(defs, CPI_STATUS_TYPE, ('',), run_n)
    c = compile_layout(defs, CPI_STATUS_TYPE, spec_key(sizes), ())
    extra = tuple(f for f in _STATUS_EXTRA if f in c.index)
    return c.packer(_STATUS_ENCODED + extra), extra


@lru_cache(maxsize=64)
def _pulse_reader(defs: MsgDefinitions, n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> FastReader:
    """Pulses with no UL symbols (bs_tx draws none) or K_UL of them."""
    return FastReader(defs, PULSE_TYPE, [_pulse_spec(n_tx, n_rx, k_dl, ul) for ul in dict.fromkeys((0, k_ul))])


@lru_cache(maxsize=64)
def _observation_reader(defs: MsgDefinitions, n_samples: int) -> FastReader:
    """Observations with any reference (Eve's one sample, none, unset): `_reference_value` checks it."""
    return FastReader(defs, OBSERVATION_TYPE, [_observation_spec(n_samples)])


@lru_cache(maxsize=4)
def _cpi_status_reader(defs: MsgDefinitions) -> FastReader:
    return FastReader(defs, CPI_STATUS_TYPE, [({}, {})])


# ------------------------------------------------------------------------- encoder values


def _run_values(prefix: str, run_id: bytes) -> dict:
    """The run id's value, if any ('' is the layout's default: no value, no field needed)."""
    return {prefix + 'run_id': run_id} if run_id else {}


def _stamp_values(prefix: str, stamps: tuple[np.ndarray, np.ndarray]) -> dict:
    return {prefix + 'header.stamp.sec': stamps[0], prefix + 'header.stamp.nanosec': stamps[1]}


def _complex_values(path: str, z: np.ndarray) -> dict:
    """(n, m) complex -> the re/im runs of a 1-D ComplexArray field of length m (none if m = 0)."""
    return {path + '.re': z.real, path + '.im': z.imag} if z.shape[-1] else {}


def _ma_state_values(
    prefix: str, stamps, frame_id: bytes, cpi, pulses, design_id: bytes, tx, rx, run_id: bytes = b''
) -> dict:
    n = tx.shape[0]
    return {
        **_run_values(prefix, run_id),
        **_stamp_values(prefix, stamps),
        prefix + 'header.frame_id': frame_id,
        prefix + 'cpi': cpi,
        prefix + 'pulse': pulses,
        prefix + 'design_id': design_id,
        prefix + 'tx_positions_m': tx.reshape(n, -1),
        prefix + 'rx_positions_m': rx.reshape(n, -1),
    }


def _one_message(z: np.ndarray) -> np.ndarray:
    """A CPI batch's array of any shape as the one row of `_complex_values` (one message)."""
    return np.reshape(z, (1, -1))


def _ma_state_cpi_values(
    prefix: str,
    stamps: tuple[np.ndarray, np.ndarray],
    frame_id: bytes,
    cpi: int,
    design_id: bytes,
    tx,
    rx,
    run_id: bytes,
) -> dict:
    return {
        **_run_values(prefix, run_id),
        **_stamp_values(prefix, stamps),
        prefix + 'header.frame_id': frame_id,
        prefix + 'cpi': cpi,
        prefix + 'design_id': design_id,
        prefix + 'tx_positions_m': np.asarray(tx, np.float64).ravel(),
        prefix + 'rx_positions_m': np.asarray(rx, np.float64).ravel(),
    }


# ------------------------------------------------------------------------- decoded data
class PulseData(NamedTuple):
    """A decoded, validated Pulse (``ul_symbols`` may be empty: bs_tx does not draw them).

    A NamedTuple, like `ObservationScalar`: the CPI transport's reader makes L of them a CPI, and a
    frozen dataclass's construction cost three times as much."""

    cpi: int
    pulse: int
    design_id: str
    x: np.ndarray  # (N_tx,) complex
    dl_symbols: np.ndarray  # (K_dl,) complex
    ul_symbols: np.ndarray  # (K_ul,) or (0,) complex
    tx: np.ndarray  # (N_tx, 3) [m]
    rx: np.ndarray  # (N_rx, 3) [m]
    run_id: str = ''  # of the Pulse (its state's must be the same)


@dataclass(frozen=True)
class ObservationData:
    """A decoded, validated Observation."""

    cpi: int
    pulse: int
    observer: str
    observer_index: int
    position_m: np.ndarray  # (3,) [m]
    samples: np.ndarray  # (N,) complex
    combined: complex
    design_id: str
    reference: complex | None = None  # Eve's direct-path sample r_E[l]; None for BS, UE
    run_id: str = ''


_PULSE_INDEX = ('cpi', 'pulse', 'n_pulses', 'state.cpi', 'state.pulse')


class ObservationScalar(NamedTuple):
    """What the DD-map and SINR consumers use of an Observation (checked like `decode_observation`)."""

    cpi: int
    pulse: int
    observer_index: int
    combined: complex
    design_id: str
    reference: complex | None = None  # Eve's direct-path sample r_E[l]; None for BS, UE
    run_id: str = ''


def run_id_of(c: Layout, t: tuple, prefix: str = '') -> str:
    """The run id of a decoded tuple ('' if the layout's .msg has no run id)."""
    i = c.index.get(prefix + 'run_id')
    return '' if i is None else decode_text(t[i])


_OBSERVATION_SCALAR = ('cpi', 'pulse', 'observer_index', 'combined.re[0]', 'combined.im[0]', 'design_id')


def _reference_value(c: Layout, t: tuple) -> tuple[bool, complex | None]:
    """(readable here, sample) of a fast-decoded Observation's reference: one sample, none (shape
    [0]) or unset (shape [], a typed message without it); anything else is left to the exact
    reader, which names what is wrong."""
    i, dims = c.runs['reference.shape']
    j, n = c.runs['reference.re']
    k, m = c.runs['reference.im']
    if dims == 0 and n == m == 0:
        return True, None
    if dims != 1 or not t[i] == n == m or n > 1:
        return False, None
    return True, (complex(t[j], t[k]) if n else None)


def _fast_observation(
    buf: bytes, defs: MsgDefinitions, n_pulses: int, n_samples: int | None, observer: str | None
) -> tuple[Layout, tuple] | None:
    """(layout, values) when ``buf`` has the expected layout and passes every check; None when the
    exact reader must decide (another layout, a NaN, ...). Raises MalformedMessage for a bad
    index or observer."""
    if n_samples is None:
        return None
    fast = _observation_reader(defs, n_samples).unpack(buf)
    if fast is None or not _reference_value(*fast)[0]:
        return None
    c, t = fast
    check_index('Observation', t[c.index['pulse']], t[c.index['n_pulses']], n_pulses)
    if observer is not None:
        who = c.text(t, 'observer')
        if who != observer:
            raise MalformedMessage('Observation.observer', f'{who!r} != {observer!r}')
    return c, t


def _complex(value: Mapping[str, Any], field: str, expected: tuple[int, ...] | None) -> np.ndarray:
    """A ComplexArray as `cdr.decode` returns it -> complex array, checked (`values.complex_array`)."""
    return complex_array(value['shape'], value['re'], value['im'], field, expected)


def _decode_pulse_exact(
    buf: bytes, defs: MsgDefinitions, n_pulses: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int
) -> PulseData:
    m = FieldReader(buf, 'Pulse').message(defs, PULSE_TYPE, '')
    cpi, pulse, state = m['cpi'], m['pulse'], m['state']
    x = _complex(m['x'], 'Pulse.x', (n_tx,))
    dl = _complex(m['dl_symbols'], 'Pulse.dl_symbols', (k_dl,))
    ul = _complex(m['ul_symbols'], 'Pulse.ul_symbols', None)
    if ul.shape not in ((0,), (k_ul,)):
        raise MalformedMessage('Pulse.ul_symbols', f'shape {ul.shape} is neither (0,) nor ({k_ul},)')
    check_index('Pulse', pulse, m['n_pulses'], n_pulses)
    if (state['cpi'], state['pulse']) != (cpi, pulse):
        raise MalformedMessage('Pulse.state', f'(cpi, pulse) = {(state["cpi"], state["pulse"])} != {(cpi, pulse)}')
    if (state['n_tx'], state['n_rx']) != (n_tx, n_rx):
        raise MalformedMessage('Pulse.state', f'(n_tx, n_rx) = {(state["n_tx"], state["n_rx"])} != {(n_tx, n_rx)}')
    tx = positions(state['tx_positions_m'], (n_tx,), 'Pulse.state.tx_positions_m')
    rx = positions(state['rx_positions_m'], (n_rx,), 'Pulse.state.rx_positions_m')
    run_id = m.get('run_id', '')
    if state.get('run_id', '') != run_id:
        raise MalformedMessage('Pulse.state.run_id', f"{state.get('run_id', '')!r} != the pulse's {run_id!r}")
    return PulseData(cpi, pulse, m['design_id'], x, dl, ul, tx, rx, run_id)


def _decode_observation_exact(
    buf: bytes, defs: MsgDefinitions, n_pulses: int, n_samples: int | None, observer: str | None
) -> ObservationData:
    m = FieldReader(buf, 'Observation').message(defs, OBSERVATION_TYPE, '')
    pos = positions(m['observer_position_m'], (1,), 'Observation.observer_position_m')[0]
    samples = _complex(m['samples'], 'Observation.samples', None if n_samples is None else (n_samples,))
    combined = _complex(m['combined'], 'Observation.combined', (1,))
    reference = None
    if len(m['reference']['shape']) or m['reference']['re'].size or m['reference']['im'].size:
        ref = _complex(m['reference'], 'Observation.reference', None)  # unset (shape []): a typed message without it
        if ref.size > 1:
            raise MalformedMessage('Observation.reference', f'shape {ref.shape}: one sample or none')
        reference = complex(ref.reshape(-1)[0]) if ref.size else None
    check_index('Observation', m['pulse'], m['n_pulses'], n_pulses)
    if observer is not None and m['observer'] != observer:
        raise MalformedMessage('Observation.observer', f'{m["observer"]!r} != {observer!r}')
    return ObservationData(
        m['cpi'],
        m['pulse'],
        m['observer'],
        m['observer_index'],
        pos,
        samples.reshape(-1),
        complex(combined[0]),
        m['design_id'],
        reference,
        m.get('run_id', ''),
    )


class CpiStatusData(NamedTuple):
    """A decoded CpiStatus (header left out)."""

    cpi: int
    node: str
    pulses_expected: int
    pulses_received: int
    pulses_dropped_malformed: int
    pulses_out_of_order: int
    complete: bool
    run_id: str = ''
    foreign_messages: int = 0  # messages of other runs the node dropped so far
    design_held: bool = False  # the CPI went out with the design in force (its replan was late)


_STATUS_DECODED = ('cpi', 'node', *_STATUS_COUNTS, 'complete')


class Codec:
    """The fast CDR codec over one set of .msg definitions (the module's functions are those of
    `installed`, over the installed .msg files; tests build one over modified files)."""

    def __init__(self, definitions: MsgDefinitions) -> None:
        self.definitions = definitions
        # peekers are made at their first message (no .msg file is read before)
        self._peekers: dict[tuple[str, tuple[str, ...]], Peeker] = {}
        self._run_readers: dict[str, Callable[[bytes], bytes | None] | None] = {}

    def _peeker(self, msg_type: str, targets: tuple[str, ...], with_run: bool = False) -> Peeker:
        """The peeker of ``targets`` (and ``run_id`` if asked and the .msg has it)."""
        key = (msg_type, targets)
        peeker = self._peekers.get(key)
        if peeker is None:
            if with_run and self.definitions.has_field(msg_type, 'run_id'):
                targets = (*targets, 'run_id')
            peeker = self._peekers[key] = Peeker(self.definitions, msg_type, targets)
        return peeker

    # ------------------------------------------------------------------ any message
    def encode_message(self, msg_type: str, value: Mapping[str, Any]) -> bytes:
        """CDR bytes of any message from nested values (`maisac_ros.wire.cdr.encode`)."""
        return cdr.encode(self.definitions, msg_type, value)

    def decode_message(self, buf: bytes, msg_type: str) -> dict[str, Any]:
        """Any message's CDR bytes -> nested values (`maisac_ros.wire.cdr.decode`)."""
        return cdr.decode(self.definitions, buf, msg_type)

    # ------------------------------------------------------------------- batch encoders
    # One numpy record per message, a CPI's messages of one kind in one pass (the per-message
    # struct packing cost more than the publishing). Leading axis = message.
    def encode_ma_states(
        self,
        *,
        stamps: tuple[np.ndarray, np.ndarray],
        frame_id: str,
        cpi: int,
        pulses: np.ndarray,
        design_id: str,
        tx: np.ndarray,
        rx: np.ndarray,
        run_id: str = '',
    ) -> list[bytes]:
        """MAState CDR bytes of n pulses. stamps (sec, nanosec) (n,) each, pulses (n,); tx (n, N_tx, 3),
        rx (n, N_rx, 3) [m]; ``run_id`` the run's (storage/runs.py)."""
        fb, db, rb = frame_id.encode(), design_id.encode(), run_id.encode()
        c = _ma_state_layout(self.definitions, len(fb), len(db), tx.shape[1], rx.shape[1], len(rb))
        return c.encode_rows(tx.shape[0], _ma_state_values('', stamps, fb, cpi, pulses, db, tx, rx, rb))

    def encode_pulses(
        self,
        *,
        stamps: tuple[np.ndarray, np.ndarray],
        frame_id: str,
        cpi: int,
        pulses: np.ndarray,
        n_pulses: int,
        design_id: str,
        x: np.ndarray,
        dl_symbols: np.ndarray,
        ul_symbols: np.ndarray,
        tx: np.ndarray,
        rx: np.ndarray,
        run_id: str = '',
    ) -> list[bytes]:
        """Pulse CDR bytes (each with its MAState) of n pulses. x (n, N_tx), symbols (n, K) complex
        (K may be 0); tx (n, N_tx, 3), rx (n, N_rx, 3) [m]; stamps, pulses and run id as
        `encode_ma_states` (the state carries the same run id)."""
        fb, db, rb = frame_id.encode(), design_id.encode(), run_id.encode()
        n, n_tx = tx.shape[:2]
        if x.shape != (n, n_tx):
            raise ValueError(f'x has shape {x.shape} but there are {n} pulses and {n_tx} transmit antennas')
        c = _pulse_layout(
            self.definitions,
            len(fb),
            len(db),
            n_tx,
            rx.shape[1],
            dl_symbols.shape[1],
            ul_symbols.shape[1],
            len(rb),
        )
        return c.encode_rows(
            n,
            {
                **_run_values('', rb),
                **_stamp_values('', stamps),
                'header.frame_id': fb,
                'cpi': cpi,
                'pulse': pulses,
                'n_pulses': n_pulses,
                'design_id': db,
                **_complex_values('x', x),
                **_complex_values('dl_symbols', dl_symbols),
                **_complex_values('ul_symbols', ul_symbols),
                **_ma_state_values('state.', stamps, fb, cpi, pulses, db, tx, rx, rb),
            },
        )

    def encode_observations(
        self,
        *,
        stamps: tuple[np.ndarray, np.ndarray],
        frame_id: str,
        cpi: int,
        pulses: np.ndarray,
        n_pulses: int,
        observer: str,
        observer_index: int,
        position_m: np.ndarray,
        samples: np.ndarray,
        combined: np.ndarray,
        design_id: str,
        reference: np.ndarray | None = None,
        run_id: str = '',
    ) -> list[bytes]:
        """Observation CDR bytes of n pulses of one observer. samples (n, N) complex, combined (n,)
        complex, reference (n, 1) complex (Eve's direct-path samples) or None (shape [0]: BS, UE),
        position (3,) [m]; stamps, pulses and run id as `encode_ma_states`."""
        fb, ob, db, rb = frame_id.encode(), observer.encode(), design_id.encode(), run_id.encode()
        n, n_samples = samples.shape
        reference = np.zeros((n, 0), complex) if reference is None else np.reshape(reference, (n, -1))
        c = _observation_layout(self.definitions, len(fb), len(ob), n_samples, len(db), reference.shape[1], len(rb))
        return c.encode_rows(
            n,
            {
                **_run_values('', rb),
                **_stamp_values('', stamps),
                'header.frame_id': fb,
                'cpi': cpi,
                'pulse': pulses,
                'n_pulses': n_pulses,
                'observer': ob,
                'observer_index': observer_index,
                'observer_position_m': position_m,
                **_complex_values('samples', samples),
                **_complex_values('combined', np.reshape(combined, (n, 1))),
                'design_id': db,
                **_complex_values('reference', reference),
            },
        )

    # ------------------------------------------------- the CPI transport (one message per CPI)
    # What rclpy reads as the typed message of the same values (tests/wire/test_cpi_batches.py);
    # one numpy record, where building the typed message converts every array field by field.
    # Read back by `maisac_ros.wire.cpi_batches`.
    def encode_ma_state_cpi(
        self, cpi: int, design_id: str, tx_m: np.ndarray, rx_m: np.ndarray, t0_s: float, run_id: str = ''
    ) -> bytes:
        """MAStateCpi CDR bytes: the antenna positions of a CPI's L pulses, tx (L, N_tx, 3) and
        rx (L, N_rx, 3) [m], stamped ``t0_s`` (pulse 0's simulated time [s])."""
        fb, db, rb = FRAME_ID.encode(), design_id.encode(), run_id.encode()
        (L, n_tx, _), n_rx = tx_m.shape, rx_m.shape[1]
        c = _ma_state_cpi_layout(self.definitions, len(fb), len(db), len(rb), L, n_tx, n_rx)
        stamps = sim_stamps(np.array([t0_s]))
        return c.encode_rows(1, _ma_state_cpi_values('', stamps, fb, cpi, db, tx_m, rx_m, rb))[0]

    def encode_pulse_cpi(
        self,
        cpi: int,
        design_id: str,
        x: np.ndarray,
        dl_symbols: np.ndarray,
        ul_symbols: np.ndarray,
        tx_m: np.ndarray,
        rx_m: np.ndarray,
        t0_s: float,
        run_id: str = '',
    ) -> bytes:
        """PulseCpi CDR bytes: x (L, N_tx), DL symbols (L, K_dl), UL symbols (L, K_ul) or (L, 0)
        complex, the antenna positions (L, N, 3) [m] (its MAStateCpi, the same stamp and run id)."""
        fb, db, rb = FRAME_ID.encode(), design_id.encode(), run_id.encode()
        (L, n_tx), n_rx = x.shape, rx_m.shape[1]
        c = _pulse_cpi_layout(
            self.definitions, len(fb), len(db), len(rb), L, n_tx, n_rx, dl_symbols.shape[1], ul_symbols.shape[1]
        )
        stamps = sim_stamps(np.array([t0_s]))  # the pulses' and their states' header
        values = {
            **_run_values('', rb),
            **_stamp_values('', stamps),
            'header.frame_id': fb,
            'cpi': cpi,
            'design_id': db,
            **_complex_values('x', _one_message(x)),
            **_complex_values('dl_symbols', _one_message(dl_symbols)),
            **_complex_values('ul_symbols', _one_message(ul_symbols)),
            **_ma_state_cpi_values('state.', stamps, fb, cpi, db, tx_m, rx_m, rb),
        }
        return c.encode_rows(1, values)[0]

    def encode_observation_cpi(
        self,
        cpi: int,
        observer: str,
        observer_index: int,
        position_m: np.ndarray,
        samples: np.ndarray,
        combined: np.ndarray,
        design_id: str,
        t0_s: float,
        run_id: str = '',
        reference: np.ndarray | None = None,
    ) -> bytes:
        """ObservationCpi CDR bytes: one receiver's samples (L, N) and combined (L,) complex,
        Eve's direct-path reference (L,) or none (shape [0]), the observer at ``position_m`` (3,) [m]."""
        return self.encode_observation_cpis(
            cpi,
            observer,
            [observer_index],
            np.asarray(position_m)[None],
            samples[None],
            np.asarray(combined)[None],
            design_id,
            t0_s,
            run_id,
            None if reference is None else np.ravel(reference)[None],
        )[0]

    def encode_observation_cpis(
        self,
        cpi: int,
        observer: str,
        observer_index: Sequence[int] | np.ndarray,
        position_m: np.ndarray,
        samples: np.ndarray,
        combined: np.ndarray,
        design_id: str,
        t0_s: float,
        run_id: str = '',
        reference: np.ndarray | None = None,
    ) -> list[bytes]:
        """`encode_observation_cpi` of n receivers of one kind in one numpy pass (the DL users):
        observer_index (n,), position_m (n, 3) [m], samples (n, L, N), combined (n, L) complex,
        reference (n, L) or None -> n ObservationCpi CDR bytes."""
        fb, ob, db, rb = FRAME_ID.encode(), observer.encode(), design_id.encode(), run_id.encode()
        n, L, n_samples = samples.shape
        reference = np.zeros((n, 0), complex) if reference is None else np.reshape(reference, (n, -1))
        c = _observation_cpi_layout(
            self.definitions, len(fb), len(ob), len(db), len(rb), L, n_samples, reference.shape[1]
        )
        values = {
            **_run_values('', rb),
            **_stamp_values('', sim_stamps(np.array([t0_s]))),
            'header.frame_id': fb,
            'cpi': cpi,
            'observer': ob,
            'observer_index': np.asarray(observer_index),
            'observer_position_m': np.asarray(position_m, np.float64).reshape(n, 3),
            **_complex_values('samples', np.reshape(samples, (n, -1))),
            **_complex_values('combined', np.reshape(combined, (n, -1))),
            'design_id': db,
            **_complex_values('reference', reference),
        }
        return c.encode_rows(n, values)

    def encode_cpi_status(
        self,
        *,
        stamp: tuple[int, int],
        frame_id: str,
        cpi: int,
        node: str,
        pulses_expected: int,
        pulses_received: int,
        pulses_dropped_malformed: int,
        pulses_out_of_order: int,
        complete: bool,
        run_id: str = '',
        foreign_messages: int = 0,
        design_held: bool = False,
    ) -> bytes:
        """CpiStatus CDR bytes (every consumer sends one per CPI; rclpy's typed path costs ~20 µs more).
        ``run_id``, ``foreign_messages`` and ``design_held`` are written if the .msg has them (else
        they must be '', 0 and False)."""
        fb, nb, rb = frame_id.encode(), node.encode(), run_id.encode()
        pack, extra = _cpi_status_packer(self.definitions, len(fb), len(nb), len(rb))
        values = (
            stamp[0],
            stamp[1],
            fb,
            cpi,
            nb,
            pulses_expected,
            pulses_received,
            pulses_dropped_malformed,
            pulses_out_of_order,
            int(complete),
        )
        given = {'run_id': rb, 'foreign_messages': foreign_messages, 'design_held': int(design_held)}
        missing = [f for f in ('foreign_messages', 'design_held') if given[f] and f not in extra]
        if missing:  # an older .msg without these fields
            raise KeyError(f'{CPI_STATUS_TYPE} has no field {", ".join(missing)} (a value was given)')
        return pack(*values, *(given[f] for f in extra))

    def encode_observation(
        self,
        *,
        stamp: tuple[int, int],
        pulse: int,
        samples: np.ndarray,
        combined: complex,
        reference: complex | None = None,
        **common,
    ) -> bytes:
        """One Observation (tests, tools): `encode_observations` of a single pulse."""
        return self.encode_observations(
            stamps=(np.array([stamp[0]]), np.array([stamp[1]])),
            pulses=np.array([pulse]),
            samples=np.reshape(samples, (1, -1)),
            combined=np.array([combined]),
            reference=None if reference is None else np.array([[reference]]),
            **common,
        )[0]

    # ------------------------------------------------------------------------- decoders
    def decode_pulse(
        self,
        buf: bytes,
        *,
        n_pulses: int,
        n_tx: int,
        n_rx: int,
        k_dl: int,
        k_ul: int,
    ) -> PulseData:
        """Pulse CDR bytes -> :class:`PulseData`, checked against the scenario's sizes.

        ``x`` must be (N_tx,), ``dl_symbols`` (K_dl,), ``ul_symbols`` (K_ul,) or empty (0,), the
        state (N_tx, 3) / (N_rx, 3) with the pulse's own (cpi, pulse), every value finite.
        Raises MalformedMessage naming the field otherwise.
        """
        defs = self.definitions
        fast = _pulse_reader(defs, n_tx, n_rx, k_dl, k_ul).unpack(buf)
        if fast is not None:
            c, t = fast
            cpi, pulse, n, s_cpi, s_pulse = c.getter(_PULSE_INDEX)(t)
            if (s_cpi, s_pulse) == (cpi, pulse):
                check_index('Pulse', pulse, n, n_pulses)
                run_id = run_id_of(c, t)
                if run_id_of(c, t, 'state.') == run_id:
                    return PulseData(
                        cpi,
                        pulse,
                        c.text(t, 'design_id'),
                        c.complex(t, 'x'),
                        c.complex(t, 'dl_symbols'),
                        c.complex(t, 'ul_symbols'),
                        c.array(t, 'state.tx_positions_m').reshape(n_tx, 3),
                        c.array(t, 'state.rx_positions_m').reshape(n_rx, 3),
                        run_id,
                    )
        return _decode_pulse_exact(buf, defs, n_pulses, n_tx, n_rx, k_dl, k_ul)

    def decode_observation_scalar(
        self, buf: bytes, *, n_pulses: int, n_samples: int, observer: str
    ) -> ObservationScalar:
        """Observation CDR bytes -> :class:`ObservationScalar`: every check of `decode_observation`
        (lengths, finite values, index, observer), none of its arrays (the consumers' hot path)."""
        defs = self.definitions
        fast = _fast_observation(buf, defs, n_pulses, n_samples, observer)
        if fast is None:
            o = _decode_observation_exact(buf, defs, n_pulses, n_samples, observer)
            return ObservationScalar(o.cpi, o.pulse, o.observer_index, o.combined, o.design_id, o.reference, o.run_id)
        c, t = fast
        cpi, pulse, index, re, im, design_id = c.getter(_OBSERVATION_SCALAR)(t)
        return ObservationScalar(
            cpi, pulse, index, complex(re, im), decode_text(design_id), _reference_value(c, t)[1], run_id_of(c, t)
        )

    def decode_observation(
        self,
        buf: bytes,
        *,
        n_pulses: int,
        n_samples: int | None = None,
        observer: str | None = None,
    ) -> ObservationData:
        """Observation CDR bytes -> :class:`ObservationData`; ``samples`` (n_samples,) if given."""
        defs = self.definitions
        fast = _fast_observation(buf, defs, n_pulses, n_samples, observer)
        if fast is not None:
            c, t = fast
            i, _ = c.runs['combined.re']
            j, _ = c.runs['combined.im']
            return ObservationData(
                t[c.index['cpi']],
                t[c.index['pulse']],
                c.text(t, 'observer'),
                t[c.index['observer_index']],
                c.array(t, 'observer_position_m'),
                c.complex(t, 'samples'),
                complex(t[i], t[j]),
                c.text(t, 'design_id'),
                _reference_value(c, t)[1],
                run_id_of(c, t),
            )
        return _decode_observation_exact(buf, defs, n_pulses, n_samples, observer)

    def decode_cpi_status(self, buf: bytes) -> CpiStatusData:
        """CpiStatus CDR bytes -> :class:`CpiStatusData`; MalformedMessage if they are not one."""
        defs = self.definitions
        fast = _cpi_status_reader(defs).unpack(buf)
        if fast is None:
            m = FieldReader(buf, 'CpiStatus').message(defs, CPI_STATUS_TYPE, '')  # names what is wrong
            values = tuple(m[name] for name in _STATUS_DECODED)
            run_id, foreign, held = m.get('run_id', ''), m.get('foreign_messages', 0), m.get('design_held', False)
        else:
            c, t = fast
            cpi, node, *counts, complete = c.getter(_STATUS_DECODED)(t)
            if complete > 1:
                raise MalformedMessage('CpiStatus.complete', f'{complete} is not a bool')
            values = (cpi, decode_text(node), *counts, complete)
            run_id = run_id_of(c, t)
            i = c.index.get('foreign_messages')
            foreign = 0 if i is None else t[i]
            i = c.index.get('design_held')
            held = False if i is None else t[i]
        cpi, node, expected, received, malformed, out_of_order, complete = values
        return CpiStatusData(
            cpi, node, expected, received, malformed, out_of_order, bool(complete), run_id, foreign, bool(held)
        )

    def peek_cpi(self, buf: bytes, msg_type: str = OBSERVATION_TYPE) -> int | None:
        """The ``cpi`` field of a message's CDR bytes (default an Observation's), or None if
        unreadable (to count a malformed message against its CPI)."""
        found = self._peeker(msg_type, ('cpi',))(buf)
        return None if found is None else found[0]

    def peek_reference(self, buf: bytes) -> tuple[str, int, str, bool] | None:
        """(design_id, cpi, run_id, design_held) of a ProbingReference's CDR bytes without
        deserialising its code (it comes every CPI; the code changes only with the design), or None
        if unreadable. A reference recorded before ``design_held`` existed reads False."""
        return self._peek_with_flag(PROBING_REFERENCE_TYPE, ('design_id', 'cpi'), 'design_held', buf)

    def peek_design(self, buf: bytes) -> tuple[str, int, str, bool] | None:
        """(design_id, valid_from_cpi, run_id, held) of a Design message's CDR bytes without
        deserialising it (the optimizer re-sends an unchanged design every CPI in lockstep, and at a
        missed replan deadline; receivers skip those), or None. A design recorded before ``held``
        existed reads False."""
        return self._peek_with_flag(DESIGN_TYPE, ('design_id', 'valid_from_cpi'), 'held', buf)

    def _peek_with_flag(
        self, msg_type: str, targets: tuple[str, str], flag: str, buf: bytes
    ) -> tuple[str, int, str, bool] | None:
        """(the two ``targets`` (a string, an integer), run_id, the bool ``flag``) of a message, the
        flag False (and run_id '') where the .msg has no such field."""
        has_flag = self.definitions.has_field(msg_type, flag)
        fields = (*targets, flag) if has_flag else targets
        found = self._peeker(msg_type, fields, with_run=True)(buf)
        if found is None:
            return None
        run_id = decode_text(found[len(fields)]) if len(found) > len(fields) else ''
        return decode_text(found[0]), found[1], run_id, bool(found[2]) if has_flag else False

    def run_id_reader(self, msg_type: str) -> Callable[[bytes], bytes | None] | None:
        """A function: CDR bytes of ``msg_type`` -> its ``run_id`` (raw bytes, no NUL; None if
        unreadable), or None if the type has no run id (the recorder's per-message check).

        A run id right after a std_msgs/Header (every maisac message) is read at its offset,
        which depends only on the frame_id's length: ~0.3 µs, no layout needed; elsewhere a peek.
        """
        if msg_type in self._run_readers:
            return self._run_readers[msg_type]
        reader: Callable[[bytes], bytes | None] | None = None
        try:
            fields = self.definitions.get(msg_type).fields
        except Exception:  # a type whose .msg is not here: no run id to read
            fields = ()
        names = [f.name for f in fields]
        if 'run_id' in names:
            if names[:2] == ['header', 'run_id'] and fields[0].type == 'std_msgs/msg/Header':
                reader = _run_id_after_header
            else:
                peeker = self._peeker(msg_type, ('run_id',))

                def reader(buf: bytes) -> bytes | None:
                    found = peeker(buf)
                    return None if found is None else found[0][:-1]

        self._run_readers[msg_type] = reader
        return reader


def _run_id_after_header(buf: bytes) -> bytes | None:
    """The run_id string after a std_msgs/Header: stamp (8 bytes), frame_id (count, bytes with
    NUL), pad to 4, run_id (count, bytes with NUL). None if the bytes do not hold it."""
    try:
        if buf[:2] != ENCAPSULATION[:2]:
            return None
        frame = U32.unpack_from(buf, 12)[0]
        pos = 16 + frame
        pos += -(pos - 4) % 4
        n = U32.unpack_from(buf, pos)[0]
        end = pos + 3 + n  # the NUL's offset
        if n == 0 or end >= len(buf) or buf[end] != 0:
            return None
        return bytes(buf[pos + 4 : end])
    except struct.error:
        return None


#: The codec over this environment's .msg files (read on first use of each type).
installed = Codec(MsgDefinitions())
encode_message = installed.encode_message
decode_message = installed.decode_message
encode_ma_states = installed.encode_ma_states
encode_pulses = installed.encode_pulses
encode_observations = installed.encode_observations
encode_cpi_status = installed.encode_cpi_status
encode_observation = installed.encode_observation
encode_pulse_cpi = installed.encode_pulse_cpi
encode_ma_state_cpi = installed.encode_ma_state_cpi
encode_observation_cpi = installed.encode_observation_cpi
encode_observation_cpis = installed.encode_observation_cpis
decode_pulse = installed.decode_pulse
decode_observation_scalar = installed.decode_observation_scalar
decode_observation = installed.decode_observation
decode_cpi_status = installed.decode_cpi_status
peek_cpi = installed.peek_cpi
peek_reference = installed.peek_reference
peek_design = installed.peek_design
run_id_reader = installed.run_id_reader

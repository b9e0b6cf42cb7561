"""Fast CDR encode/decode of the per-pulse messages (Pulse, MAState, Observation) and of the
per-CPI CpiStatus; header peeks of the ProbingReference and Design.

Encoding is per CPI: one numpy record per message (the layout below, as a structured dtype),
all L messages of one kind filled in one pass, then sliced into bytes.

The per-pulse topics carry five messages per pulse; through rclpy's typed path each costs
25-55 µs to build or deserialise plus as much again to convert to numpy, which caps the graph
at a few thousand pulses/s. The nodes therefore publish pre-serialised CDR bytes
(``publisher.publish(bytes)``) and subscribe with ``raw=True``, using this module. The bytes
are what rclpy produces for the same message (little-endian plain CDR, alignment relative to
the payload after the 4-byte encapsulation header, strings with their NUL, no alignment before
an empty sequence; padding bytes are zero, rclpy leaves them as they were);
``tests/ros/test_nodes_wire.py`` checks both directions against ``rclpy.serialization``. The
statuses (every consumer, every CPI) and the probing reference (every CPI; its code changes
only with the design) go the same way; messages of every other type go through rclpy and
:mod:`maisac_ros.ros.convert` as usual.

Decoding validates like :mod:`maisac_ros.ros.convert` (lengths, shapes, finite values) and
raises :class:`MalformedMessage` naming the field; trailing bytes are
ignored (rclpy's own buffers may carry some).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

__all__ = [
    'CpiStatusData',
    'ObservationData',
    'ObservationScalar',
    'PulseData',
    'decode_cpi_status',
    'decode_observation',
    'decode_observation_scalar',
    'decode_pulse',
    'encode_cpi_status',
    'encode_ma_states',
    'encode_observation',
    'encode_observations',
    'encode_pulses',
    'peek_cpi',
    'peek_design',
    'peek_reference',
    'sim_stamp',
    'sim_stamps',
]


class MalformedMessage(ValueError):
    """A received message fails validation (length, shape, non-finite value)."""

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f'{field}: {problem}')


_ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR little-endian, no options
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


def sim_stamp(t_s: float) -> tuple[int, int]:
    """Simulated time [s] -> (sec, nanosec), rounded like ``convert.stamp_from_seconds``."""
    return divmod(round(float(t_s) * 1e9), 1_000_000_000)


# --------------------------------------------------------------------------------- layouts
class _Layout:
    """Byte layout of one message for given string lengths and sequence counts.

    Compiles to one ``struct.Struct`` (explicit pad bytes: CDR aligns relative to the payload
    start) with the tuple positions of the named integers, of the count fields (checked on
    decode) and of the float runs.
    """

    def __init__(self) -> None:
        self.fmt = ['<']
        self.pos = 0  # payload offset
        self.items = 0  # values in the unpacked tuple
        self.checks: list[tuple[int, int]] = []
        self.ints: dict[str, int] = {}
        self.floats: dict[str, tuple[int, int]] = {}  # name -> (item index, count)
        # the same layout as numpy fields of one message row (offsets include the encapsulation)
        self.fields: list[tuple[str, str | tuple, int]] = [('_encapsulation', 'V4', 0)]
        self.constants: dict[str, int] = {}  # count fields -> their value

    def _field(self, name: str, fmt: str | tuple) -> None:
        self.fields.append((name, fmt, 4 + self.pos))

    def _pad(self, n: int) -> None:
        pad = -self.pos % n
        if pad:
            self.fmt.append(f'{pad}x')
            self.pos += pad

    def u32(self, name: str | None = None, expect: int | None = None) -> None:
        self._pad(4)
        if name is not None:
            self.ints[name] = self.items
        if expect is not None:
            self.checks.append((self.items, expect))
        field = name if name is not None else f'_count{self.items}'
        self._field(field, '<u4')
        if expect is not None:
            self.constants[field] = expect
        self.fmt.append('I')
        self.pos += 4
        self.items += 1

    def stamp(self, name: str) -> None:
        self._pad(4)
        self.ints[name] = self.items
        self._field(name + '.sec', '<i4')
        self.fields.append((name + '.nanosec', '<u4', 4 + self.pos + 4))
        self.fmt.append('iI')
        self.pos += 8
        self.items += 2

    def string(self, name: str, n_bytes: int) -> None:
        """A string of ``n_bytes`` UTF-8 bytes; the NUL is added by struct's 's' padding."""
        self.u32(expect=n_bytes + 1)
        self.ints[name] = self.items
        self._field(name, f'S{n_bytes + 1}')
        self.fmt.append(f'{n_bytes + 1}s')
        self.pos += n_bytes + 1
        self.items += 1

    def u8(self, name: str) -> None:
        self.ints[name] = self.items
        self._field(name, '<u1')
        self.fmt.append('B')
        self.pos += 1
        self.items += 1

    def f64seq(self, name: str, count: int) -> None:
        self.u32(expect=count)
        if count:
            self._pad(8)
            self._field(name, ('<f8', (count,)))
            self.fmt.append(f'{count}d')
        self.floats[name] = (self.items, count)
        self.pos += 8 * count
        self.items += count

    def complex_1d(self, name: str, n: int) -> None:
        self.u32(expect=1)  # len(shape)
        self.u32(expect=n)  # shape[0]
        self.f64seq(name + '.re', n)
        self.f64seq(name + '.im', n)

    def compile(self) -> _Compiled:
        names, formats, offsets = zip(*self.fields, strict=True)
        row = np.dtype(
            {'names': list(names), 'formats': list(formats), 'offsets': list(offsets), 'itemsize': 4 + self.pos}
        )
        return _Compiled(
            struct.Struct(''.join(self.fmt)),
            tuple(i for i, _ in self.checks),
            tuple(v for _, v in self.checks),
            self.ints,
            self.floats,
            row,
            self.constants,
        )


@dataclass(frozen=True)
class _Compiled:
    st: struct.Struct
    check_idx: tuple[int, ...]
    check_want: tuple[int, ...]
    ints: dict
    floats: dict
    row: np.dtype  # one whole message (encapsulation included) as a numpy record
    constants: dict  # its count fields -> value

    def encode_rows(self, n: int, values: dict) -> list[bytes]:
        """``n`` messages of this layout: ``values`` maps field names to scalars or arrays whose
        first axis is the message (numpy broadcasting); count fields are filled in."""
        rows = np.zeros(n, self.row)
        rows['_encapsulation'] = np.frombuffer(_ENCAPSULATION, 'V4')[0]
        for name, value in self.constants.items():
            rows[name] = value
        for name, value in values.items():
            rows[name] = value
        data, size = rows.tobytes(), self.row.itemsize
        return [data[i * size : (i + 1) * size] for i in range(n)]

    def unpack(self, buf: bytes) -> tuple | None:
        """The value tuple if ``buf`` has exactly this layout's counts and only finite floats."""
        if len(buf) < 4 + self.st.size or buf[:2] != _ENCAPSULATION[:2]:
            return None
        t = self.st.unpack_from(buf, 4)
        if tuple([t[i] for i in self.check_idx]) != self.check_want:
            return None
        total = 0.0
        for i, count in self.floats.values():
            total += sum(t[i : i + count])
        if not math.isfinite(total):  # a NaN/Inf (or an overflow): let the exact path decide
            return None
        return t

    def array(self, t: tuple, name: str) -> np.ndarray:
        i, count = self.floats[name]
        return np.array(t[i : i + count])

    def complex(self, t: tuple, name: str) -> np.ndarray:
        i, n = self.floats[name + '.re']
        j, _ = self.floats[name + '.im']
        out = np.empty(n, dtype=np.complex128)
        out.real = t[i : i + n]
        out.imag = t[j : j + n]
        return out

    def text(self, t: tuple, name: str) -> str:
        return t[self.ints[name]][:-1].decode('utf-8', errors='replace')


def _header(lay: _Layout, frame_n: int, prefix: str = '') -> None:
    lay.stamp(prefix + 'stamp')
    lay.string(prefix + 'frame_id', frame_n)


def _ma_state_fields(lay: _Layout, frame_n: int, design_n: int, n_tx: int, n_rx: int, prefix: str = '') -> None:
    _header(lay, frame_n, prefix)
    lay.u32(prefix + 'cpi')
    lay.u32(prefix + 'pulse')
    lay.string(prefix + 'design_id', design_n)
    lay.f64seq(prefix + 'tx', 3 * n_tx)
    lay.f64seq(prefix + 'rx', 3 * n_rx)
    lay.u32(expect=n_tx)
    lay.u32(expect=n_rx)


@lru_cache(maxsize=256)
def _pulse_layout(frame_n: int, design_n: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> _Compiled:
    lay = _Layout()
    _header(lay, frame_n)
    lay.u32('cpi')
    lay.u32('pulse')
    lay.u32('n_pulses')
    lay.string('design_id', design_n)
    lay.complex_1d('x', n_tx)
    lay.complex_1d('dl', k_dl)
    lay.complex_1d('ul', k_ul)
    _ma_state_fields(lay, frame_n, design_n, n_tx, n_rx, 'state.')
    return lay.compile()


@lru_cache(maxsize=256)
def _ma_state_layout(frame_n: int, design_n: int, n_tx: int, n_rx: int) -> _Compiled:
    lay = _Layout()
    _ma_state_fields(lay, frame_n, design_n, n_tx, n_rx)
    return lay.compile()


def _observation_prefix(frame_n: int, observer_n: int, n_samples: int) -> _Layout:
    lay = _Layout()
    _header(lay, frame_n)
    lay.u32('cpi')
    lay.u32('pulse')
    lay.u32('n_pulses')
    lay.string('observer', observer_n)
    lay.u32('observer_index')
    lay.f64seq('position', 3)
    lay.complex_1d('samples', n_samples)
    lay.complex_1d('combined', 1)
    return lay


@lru_cache(maxsize=256)
def _observation_design_pos(frame_n: int, observer_n: int, n_samples: int) -> int:
    """Payload offset of the design_id string (it follows every fixed-size field)."""
    return _observation_prefix(frame_n, observer_n, n_samples).pos


@lru_cache(maxsize=256)
def _observation_layout(frame_n: int, observer_n: int, n_samples: int, design_n: int) -> _Compiled:
    lay = _observation_prefix(frame_n, observer_n, n_samples)
    lay.string('design_id', design_n)
    return lay.compile()


_STATUS_COUNTS = ('pulses_expected', 'pulses_received', 'pulses_dropped_malformed', 'pulses_out_of_order')


@lru_cache(maxsize=256)
def _cpi_status_layout(frame_n: int, node_n: int) -> _Compiled:
    lay = _Layout()
    _header(lay, frame_n)
    lay.u32('cpi')
    lay.string('node', node_n)
    for name in _STATUS_COUNTS:
        lay.u32(name)
    lay.u8('complete')
    return lay.compile()


# --------------------------------------------------------------------------------- encoders
# Batch encoders: one numpy record per message, a CPI's messages of one kind in one pass (the
# per-message struct packing cost more than the publishing). Leading axis = message.


def sim_stamps(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Simulated times [s] (n,) -> (sec, nanosec) arrays, rounded like `sim_stamp`."""
    sec, nsec = np.divmod(np.round(np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64), 1_000_000_000)
    return sec, nsec


def _stamp_values(prefix: str, stamps: tuple[np.ndarray, np.ndarray]) -> dict:
    return {prefix + 'stamp.sec': stamps[0], prefix + 'stamp.nanosec': stamps[1]}


def _complex_values(name: str, z: np.ndarray) -> dict:
    """(n, m) complex -> the re/im runs of a 1-D ComplexArray field of length m (none if m = 0)."""
    return {name + '.re': z.real, name + '.im': z.imag} if z.shape[-1] else {}


def _ma_state_values(prefix: str, stamps, frame_id: bytes, cpi, pulses, design_id: bytes, tx, rx) -> dict:
    n = tx.shape[0]
    return {
        **_stamp_values(prefix, stamps),
        prefix + 'frame_id': frame_id,
        prefix + 'cpi': cpi,
        prefix + 'pulse': pulses,
        prefix + 'design_id': design_id,
        prefix + 'tx': tx.reshape(n, -1),
        prefix + 'rx': rx.reshape(n, -1),
    }


def encode_ma_states(
    *,
    stamps: tuple[np.ndarray, np.ndarray],
    frame_id: str,
    cpi: int,
    pulses: np.ndarray,
    design_id: str,
    tx: np.ndarray,
    rx: np.ndarray,
) -> list[bytes]:
    """MAState CDR bytes of n pulses. stamps (sec, nanosec) (n,) each, pulses (n,); tx (n, N_tx, 3),
    rx (n, N_rx, 3) [m]."""
    fb, db = frame_id.encode(), design_id.encode()
    c = _ma_state_layout(len(fb), len(db), tx.shape[1], rx.shape[1])
    return c.encode_rows(tx.shape[0], _ma_state_values('', stamps, fb, cpi, pulses, db, tx, rx))


def encode_pulses(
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
) -> list[bytes]:
    """Pulse CDR bytes (each with its MAState) of n pulses. x (n, N_tx), symbols (n, K) complex
    (K may be 0); tx (n, N_tx, 3), rx (n, N_rx, 3) [m]; stamps and pulses as `encode_ma_states`."""
    fb, db = frame_id.encode(), design_id.encode()
    n, n_tx = tx.shape[:2]
    if x.shape != (n, n_tx):
        raise ValueError(f'x has shape {x.shape} but there are {n} pulses and {n_tx} transmit antennas')
    c = _pulse_layout(len(fb), len(db), n_tx, rx.shape[1], dl_symbols.shape[1], ul_symbols.shape[1])
    return c.encode_rows(
        n,
        {
            **_stamp_values('', stamps),
            'frame_id': fb,
            'cpi': cpi,
            'pulse': pulses,
            'n_pulses': n_pulses,
            'design_id': db,
            **_complex_values('x', x),
            **_complex_values('dl', dl_symbols),
            **_complex_values('ul', ul_symbols),
            **_ma_state_values('state.', stamps, fb, cpi, pulses, db, tx, rx),
        },
    )


def encode_observations(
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
) -> list[bytes]:
    """Observation CDR bytes of n pulses of one observer. samples (n, N) complex, combined (n,)
    complex, position (3,) [m]; stamps and pulses as `encode_ma_states`."""
    fb, ob, db = frame_id.encode(), observer.encode(), design_id.encode()
    n, n_samples = samples.shape
    c = _observation_layout(len(fb), len(ob), n_samples, len(db))
    return c.encode_rows(
        n,
        {
            **_stamp_values('', stamps),
            'frame_id': fb,
            'cpi': cpi,
            'pulse': pulses,
            'n_pulses': n_pulses,
            'observer': ob,
            'observer_index': observer_index,
            'position': position_m,
            **_complex_values('samples', samples),
            **_complex_values('combined', np.reshape(combined, (n, 1))),
            'design_id': db,
        },
    )


def encode_cpi_status(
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
) -> bytes:
    """CpiStatus CDR bytes (every consumer sends one per CPI; rclpy's typed path costs ~20 µs more)."""
    fb, nb = frame_id.encode(), node.encode()
    c = _cpi_status_layout(len(fb), len(nb))
    return _ENCAPSULATION + c.st.pack(
        stamp[0],
        stamp[1],
        len(fb) + 1,
        fb,
        cpi,
        len(nb) + 1,
        nb,
        pulses_expected,
        pulses_received,
        pulses_dropped_malformed,
        pulses_out_of_order,
        int(complete),
    )


def encode_observation(
    *, stamp: tuple[int, int], pulse: int, samples: np.ndarray, combined: complex, **common
) -> bytes:
    """One Observation (tests, tools): `encode_observations` of a single pulse."""
    return encode_observations(
        stamps=(np.array([stamp[0]]), np.array([stamp[1]])),
        pulses=np.array([pulse]),
        samples=np.reshape(samples, (1, -1)),
        combined=np.array([combined]),
        **common,
    )[0]


# --------------------------------------------------------------------------------- decoders
@dataclass(frozen=True)
class PulseData:
    """A decoded, validated Pulse (``ul_symbols`` may be empty: bs_tx does not draw them)."""

    cpi: int
    pulse: int
    design_id: str
    x: np.ndarray  # (N_tx,) complex
    dl_symbols: np.ndarray  # (K_dl,) complex
    ul_symbols: np.ndarray  # (K_ul,) or (0,) complex
    tx: np.ndarray  # (N_tx, 3) [m]
    rx: np.ndarray  # (N_rx, 3) [m]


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


def _check_index(what: str, pulse: int, n_pulses: int, expected_pulses: int) -> None:
    if n_pulses != expected_pulses:
        raise MalformedMessage(f'{what}.n_pulses', f'{n_pulses} != L = {expected_pulses}')
    if pulse >= n_pulses:
        raise MalformedMessage(f'{what}.pulse', f'{pulse} not in 0 .. {n_pulses - 1}')


def _string_len(buf: bytes, payload_pos: int) -> tuple[int, int]:
    """(byte count without the NUL, payload offset after it) of the string at payload_pos."""
    payload_pos += -payload_pos % 4
    (n,) = _U32.unpack_from(buf, 4 + payload_pos)
    return n - 1, payload_pos + 4 + n


def decode_pulse(buf: bytes, *, n_pulses: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> PulseData:
    """Pulse CDR bytes -> :class:`PulseData`, checked against the scenario's sizes.

    ``x`` must be (N_tx,), ``dl_symbols`` (K_dl,), ``ul_symbols`` (K_ul,) or empty (0,), the
    state (N_tx, 3) / (N_rx, 3) with the pulse's own (cpi, pulse), every value finite.
    Raises MalformedMessage naming the field otherwise.
    """
    try:
        frame_n, pos = _string_len(buf, 8)  # after the stamp
        design_n, _ = _string_len(buf, pos + (-pos % 4) + 12)
    except struct.error:
        frame_n = design_n = -1
    if frame_n >= 0 and design_n >= 0:
        for ul in (0, k_ul):
            c = _pulse_layout(frame_n, design_n, n_tx, n_rx, k_dl, ul)
            t = c.unpack(buf)
            if t is None:
                continue
            ints = c.ints
            cpi, pulse = t[ints['cpi']], t[ints['pulse']]
            if (t[ints['state.cpi']], t[ints['state.pulse']]) != (cpi, pulse):
                break
            _check_index('Pulse', pulse, t[ints['n_pulses']], n_pulses)
            return PulseData(
                cpi,
                pulse,
                c.text(t, 'design_id'),
                c.complex(t, 'x'),
                c.complex(t, 'dl'),
                c.complex(t, 'ul'),
                c.array(t, 'state.tx').reshape(n_tx, 3),
                c.array(t, 'state.rx').reshape(n_rx, 3),
            )
    return _decode_pulse_exact(buf, n_pulses, n_tx, n_rx, k_dl, k_ul)


class ObservationScalar(NamedTuple):
    """What the DD-map and SINR consumers use of an Observation (checked like `decode_observation`)."""

    cpi: int
    pulse: int
    observer_index: int
    combined: complex
    design_id: str


def decode_observation_scalar(buf: bytes, *, n_pulses: int, n_samples: int, observer: str) -> ObservationScalar:
    """Observation CDR bytes -> :class:`ObservationScalar`: every check of `decode_observation`
    (lengths, finite values, index, observer), none of its arrays (the consumers' hot path)."""
    fast = _fast_observation(buf, n_pulses, n_samples, observer)
    if fast is None:
        o = _decode_observation_exact(buf, n_pulses, n_samples, observer)
        return ObservationScalar(o.cpi, o.pulse, o.observer_index, o.combined, o.design_id)
    c, t = fast
    ints, (i, _), (j, _) = c.ints, c.floats['combined.re'], c.floats['combined.im']
    return ObservationScalar(
        t[ints['cpi']], t[ints['pulse']], t[ints['observer_index']], complex(t[i], t[j]), c.text(t, 'design_id')
    )


def _fast_observation(
    buf: bytes, n_pulses: int, n_samples: int | None, observer: str | None
) -> tuple[_Compiled, tuple] | None:
    """(layout, values) when ``buf`` has the expected layout and passes every check; None when the
    exact reader must decide (another layout, a NaN, ...). Raises MalformedMessage for a bad
    index or observer."""
    if n_samples is None:
        return None
    try:
        frame_n, pos = _string_len(buf, 8)
        observer_n, pos = _string_len(buf, pos + (-pos % 4) + 12)
        design_n, _ = _string_len(buf, _observation_design_pos(frame_n, observer_n, n_samples))
    except struct.error:
        return None
    if frame_n < 0 or observer_n < 0 or design_n < 0:
        return None
    c = _observation_layout(frame_n, observer_n, n_samples, design_n)
    t = c.unpack(buf)
    if t is None:
        return None
    _check_index('Observation', t[c.ints['pulse']], t[c.ints['n_pulses']], n_pulses)
    if observer is not None:
        who = c.text(t, 'observer')
        if who != observer:
            raise MalformedMessage('Observation.observer', f'{who!r} != {observer!r}')
    return c, t


def decode_observation(
    buf: bytes, *, n_pulses: int, n_samples: int | None = None, observer: str | None = None
) -> ObservationData:
    """Observation CDR bytes -> :class:`ObservationData`; ``samples`` (n_samples,) if given."""
    fast = _fast_observation(buf, n_pulses, n_samples, observer)
    if fast is not None:
        c, t = fast
        i, _ = c.floats['combined.re']
        j, _ = c.floats['combined.im']
        return ObservationData(
            t[c.ints['cpi']],
            t[c.ints['pulse']],
            c.text(t, 'observer'),
            t[c.ints['observer_index']],
            c.array(t, 'position'),
            c.complex(t, 'samples'),
            complex(t[i], t[j]),
            c.text(t, 'design_id'),
        )
    return _decode_observation_exact(buf, n_pulses, n_samples, observer)


# --------------------------------------------------------------------------------- exact path
class _Reader:
    """Field-by-field CDR reader: slow, exact error messages; used when the fast layout misses."""

    __slots__ = ('buf', 'pos', 'what')

    def __init__(self, buf: bytes, what: str) -> None:
        self.buf = buf
        self.what = what
        if len(buf) < 4 or bytes(buf[:2]) != b'\x00\x01':
            raise MalformedMessage(what, 'not a little-endian CDR payload')
        self.pos = 4

    def _take(self, n: int, align: int, field: str) -> int:
        self.pos += -(self.pos - 4) % align
        start = self.pos
        if start + n > len(self.buf):
            raise MalformedMessage(f'{self.what}.{field}', 'truncated message')
        self.pos += n
        return start

    def u32(self, field: str) -> int:
        return _U32.unpack_from(self.buf, self._take(4, 4, field))[0]

    def stamp(self, field: str) -> None:
        self._take(8, 4, field)

    def string(self, field: str) -> str:
        n = self.u32(field)
        start = self._take(n, 1, field)
        if n == 0 or self.buf[start + n - 1] != 0:
            raise MalformedMessage(f'{self.what}.{field}', 'string without its NUL terminator')
        return bytes(self.buf[start : start + n - 1]).decode('utf-8', errors='replace')

    def f64seq(self, field: str) -> np.ndarray:
        n = self.u32(field)
        if n == 0:
            return np.empty(0)
        start = self._take(8 * n, 8, field)
        return np.frombuffer(self.buf, dtype='<f8', count=n, offset=start)

    def u32seq(self, field: str) -> tuple[int, ...]:
        n = self.u32(field)
        start = self._take(4 * n, 1, field)
        return struct.unpack_from(f'<{n}I', self.buf, start)

    def finite(self, field: str, values: np.ndarray) -> np.ndarray:
        if not np.isfinite(values).all():
            bad = int(values.size - np.count_nonzero(np.isfinite(values)))
            raise MalformedMessage(f'{self.what}.{field}', f'{bad} non-finite value(s) (NaN or Inf)')
        return values

    def complex_array(self, field: str, expected: tuple[int, ...] | None) -> np.ndarray:
        shape = self.u32seq(field + '.shape')
        re = self.f64seq(field + '.re')
        im = self.f64seq(field + '.im')
        name = f'{self.what}.{field}'
        if not shape:
            raise MalformedMessage(name, 'empty shape (a scalar is shape [1])')
        n = int(np.prod(shape, dtype=np.int64))
        if re.size != n or im.size != n:
            raise MalformedMessage(name, f'len(re)={re.size}, len(im)={im.size}, but prod(shape {shape}) = {n}')
        if expected is not None and tuple(shape) != expected:
            raise MalformedMessage(name, f'shape {tuple(shape)} does not match expected {expected}')
        self.finite(field + '.re', re)
        self.finite(field + '.im', im)
        return (re + 1j * im).reshape(shape)

    def positions(self, field: str, n: int) -> np.ndarray:
        values = self.f64seq(field)
        if values.size != 3 * n:
            raise MalformedMessage(f'{self.what}.{field}', f'length {values.size} does not fit shape ({n}, 3)')
        return self.finite(field, values).reshape(n, 3)


def _read_index(r: _Reader) -> tuple[int, int, int]:
    """(cpi, pulse, n_pulses) after the header: the common start of Pulse and Observation."""
    r.stamp('header.stamp')
    r.string('header.frame_id')
    return r.u32('cpi'), r.u32('pulse'), r.u32('n_pulses')


def _decode_pulse_exact(buf: bytes, n_pulses: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> PulseData:
    r = _Reader(buf, 'Pulse')
    cpi, pulse, n = _read_index(r)
    design_id = r.string('design_id')
    x = r.complex_array('x', (n_tx,))
    dl = r.complex_array('dl_symbols', (k_dl,))
    ul = r.complex_array('ul_symbols', None)
    if ul.shape not in ((0,), (k_ul,)):
        raise MalformedMessage('Pulse.ul_symbols', f'shape {ul.shape} is neither (0,) nor ({k_ul},)')
    r.stamp('state.header.stamp')
    r.string('state.header.frame_id')
    s_cpi = r.u32('state.cpi')
    s_pulse = r.u32('state.pulse')
    r.string('state.design_id')
    tx_flat = r.f64seq('state.tx_positions_m')
    rx_flat = r.f64seq('state.rx_positions_m')
    s_ntx = r.u32('state.n_tx')
    s_nrx = r.u32('state.n_rx')
    _check_index('Pulse', pulse, n, n_pulses)
    if (s_cpi, s_pulse) != (cpi, pulse):
        raise MalformedMessage('Pulse.state', f'(cpi, pulse) = {(s_cpi, s_pulse)} != {(cpi, pulse)}')
    if (s_ntx, s_nrx) != (n_tx, n_rx):
        raise MalformedMessage('Pulse.state', f'(n_tx, n_rx) = {(s_ntx, s_nrx)} != {(n_tx, n_rx)}')
    for name, flat, count in (('tx_positions_m', tx_flat, n_tx), ('rx_positions_m', rx_flat, n_rx)):
        if flat.size != 3 * count:
            raise MalformedMessage(f'Pulse.state.{name}', f'length {flat.size} does not fit shape ({count}, 3)')
        r.finite('state.' + name, flat)
    return PulseData(cpi, pulse, design_id, x, dl, ul, tx_flat.reshape(n_tx, 3).copy(), rx_flat.reshape(n_rx, 3).copy())


def _decode_observation_exact(
    buf: bytes, n_pulses: int, n_samples: int | None, observer: str | None
) -> ObservationData:
    r = _Reader(buf, 'Observation')
    cpi, pulse, n = _read_index(r)
    who = r.string('observer')
    index = r.u32('observer_index')
    pos = r.positions('observer_position_m', 1)[0]
    samples = r.complex_array('samples', None if n_samples is None else (n_samples,))
    combined = r.complex_array('combined', (1,))
    design_id = r.string('design_id')
    _check_index('Observation', pulse, n, n_pulses)
    if observer is not None and who != observer:
        raise MalformedMessage('Observation.observer', f'{who!r} != {observer!r}')
    return ObservationData(cpi, pulse, who, index, pos.copy(), samples.reshape(-1), complex(combined[0]), design_id)


def peek_cpi(buf: bytes) -> int | None:
    """The ``cpi`` field of a Pulse/Observation/MAState buffer, or None if unreadable (to count a
    malformed message against its CPI)."""
    try:
        _, pos = _string_len(buf, 8)
        pos += -pos % 4
        return _U32.unpack_from(buf, 4 + pos)[0]
    except (struct.error, TypeError):
        return None


class CpiStatusData(NamedTuple):
    """A decoded CpiStatus (header left out)."""

    cpi: int
    node: str
    pulses_expected: int
    pulses_received: int
    pulses_dropped_malformed: int
    pulses_out_of_order: int
    complete: bool


def decode_cpi_status(buf: bytes) -> CpiStatusData:
    """CpiStatus CDR bytes -> :class:`CpiStatusData`; MalformedMessage if they are not one."""
    try:
        frame_n, pos = _string_len(buf, 8)
        node_n, _ = _string_len(buf, pos + (-pos % 4) + 4)
    except (struct.error, TypeError):
        raise MalformedMessage('CpiStatus', 'truncated message') from None
    if frame_n < 0 or node_n < 0:
        raise MalformedMessage('CpiStatus', 'string without its NUL terminator')
    c = _cpi_status_layout(frame_n, node_n)
    if len(buf) < 4 + c.st.size or buf[:2] != _ENCAPSULATION[:2]:
        raise MalformedMessage('CpiStatus', f'{len(buf)} bytes, not a CpiStatus of this layout')
    t = c.st.unpack_from(buf, 4)
    if t[c.ints['complete']] > 1:
        raise MalformedMessage('CpiStatus.complete', f'{t[c.ints["complete"]]} is not a bool')
    expected, received, malformed, out_of_order = (t[c.ints[n]] for n in _STATUS_COUNTS)
    return CpiStatusData(
        t[c.ints['cpi']], c.text(t, 'node'), expected, received, malformed, out_of_order, bool(t[c.ints['complete']])
    )


def _design_id_after_header(buf: bytes) -> tuple[str, int]:
    """(design_id, payload offset after it) of a message whose first field after the header is
    ``string design_id`` (ProbingReference, Design). Raises struct.error if truncated."""
    _, pos = _string_len(buf, 8)  # header.frame_id after the stamp
    design_n, after = _string_len(buf, pos)
    start = 4 + pos + (-pos % 4) + 4
    return bytes(buf[start : start + design_n]).decode('utf-8', errors='replace'), after


def peek_reference(buf: bytes) -> tuple[str, int] | None:
    """(design_id, cpi) of a ProbingReference's CDR bytes without deserialising its code (it comes
    every CPI; the code changes only with the design), or None if unreadable."""
    try:
        design_id, pos = _design_id_after_header(buf)
        (cpi,) = _U32.unpack_from(buf, 4 + pos + (-pos % 4))
        return design_id, cpi
    except (struct.error, TypeError):
        return None


def peek_design(buf: bytes) -> tuple[str, int] | None:
    """(design_id, valid_from_cpi) of a Design message's CDR bytes without deserialising it (the
    optimizer re-sends an unchanged design every CPI in lockstep; receivers skip those), or None."""
    try:
        design_id, pos2 = _design_id_after_header(buf)
        _, pos3 = _string_len(buf, pos2)  # scheme
        pos3 += -pos3 % 8 + 8  # rho (float64)
        (valid,) = _U32.unpack_from(buf, 4 + pos3)
        return design_id, valid
    except (struct.error, TypeError):
        return None

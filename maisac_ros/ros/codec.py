"""Fast CDR encode/decode of the per-pulse messages (Pulse, MAState, Observation) and of the
per-CPI CpiStatus; header peeks of the ProbingReference and Design.

The per-pulse topics carry five messages per pulse; through rclpy's typed path each costs
25-55 µs to build or deserialise plus as much again to convert to numpy, which caps the graph
at a few thousand pulses/s. The nodes therefore publish pre-serialised CDR bytes
(``publisher.publish(bytes)``) and subscribe with ``raw=True``, using this module. The bytes
are what rclpy produces for the same message (little-endian plain CDR, alignment relative to
the payload after the 4-byte encapsulation header, strings with their NUL, no alignment before
an empty sequence; padding bytes are zero, rclpy leaves them as they were);
``tests/ros/test_nodes_wire.py`` checks both directions against ``rclpy.serialization``,
``tests/ros/test_codec_from_msg.py`` every message of maisac_msgs. The statuses (every
consumer, every CPI) and the probing reference (every CPI; its code changes only with the
design) go the same way; messages of every other type go through rclpy and
:mod:`maisac_ros.ros.convert` as usual.

Layouts come from the .msg files (:class:`~maisac_ros.storage.msg_definitions.MsgDefinitions`,
by default the installed ones): a layout is compiled for a message type and its variable sizes
(string byte lengths, sequence counts; fixed contents such as a ComplexArray's shape ``[n]``)
into one ``struct.Struct`` (explicit pad bytes) and the same bytes as a numpy record dtype.
Its field names are the .msg field paths (``header.stamp.sec``, ``x.re``,
``state.tx_positions_m``); a count on the wire is ``<path>#count``. A field added to a .msg
needs no edit here: it is encoded as its default (zero, empty, or the .msg default) until an
encoder fills it, and skipped by the decoders until one reads it. The module's functions are
those of `installed`, the :class:`Codec` over the installed .msg files; a `Codec` over other
files (``Codec(MsgDefinitions([prefix, ...]))``) is how the tests try modified ones.

Encoding is per CPI: one numpy record per message, all L messages of one kind filled in one
pass, then sliced into bytes. Decoding reads the buffer's string lengths (and the counts of
the sequences whose size is not expected) by walking the definition, takes the layout compiled
for them (remembered by buffer length, so the hot path reads none), checks every count and
fixed content and that every float is finite in one ``unpack``, and otherwise hands the buffer
to a field-by-field reader that names what is wrong. Decoding validates like
:mod:`maisac_ros.ros.convert` (lengths, shapes, finite values) and raises
:class:`MalformedMessage` naming the field; trailing bytes are ignored (rclpy's own buffers may
carry some).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from operator import itemgetter
from typing import Any, NamedTuple

import numpy as np

from maisac_ros.storage.msg_definitions import MsgDefinitions, MsgField

__all__ = [
    'CPI_STATUS_TYPE',
    'DESIGN_TYPE',
    'MA_STATE_TYPE',
    'OBSERVATION_TYPE',
    'PROBING_REFERENCE_TYPE',
    'PULSE_TYPE',
    'Codec',
    'CpiStatusData',
    'MalformedMessage',
    'ObservationData',
    'ObservationScalar',
    'PulseData',
    'decode_cpi_status',
    'decode_message',
    'decode_observation',
    'decode_observation_scalar',
    'decode_pulse',
    'encode_cpi_status',
    'encode_ma_states',
    'encode_message',
    'encode_observation',
    'encode_observations',
    'encode_pulses',
    'installed',
    'peek_cpi',
    'peek_design',
    'peek_reference',
    'run_id_reader',
    'sim_stamp',
    'sim_stamps',
]

PULSE_TYPE = 'maisac_msgs/msg/Pulse'
MA_STATE_TYPE = 'maisac_msgs/msg/MAState'
OBSERVATION_TYPE = 'maisac_msgs/msg/Observation'
CPI_STATUS_TYPE = 'maisac_msgs/msg/CpiStatus'
PROBING_REFERENCE_TYPE = 'maisac_msgs/msg/ProbingReference'
DESIGN_TYPE = 'maisac_msgs/msg/Design'


class MalformedMessage(ValueError):
    """A received message fails validation (length, shape, non-finite value)."""

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f'{field}: {problem}')


_ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR little-endian, no options
_U32 = struct.Struct('<I')
_CACHE_LIMIT = 256  # layouts remembered per reader (string lengths seen); cleared beyond


def sim_stamp(t_s: float) -> tuple[int, int]:
    """Simulated time [s] -> (sec, nanosec), rounded like ``convert.stamp_from_seconds``."""
    return divmod(round(float(t_s) * 1e9), 1_000_000_000)


def sim_stamps(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Simulated times [s] (n,) -> (sec, nanosec) arrays, rounded like `sim_stamp`."""
    sec, nsec = np.divmod(np.round(np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64), 1_000_000_000)
    return sec, nsec


# ------------------------------------------------------------------------- compiled layouts
#: CDR primitive -> (struct code, numpy code, size = alignment in bytes)
_PRIMITIVES: dict[str, tuple[str, str, int]] = {
    'bool': ('B', 'u1', 1),
    'byte': ('B', 'u1', 1),
    'char': ('B', 'u1', 1),
    'int8': ('b', 'i1', 1),
    'uint8': ('B', 'u1', 1),
    'int16': ('h', '<i2', 2),
    'uint16': ('H', '<u2', 2),
    'int32': ('i', '<i4', 4),
    'uint32': ('I', '<u4', 4),
    'int64': ('q', '<i8', 8),
    'uint64': ('Q', '<u8', 8),
    'float32': ('f', '<f4', 4),
    'float64': ('d', '<f8', 8),
}
_FLOATS = frozenset({'float32', 'float64'})
#: What rosidl gives a message with no fields (IDL structures need a member): one uint8.
_EMPTY_MESSAGE_MEMBER = MsgField('structure_needs_at_least_one_member', 'uint8')

Sizes = Mapping[str, int]
Fixed = Mapping[str, Any]


class _Need(Exception):
    """Probing: the size of the string or sequence at ``path`` (count at payload ``pos``) is
    needed to go on; ``element_size`` bounds the count by the buffer's length."""

    def __init__(self, path: str, pos: int, element_size: int, is_string: bool) -> None:
        self.path, self.pos, self.element_size, self.is_string = path, pos, element_size, is_string


class _Stop(Exception):
    """Probing: every target field is laid out; the rest is not needed."""


class _BoundExceeded(ValueError):
    """A count read from a buffer exceeds its .msg bound (a malformed message)."""


def _default_value(field: MsgField) -> Any:
    """The .msg default of a primitive or string field as a value (tuple for arrays), or None."""
    text = field.default
    if text is None:
        return None
    if field.type == 'string':
        if field.array is not None:
            raise ValueError(f'default of the string array {field.name!r} is not supported by the codec')
        text = text.strip()
        if len(text) >= 2 and text[0] == text[-1] and text[0] in '"\'':
            text = text[1:-1]
        return text.encode('utf-8')
    if field.type not in _PRIMITIVES:
        return None

    def one(token: str) -> Any:
        token = token.strip()
        if field.type == 'bool':
            return int(token.lower() in ('true', '1'))
        if field.type in _FLOATS:
            return float(token)
        try:
            return int(token)
        except ValueError:  # 0x.., 0b.., 0o..
            return int(token, 0)

    if field.array is None:
        return one(text)
    return tuple(one(t) for t in text.strip().strip('[]').split(',') if t.strip())


class _Builder:
    """Walks a message definition for given sizes and fixed contents, laying out its bytes.

    ``sizes`` maps the path of a string to its byte count (no NUL) and of a sequence to its
    element count; ``fixed`` maps a path to contents that are encoded as constants and checked
    on decode (a primitive's value, a string, an array's elements; a fixed sequence's count is
    its length). A string or sequence found in neither is empty, or with ``probe`` raises
    `_Need` (its size is to be read from a buffer). With ``targets`` the walk stops (`_Stop`)
    once those paths are laid out.
    """

    def __init__(
        self,
        definitions: MsgDefinitions,
        msg_type: str,
        sizes: Sizes,
        fixed: Fixed,
        *,
        probe: bool = False,
        targets: Sequence[str] = (),
    ) -> None:
        self.definitions = definitions
        self.msg_type = msg_type
        self.sizes, self.fixed, self.probe = sizes, fixed, probe
        self.pending = set(targets)
        self.unused = set(sizes) | set(fixed)
        # struct tokens: (format, first item, items, bytes); pads cover no item
        self.tokens: list[tuple[str, int, int, int]] = []
        self.pos = 0  # payload offset
        self.item_names: list[str] = []  # one per value of the unpacked tuple
        self.checks: list[tuple[int, Any]] = []
        self.runs: dict[str, tuple[int, int]] = {}  # array path -> (first item, count)
        self.float_runs: list[tuple[int, int]] = []  # item ranges holding floats
        # the same layout as numpy fields of one message row (offsets include the encapsulation)
        self.fields: list[tuple[str, Any, int]] = [('_encapsulation', 'V4', 0)]
        self.constants: dict[str, Any] = {}  # numpy field -> value filled in on encode
        self.complete = True
        try:
            self._message(msg_type, '')
        except _Stop:
            self.complete = False
        if self.pending:
            raise KeyError(f'{msg_type} has no field(s) {sorted(self.pending)} (peeked)')
        if self.complete and self.unused:
            raise KeyError(f'{msg_type} has no field(s) {sorted(self.unused)} (layout sizes/fixed contents)')

    # ---------------------------------------------------------------------------- helpers
    def _pad(self, n: int) -> None:
        pad = -self.pos % n
        if pad:
            self.tokens.append((f'{pad}x', len(self.item_names), 0, pad))
            self.pos += pad

    def _reached(self, path: str) -> None:
        if self.pending:
            self.pending.discard(path)
            if not self.pending:
                raise _Stop

    def _take(self, table: Mapping[str, Any], path: str) -> Any:
        self.unused.discard(path)
        return table[path]

    def _count(self, path: str, n: int) -> None:
        """A uint32 count on the wire (of a sequence, or a string's bytes with the NUL)."""
        self._pad(4)
        name = path + '#count'
        idx = len(self.item_names)
        self.item_names.append(name)
        self.fields.append((name, '<u4', 4 + self.pos))
        self.tokens.append(('I', idx, 1, 4))
        self.pos += 4
        self.checks.append((idx, n))
        self.constants[name] = n

    def _size(self, path: str, element_size: int, is_string: bool, default: int | None) -> int:
        """The size given for ``path``; else read from the buffer (probing) or the default's."""
        if path in self.sizes:
            return int(self._take(self.sizes, path))
        if self.probe:
            self._pad(4)
            raise _Need(path, self.pos, element_size, is_string)
        return 0 if default is None else default

    # --------------------------------------------------------------------------- the walk
    def _message(self, msg_type: str, prefix: str) -> None:
        for field in self.definitions.get(msg_type).fields or (_EMPTY_MESSAGE_MEMBER,):
            self._field(field, prefix + field.name)

    def _field(self, field: MsgField, path: str) -> None:
        primitive = field.type in _PRIMITIVES
        if field.type in ('wstring', 'time', 'duration'):
            raise ValueError(f'{self.msg_type}: field {path!r} of type {field.type!r} is not supported by the codec')
        default = _default_value(field)
        if field.array is None:
            if primitive:
                self._primitive(path, field.type, None, default)
            elif field.type == 'string':
                self._string(path, field.string_bound, default)
            else:
                self._message(field.type, path + '.')
                self._reached(path)
            return
        if field.array == 'fixed':
            assert field.length is not None
            n = field.length
            if path in self.sizes and self._take(self.sizes, path) != n:
                raise ValueError(f'{self.msg_type}: {path!r} is a fixed array of {n}, not {self.sizes[path]}')
        else:
            if primitive and path in self.fixed:
                n = len(self.fixed[path])
            else:
                element = _PRIMITIVES[field.type][2] if primitive else 1
                n = self._size(path, element, False, None if default is None else len(default))
            if field.length is not None and n > field.length:
                raise _BoundExceeded(f'{self.msg_type}.{path}: {n} elements, bound {field.length}')
            self._count(path, n)
        if primitive:
            self._primitive(path, field.type, n, default)
        elif field.type == 'string':
            for i in range(n):
                self._string(f'{path}[{i}]', field.string_bound, None)
            self._reached(path)
        else:
            for i in range(n):
                self._message(field.type, f'{path}[{i}].')
            self._reached(path)

    def _primitive(self, path: str, type_: str, count: int | None, default: Any) -> None:
        code, np_code, size = _PRIMITIVES[type_]
        n = 1 if count is None else count
        if n:  # no alignment before an empty sequence
            self._pad(size)
        start = len(self.item_names)
        if count is None:
            self.item_names.append(path)
            self.fields.append((path, np_code, 4 + self.pos))
        else:
            self.item_names.extend(f'{path}[{k}]' for k in range(n))
            self.runs[path] = (start, n)
            if n:
                self.fields.append((path, (np_code, (n,)), 4 + self.pos))
        if n:
            self.tokens.append((f'{n}{code}', start, n, n * size))
            self.pos += n * size
            if type_ in _FLOATS:
                self.float_runs.append((start, start + n))
        checked = path in self.fixed
        value = self._take(self.fixed, path) if checked else default
        if not checked and count is not None and value is not None and len(value) != n:
            value = None  # a sequence's default of another length than the one laid out
        if value is not None:
            values = (value,) if count is None else tuple(value)
            if len(values) != n:
                raise ValueError(f'{self.msg_type}: {path!r} has {n} elements, its fixed contents {len(values)}')
            if checked:
                self.checks.extend((start + k, v) for k, v in enumerate(values))
            if n:
                self.constants[path] = value
        self._reached(path)

    def _string(self, path: str, bound: int | None, default: bytes | None) -> None:
        checked = path in self.fixed
        if checked:
            value = self._take(self.fixed, path)
            raw = value.encode('utf-8') if isinstance(value, str) else bytes(value)
            data: bytes | None = raw
            n = len(raw)
        else:
            n = self._size(path, 1, True, None if default is None else len(default))
            data = default if default is not None and len(default) == n else None
        if bound is not None and n > bound:
            raise _BoundExceeded(f'{self.msg_type}.{path}: {n} bytes, bound {bound}')
        self._count(path, n + 1)
        idx = len(self.item_names)
        self.item_names.append(path)
        self.fields.append((path, f'S{n + 1}', 4 + self.pos))
        self.tokens.append((f'{n + 1}s', idx, 1, n + 1))  # struct pads with zeros: the NUL
        self.pos += n + 1
        if data is not None:
            self.constants[path] = data
            if checked:
                self.checks.append((idx, data + b'\x00'))
        self._reached(path)


class _Compiled:
    """One compiled layout: ``struct`` for the payload, the numpy record of a whole message.

    ``index`` maps each value of the unpacked tuple by name (a scalar's or string's path,
    ``<path>#count``, an array element ``<path>[k]``); ``runs`` an array's path to
    (first index, count).
    """

    def __init__(self, b: _Builder) -> None:
        self.msg_type = b.msg_type
        self.st = struct.Struct('<' + ''.join(token for token, *_ in b.tokens))
        self._tokens = tuple(b.tokens)
        self.size = b.pos  # payload bytes
        self.index = {name: i for i, name in enumerate(b.item_names)}
        self.item_names = tuple(b.item_names)
        self.runs = dict(b.runs)
        self._empty_runs = frozenset(path for path, (_, count) in b.runs.items() if count == 0)
        self._float_slices = tuple(slice(i, j) for i, j in b.float_runs)
        check_idx = tuple(i for i, _ in b.checks)
        want = tuple(v for _, v in b.checks)
        # itemgetter of one index returns the value itself, of several a tuple
        self._check_want: Any = want[0] if len(want) == 1 else want
        self._check: Callable[[tuple], Any] | None = itemgetter(*check_idx) if check_idx else None
        names, formats, offsets = zip(*b.fields, strict=True)
        self.row = np.dtype(
            {'names': list(names), 'formats': list(formats), 'offsets': list(offsets), 'itemsize': 4 + b.pos}
        )
        assert self.row.fields is not None
        self._fields = self.row.fields
        template = np.zeros(1, self.row)
        template['_encapsulation'] = np.frombuffer(_ENCAPSULATION, 'V4')[0]
        for name, value in b.constants.items():
            template[name] = value
        self._template = template
        self._getters: dict[tuple[str, ...], Callable[[tuple], tuple]] = {}

    # ---------------------------------------------------------------------------- encode
    def encode_rows(self, n: int, values: Mapping[str, Any]) -> list[bytes]:
        """``n`` messages of this layout: ``values`` maps field paths to scalars or arrays whose
        first axis is the message (numpy broadcasting); counts and fixed contents are filled in,
        every other field is its default. Values of empty arrays are ignored."""
        rows = self._template.repeat(n)
        for name, value in values.items():
            if name in self._fields:
                rows[name] = value
            elif name not in self._empty_runs:
                raise KeyError(f'{self.msg_type} (this layout) has no field {name!r}')
        data, size = rows.tobytes(), self.row.itemsize
        return [data[i * size : (i + 1) * size] for i in range(n)]

    def packer(self, names: tuple[str, ...]) -> Callable[..., bytes]:
        """Function: the values of the fields ``names``, as positional arguments (scalars,
        strings as bytes, array elements ``<path>[k]``) -> one message's bytes; counts and fixed
        contents are filled in, every other field is its default.

        The function is generated (like `collections.namedtuple`'s): one ``struct.pack`` call
        with the constants written in, as fast as a hand-written one.
        """
        unknown = set(names) - set(self.index)
        if unknown:
            raise KeyError(f'{self.msg_type} (this layout) has no field(s) {sorted(unknown)}')
        template = self.st.unpack_from(self._template.tobytes(), 4)  # constants and defaults
        given = {name: k for k, name in enumerate(names)}
        scope: dict[str, Any] = {'encapsulation': _ENCAPSULATION, 'pack': self.st.pack}
        args = []
        for i, name in enumerate(self.item_names):
            if name in given:
                args.append(f'v{given[name]}')
            elif type(template[i]) in (int, bytes):  # written in exactly
                args.append(repr(template[i]))
            else:
                scope[f'c{i}'] = template[i]
                args.append(f'c{i}')
        params = ', '.join(f'v{k}' for k in range(len(names)))
        return eval(f'lambda {params}: encapsulation + pack({", ".join(args)})', scope)

    # ---------------------------------------------------------------------------- decode
    def unpack(self, buf: bytes) -> tuple | None:
        """The value tuple if ``buf`` has exactly this layout's counts and fixed contents and
        only finite floats; else None (the exact reader decides)."""
        if len(buf) < 4 + self.size or buf[:2] != _ENCAPSULATION[:2]:
            return None
        t = self.st.unpack_from(buf, 4)
        if not self.counts_match(t):
            return None
        total = 0.0
        for run in self._float_slices:
            total += sum(t[run])
        if not math.isfinite(total):  # a NaN/Inf (or an overflow): let the exact path decide
            return None
        return t

    def counts_match(self, t: tuple) -> bool:
        """True if the unpacked ``t`` has this layout's counts and fixed contents."""
        return self._check is None or self._check(t) == self._check_want

    def getter(self, names: tuple[str, ...]) -> Callable[[tuple], tuple]:
        """Function: unpacked tuple -> the values named (paths, ``<path>[k]``; strings raw)."""
        get = self._getters.get(names)
        if get is None:
            idx = [self.index[name] for name in names]
            one = itemgetter(*idx)
            get = self._getters[names] = (lambda t: (one(t),)) if len(idx) == 1 else one
        return get

    def array(self, t: tuple, path: str) -> np.ndarray:
        i, count = self.runs[path]
        return np.array(t[i : i + count])

    def complex(self, t: tuple, path: str) -> np.ndarray:
        """A 1-D ComplexArray field ``path`` as complex128 (n,)."""
        i, n = self.runs[path + '.re']
        j, _ = self.runs[path + '.im']
        out = np.empty(n, dtype=np.complex128)
        out.real = t[i : i + n]
        out.imag = t[j : j + n]
        return out

    def text(self, t: tuple, path: str) -> str:
        return _text(t[self.index[path]])


def _text(raw: bytes) -> str:
    """A string item as unpacked (its NUL included) -> str."""
    return raw[:-1].decode('utf-8', errors='replace')


def _spec(mapping: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    """A sizes/fixed mapping as a hashable key."""
    return tuple(sorted(mapping.items()))


@lru_cache(maxsize=512)
def _compile(definitions: MsgDefinitions, msg_type: str, sizes: tuple, fixed: tuple) -> _Compiled:
    """The layout of ``msg_type`` for ``sizes`` and ``fixed`` (as `_spec` tuples)."""
    return _Compiled(_Builder(definitions, msg_type, dict(sizes), dict(fixed)))


class _Probe:
    """Reads from a buffer the sizes a layout needs beyond the given ones (string lengths, the
    counts of unsized sequences), walking the definition, and returns the layout for them.

    The payload offset of each count depends only on the counts before it, so each step is
    remembered by the tuple of counts read so far. With ``targets`` the layout covers the
    message only up to those fields (a peek).
    """

    def __init__(
        self, definitions: MsgDefinitions, msg_type: str, sizes: Sizes, fixed: Fixed, targets: Sequence[str] = ()
    ) -> None:
        self.definitions, self.msg_type, self.targets = definitions, msg_type, tuple(targets)
        self.sizes, self.fixed = dict(sizes), dict(fixed)
        self._steps: dict[tuple[int, ...], tuple[str, int, int, int] | _Compiled] = {}

    def layout(self, buf: bytes) -> _Compiled | None:
        """The layout of ``buf``, or None if it is truncated or its counts are impossible."""
        steps = self._steps
        if len(steps) > _CACHE_LIMIT:
            steps.clear()
        read: tuple[int, ...] = ()
        try:
            step = steps.get(read) or self._step(read)
            while step.__class__ is tuple:
                _, count_at, element_size, is_string = step
                n = _U32.unpack_from(buf, count_at)[0] - is_string  # a string's count has its NUL
                if n < 0 or count_at + 4 + n * element_size > len(buf):
                    return None
                read += (n,)
                step = steps.get(read) or self._step(read)
        except (struct.error, _BoundExceeded):
            return None
        return step  # type: ignore[return-value]

    def _step(self, read: tuple[int, ...]) -> tuple[str, int, int, int] | _Compiled:
        sizes = dict(self.sizes)
        for k, n in enumerate(read):
            before = self._steps[read[:k]]
            assert not isinstance(before, _Compiled)
            sizes[before[0]] = n
        try:
            b = _Builder(self.definitions, self.msg_type, sizes, self.fixed, probe=True, targets=self.targets)
            step: tuple[str, int, int, int] | _Compiled = _Compiled(b)
        except _Need as need:  # (path, buffer offset of its count, element bytes, 1 for a string)
            step = (need.path, 4 + need.pos, need.element_size, int(need.is_string))
        self._steps[read] = step
        return step


class _FastReader:
    """Decodes one message type with expected sequence sizes (one or more alternatives) and any
    string lengths. The layout last used for a buffer length is tried first: its checks (every
    count) prove a match, so the hot path reads no count beforehand."""

    def __init__(self, definitions: MsgDefinitions, msg_type: str, alternatives: Sequence[tuple[Sizes, Fixed]]):
        self._probes = [_Probe(definitions, msg_type, sizes, fixed) for sizes, fixed in alternatives]
        self._by_length: dict[int, _Compiled] = {}

    def unpack(self, buf: bytes) -> tuple[_Compiled, tuple] | None:
        """(layout, values) if ``buf`` fits an alternative and passes its checks, else None."""
        c = self._by_length.get(len(buf))
        if c is not None:
            t = c.unpack(buf)
            if t is not None:
                return c, t
        for probe in self._probes:
            c = probe.layout(buf)
            if c is None:
                continue
            t = c.unpack(buf)
            if t is not None:
                if len(self._by_length) > _CACHE_LIMIT:
                    self._by_length.clear()
                self._by_length[len(buf)] = c
                return c, t
        return None


class _Peeker:
    """Reads the scalar/string fields ``targets`` of a message (strings raw) without the rest.

    Like `_FastReader`, the prefix layout last seen for a buffer length is tried first (its
    count checks prove it fits), else the counts are read by walking the definition.
    """

    def __init__(self, definitions: MsgDefinitions, msg_type: str, targets: tuple[str, ...]) -> None:
        self._probe = _Probe(definitions, msg_type, {}, {}, targets)
        self._targets = targets
        self._by_length: dict[int, tuple[_Compiled, Callable[[tuple], tuple]]] = {}

    def __call__(self, buf: bytes) -> tuple | None:
        """The values, or None if ``buf`` is unreadable."""
        try:
            if buf[:2] != _ENCAPSULATION[:2]:
                return None
            known = self._by_length.get(len(buf))
            if known is not None:
                c, get = known
                t = c.st.unpack_from(buf, 4)
                if c.counts_match(t):
                    return get(t)
            found = self._probe.layout(buf)
            if found is None:
                return None
            get = found.getter(self._targets)
            t = found.st.unpack_from(buf, 4)
            if len(self._by_length) > _CACHE_LIMIT:
                self._by_length.clear()
            self._by_length[len(buf)] = (found, get)
            return get(t)
        except (struct.error, TypeError):
            return None


# ------------------------------------------------------------------------- any message; the exact reader
def _flatten(value: Mapping[str, Any], prefix: str, values: dict, sizes: dict) -> None:
    for key, v in value.items():
        path = prefix + key
        if isinstance(v, Mapping):
            _flatten(v, path + '.', values, sizes)
        elif isinstance(v, str | bytes):
            data = v.encode('utf-8') if isinstance(v, str) else v
            values[path], sizes[path] = data, len(data)
        elif isinstance(v, list | tuple) and v and isinstance(v[0], Mapping | str | bytes):
            sizes[path] = len(v)
            for i, element in enumerate(v):
                _flatten({f'{key}[{i}]': element}, prefix, values, sizes)
        else:
            a = np.asarray(v)
            if a.ndim:
                sizes[path] = a.size
                if a.size:
                    values[path] = a.reshape(1, -1)
            else:
                values[path] = a


class _Reader:
    """Field-by-field CDR reader over a definition: slow, exact error messages; used when the
    fast layout misses."""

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

    def string(self, field: str) -> str:
        n = self.u32(field)
        start = self._take(n, 1, field)
        if n == 0 or self.buf[start + n - 1] != 0:
            raise MalformedMessage(f'{self.what}.{field}', 'string without its NUL terminator')
        return bytes(self.buf[start : start + n - 1]).decode('utf-8', errors='replace')

    def primitives(self, type_: str, n: int, field: str) -> np.ndarray:
        _, np_code, size = _PRIMITIVES[type_]
        if n == 0:
            out = np.empty(0, dtype=np_code)
        else:
            out = np.frombuffer(self.buf, dtype=np_code, count=n, offset=self._take(size * n, size, field))
        return out != 0 if type_ == 'bool' else out

    def message(self, defs: MsgDefinitions, msg_type: str, prefix: str) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in defs.get(msg_type).fields or (_EMPTY_MESSAGE_MEMBER,):
            path = prefix + f.name
            if f.array is None:
                out[f.name] = self._single(defs, f, path)
                continue
            if f.array == 'fixed':
                assert f.length is not None
                n = f.length
            else:
                n = self.u32(path)
                if f.length is not None and n > f.length:
                    raise MalformedMessage(f'{self.what}.{path}', f'{n} elements, bound {f.length}')
            if f.type in _PRIMITIVES:
                out[f.name] = self.primitives(f.type, n, path)
            else:
                if n > len(self.buf):
                    raise MalformedMessage(f'{self.what}.{path}', 'truncated message')
                out[f.name] = [self._single(defs, f, f'{path}[{i}]') for i in range(n)]
        return out

    def _single(self, defs: MsgDefinitions, f: MsgField, path: str) -> Any:
        if f.type in _PRIMITIVES:
            value = self.primitives(f.type, 1, path)[0]
            return bool(value) if f.type == 'bool' else value.item()
        if f.type == 'string':
            return self.string(path)
        if f.type == 'wstring':
            raise ValueError(f'{self.what}.{path}: wstring is not supported by the codec')
        return self.message(defs, f.type, path + '.')

    # -------------------------------------------------------------- checks of the content
    def finite(self, field: str, values: np.ndarray) -> np.ndarray:
        if not np.isfinite(values).all():
            bad = int(values.size - np.count_nonzero(np.isfinite(values)))
            raise MalformedMessage(f'{self.what}.{field}', f'{bad} non-finite value(s) (NaN or Inf)')
        return values

    def complex_array(self, value: Mapping[str, Any], field: str, expected: tuple[int, ...] | None) -> np.ndarray:
        """A decoded ComplexArray -> complex array of its shape, checked."""
        shape = tuple(int(s) for s in value['shape'])
        re, im = value['re'], value['im']
        name = f'{self.what}.{field}'
        if not shape:
            raise MalformedMessage(name, 'empty shape (a scalar is shape [1])')
        n = int(np.prod(shape, dtype=np.int64))
        if re.size != n or im.size != n:
            raise MalformedMessage(name, f'len(re)={re.size}, len(im)={im.size}, but prod(shape {shape}) = {n}')
        if expected is not None and shape != expected:
            raise MalformedMessage(name, f'shape {shape} does not match expected {expected}')
        self.finite(field + '.re', re)
        self.finite(field + '.im', im)
        return (re + 1j * im).reshape(shape)

    def positions(self, values: np.ndarray, field: str, n: int) -> np.ndarray:
        if values.size != 3 * n:
            raise MalformedMessage(f'{self.what}.{field}', f'length {values.size} does not fit shape ({n}, 3)')
        return self.finite(field, values).reshape(n, 3).copy()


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


def _has_field(defs: MsgDefinitions, msg_type: str, path: str) -> bool:
    """True if ``msg_type`` has the (dotted, nested) field ``path``."""
    *parents, leaf = path.split('.')
    for name in parents:
        try:
            msg_type = defs.get(msg_type).field(name).type
        except KeyError:
            return False
    return any(f.name == leaf for f in defs.get(msg_type).fields)


def _run_sizes(defs: MsgDefinitions, msg_type: str, prefixes: Sequence[str], run_n: int) -> dict[str, int]:
    """The size of every ``<prefix>run_id`` string: none needed for '' (its default), but a
    non-empty run id on a definition without the field is a KeyError naming it."""
    if not run_n:
        return {}
    out = {}
    for prefix in prefixes:
        if not _has_field(defs, msg_type, prefix + 'run_id'):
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


def _strings(**byte_counts: int) -> dict[str, int]:
    """String sizes by path; ``__`` in a keyword stands for the path's dot."""
    return {name.replace('__', '.'): n for name, n in byte_counts.items()}


@lru_cache(maxsize=256)
def _pulse_layout(
    defs: MsgDefinitions, frame_n: int, design_n: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int, run_n: int = 0
) -> _Compiled:
    sizes, fixed = _pulse_spec(n_tx, n_rx, k_dl, k_ul)
    sizes |= _strings(
        header__frame_id=frame_n, design_id=design_n, state__header__frame_id=frame_n, state__design_id=design_n
    )
    sizes |= _run_sizes(defs, PULSE_TYPE, ('', 'state.'), run_n)
    return _compile(defs, PULSE_TYPE, _spec(sizes), _spec(fixed))


@lru_cache(maxsize=256)
def _ma_state_layout(
    defs: MsgDefinitions, frame_n: int, design_n: int, n_tx: int, n_rx: int, run_n: int = 0
) -> _Compiled:
    sizes: dict[str, int] = _strings(header__frame_id=frame_n, design_id=design_n)
    sizes |= _run_sizes(defs, MA_STATE_TYPE, ('',), run_n)
    fixed: dict[str, Any] = {}
    _ma_state_spec(sizes, fixed, '', n_tx, n_rx)
    return _compile(defs, MA_STATE_TYPE, _spec(sizes), _spec(fixed))


@lru_cache(maxsize=256)
def _observation_layout(
    defs: MsgDefinitions,
    frame_n: int,
    observer_n: int,
    n_samples: int,
    design_n: int,
    n_reference: int,
    run_n: int = 0,
) -> _Compiled:
    sizes, fixed = _observation_spec(n_samples, n_reference)
    sizes |= _strings(header__frame_id=frame_n, observer=observer_n, design_id=design_n)
    sizes |= _run_sizes(defs, OBSERVATION_TYPE, ('',), run_n)
    return _compile(defs, OBSERVATION_TYPE, _spec(sizes), _spec(fixed))


@lru_cache(maxsize=256)
def _cpi_status_packer(
    defs: MsgDefinitions, frame_n: int, node_n: int, run_n: int = 0
) -> tuple[Callable[..., bytes], tuple[str, ...]]:
    """(packer of `_STATUS_ENCODED` + the fields of `_STATUS_EXTRA` the .msg has, those fields)."""
    sizes = _strings(header__frame_id=frame_n, node=node_n) | _run_sizes(defs, CPI_STATUS_TYPE, ('',), run_n)
    c = _compile(defs, CPI_STATUS_TYPE, _spec(sizes), ())
    extra = tuple(f for f in _STATUS_EXTRA if f in c.index)
    return c.packer(_STATUS_ENCODED + extra), extra


@lru_cache(maxsize=64)
def _pulse_reader(defs: MsgDefinitions, n_tx: int, n_rx: int, k_dl: int, k_ul: int) -> _FastReader:
    """Pulses with no UL symbols (bs_tx draws none) or K_UL of them."""
    return _FastReader(defs, PULSE_TYPE, [_pulse_spec(n_tx, n_rx, k_dl, ul) for ul in dict.fromkeys((0, k_ul))])


@lru_cache(maxsize=64)
def _observation_reader(defs: MsgDefinitions, n_samples: int) -> _FastReader:
    """Observations with any reference (Eve's one sample, none, unset): `_reference_value` checks it."""
    return _FastReader(defs, OBSERVATION_TYPE, [_observation_spec(n_samples)])


@lru_cache(maxsize=4)
def _cpi_status_reader(defs: MsgDefinitions) -> _FastReader:
    return _FastReader(defs, CPI_STATUS_TYPE, [({}, {})])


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


# ------------------------------------------------------------------------- decoded data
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


def _check_index(what: str, pulse: int, n_pulses: int, expected_pulses: int) -> None:
    if n_pulses != expected_pulses:
        raise MalformedMessage(f'{what}.n_pulses', f'{n_pulses} != L = {expected_pulses}')
    if pulse >= n_pulses:
        raise MalformedMessage(f'{what}.pulse', f'{pulse} not in 0 .. {n_pulses - 1}')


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


def _run_of(c: _Compiled, t: tuple, prefix: str = '') -> str:
    """The run id of a decoded tuple ('' if the layout's .msg has no run id)."""
    i = c.index.get(prefix + 'run_id')
    return '' if i is None else _text(t[i])


_OBSERVATION_SCALAR = ('cpi', 'pulse', 'observer_index', 'combined.re[0]', 'combined.im[0]', 'design_id')


def _reference_value(c: _Compiled, t: tuple) -> tuple[bool, complex | None]:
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
) -> tuple[_Compiled, tuple] | None:
    """(layout, values) when ``buf`` has the expected layout and passes every check; None when the
    exact reader must decide (another layout, a NaN, ...). Raises MalformedMessage for a bad
    index or observer."""
    if n_samples is None:
        return None
    fast = _observation_reader(defs, n_samples).unpack(buf)
    if fast is None or not _reference_value(*fast)[0]:
        return None
    c, t = fast
    _check_index('Observation', t[c.index['pulse']], t[c.index['n_pulses']], n_pulses)
    if observer is not None:
        who = c.text(t, 'observer')
        if who != observer:
            raise MalformedMessage('Observation.observer', f'{who!r} != {observer!r}')
    return c, t


def _decode_pulse_exact(
    buf: bytes, defs: MsgDefinitions, n_pulses: int, n_tx: int, n_rx: int, k_dl: int, k_ul: int
) -> PulseData:
    r = _Reader(buf, 'Pulse')
    m = r.message(defs, PULSE_TYPE, '')
    cpi, pulse, state = m['cpi'], m['pulse'], m['state']
    x = r.complex_array(m['x'], 'x', (n_tx,))
    dl = r.complex_array(m['dl_symbols'], 'dl_symbols', (k_dl,))
    ul = r.complex_array(m['ul_symbols'], 'ul_symbols', None)
    if ul.shape not in ((0,), (k_ul,)):
        raise MalformedMessage('Pulse.ul_symbols', f'shape {ul.shape} is neither (0,) nor ({k_ul},)')
    _check_index('Pulse', pulse, m['n_pulses'], n_pulses)
    if (state['cpi'], state['pulse']) != (cpi, pulse):
        raise MalformedMessage('Pulse.state', f'(cpi, pulse) = {(state["cpi"], state["pulse"])} != {(cpi, pulse)}')
    if (state['n_tx'], state['n_rx']) != (n_tx, n_rx):
        raise MalformedMessage('Pulse.state', f'(n_tx, n_rx) = {(state["n_tx"], state["n_rx"])} != {(n_tx, n_rx)}')
    tx = r.positions(state['tx_positions_m'], 'state.tx_positions_m', n_tx)
    rx = r.positions(state['rx_positions_m'], 'state.rx_positions_m', n_rx)
    run_id = m.get('run_id', '')
    if state.get('run_id', '') != run_id:
        raise MalformedMessage('Pulse.state.run_id', f"{state.get('run_id', '')!r} != the pulse's {run_id!r}")
    return PulseData(cpi, pulse, m['design_id'], x, dl, ul, tx, rx, run_id)


def _decode_observation_exact(
    buf: bytes, defs: MsgDefinitions, n_pulses: int, n_samples: int | None, observer: str | None
) -> ObservationData:
    r = _Reader(buf, 'Observation')
    m = r.message(defs, OBSERVATION_TYPE, '')
    pos = r.positions(m['observer_position_m'], 'observer_position_m', 1)[0]
    samples = r.complex_array(m['samples'], 'samples', None if n_samples is None else (n_samples,))
    combined = r.complex_array(m['combined'], 'combined', (1,))
    reference = None
    if len(m['reference']['shape']) or m['reference']['re'].size or m['reference']['im'].size:
        ref = r.complex_array(m['reference'], 'reference', None)  # unset (shape []): a typed message without it
        if ref.size > 1:
            raise MalformedMessage('Observation.reference', f'shape {ref.shape}: one sample or none')
        reference = complex(ref.reshape(-1)[0]) if ref.size else None
    _check_index('Observation', m['pulse'], m['n_pulses'], n_pulses)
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
        self._peekers: dict[tuple[str, tuple[str, ...]], _Peeker] = {}
        self._run_readers: dict[str, Callable[[bytes], bytes | None] | None] = {}

    def _peeker(self, msg_type: str, targets: tuple[str, ...], with_run: bool = False) -> _Peeker:
        """The peeker of ``targets`` (and ``run_id`` if asked and the .msg has it)."""
        key = (msg_type, targets)
        peeker = self._peekers.get(key)
        if peeker is None:
            if with_run and _has_field(self.definitions, msg_type, 'run_id'):
                targets = (*targets, 'run_id')
            peeker = self._peekers[key] = _Peeker(self.definitions, msg_type, targets)
        return peeker

    # ------------------------------------------------------------------ any message
    def encode_message(self, msg_type: str, value: Mapping[str, Any]) -> bytes:
        """CDR bytes of any message from nested values, through the same layouts as the fast encoders.

        ``value`` maps field names to values: a nested message as a mapping, a string as str,
        a primitive array as a sequence or 1-D array, an array of strings or messages as a list.
        Fields left out take their .msg default (zero, empty). Fixed arrays' sizes are checked.
        """
        defs = self.definitions
        values: dict[str, Any] = {}
        sizes: dict[str, int] = {}
        _flatten(value, '', values, sizes)
        c = _compile(defs, msg_type, _spec(sizes), ())  # one layout per set of sizes (the player's re-encoding)
        return c.encode_rows(1, values)[0]

    def decode_message(self, buf: bytes, msg_type: str) -> dict[str, Any]:
        """Any message's CDR bytes -> nested values (as `encode_message` takes them; primitive
        arrays as numpy arrays, bools as bool). Raises MalformedMessage naming a truncated field or
        a string without its NUL."""
        defs = self.definitions
        return _Reader(buf, msg_type.rsplit('/', 1)[-1]).message(defs, msg_type, '')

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
                _check_index('Pulse', pulse, n, n_pulses)
                run_id = _run_of(c, t)
                if _run_of(c, t, 'state.') == run_id:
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
            cpi, pulse, index, complex(re, im), _text(design_id), _reference_value(c, t)[1], _run_of(c, t)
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
                _run_of(c, t),
            )
        return _decode_observation_exact(buf, defs, n_pulses, n_samples, observer)

    def decode_cpi_status(self, buf: bytes) -> CpiStatusData:
        """CpiStatus CDR bytes -> :class:`CpiStatusData`; MalformedMessage if they are not one."""
        defs = self.definitions
        fast = _cpi_status_reader(defs).unpack(buf)
        if fast is None:
            m = _Reader(buf, 'CpiStatus').message(defs, CPI_STATUS_TYPE, '')  # names what is wrong
            values = tuple(m[name] for name in _STATUS_DECODED)
            run_id, foreign, held = m.get('run_id', ''), m.get('foreign_messages', 0), m.get('design_held', False)
        else:
            c, t = fast
            cpi, node, *counts, complete = c.getter(_STATUS_DECODED)(t)
            if complete > 1:
                raise MalformedMessage('CpiStatus.complete', f'{complete} is not a bool')
            values = (cpi, _text(node), *counts, complete)
            run_id = _run_of(c, t)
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
        has_flag = _has_field(self.definitions, msg_type, flag)
        fields = (*targets, flag) if has_flag else targets
        found = self._peeker(msg_type, fields, with_run=True)(buf)
        if found is None:
            return None
        run_id = _text(found[len(fields)]) if len(found) > len(fields) else ''
        return _text(found[0]), found[1], run_id, bool(found[2]) if has_flag else False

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
        if buf[:2] != _ENCAPSULATION[:2]:
            return None
        frame = _U32.unpack_from(buf, 12)[0]
        pos = 16 + frame
        pos += -(pos - 4) % 4
        n = _U32.unpack_from(buf, pos)[0]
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
decode_pulse = installed.decode_pulse
decode_observation_scalar = installed.decode_observation_scalar
decode_observation = installed.decode_observation
decode_cpi_status = installed.decode_cpi_status
peek_cpi = installed.peek_cpi
peek_reference = installed.peek_reference
peek_design = installed.peek_design
run_id_reader = installed.run_id_reader

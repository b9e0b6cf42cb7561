"""Byte layouts compiled from .msg definitions: one ``struct`` and one numpy record per message shape.

A layout is compiled for a message type and its variable sizes (string byte lengths, sequence
counts; fixed contents such as a ComplexArray's shape ``[n]``) into one ``struct.Struct``
(explicit pad bytes) and the same bytes as a numpy record dtype (`Layout`). The bytes are what
rclpy produces for the same message: little-endian plain CDR, alignment relative to the payload
after the 4-byte encapsulation header, strings with their NUL, no alignment before an empty
sequence; padding bytes are zero. Field names are the .msg field paths (``header.stamp.sec``,
``x.re``, ``state.tx_positions_m``); a count on the wire is ``<path>#count``. A field added to
a .msg needs no edit anywhere: it is laid out as its default (zero, empty, or the .msg default).

Reading (`Probe`, `FastReader`, `Peeker`): a buffer's string lengths (and the counts of the
sequences whose size is not given) are read by walking the definition; the layout compiled for
them is remembered by buffer length, so the hot path reads none; its checks (every count and
fixed content) prove that a buffer fits. The field-by-field reader of any message is
:mod:`maisac_ros.wire.cdr`; the per-message fast path on these layouts is
:mod:`maisac_ros.wire.messages`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping, Sequence
from functools import lru_cache
from operator import itemgetter
from typing import Any

import numpy as np

from maisac_ros.wire.definitions import MsgDefinitions, MsgField

__all__ = [
    'EMPTY_MESSAGE_MEMBER',
    'ENCAPSULATION',
    'FLOATS',
    'PRIMITIVES',
    'U32',
    'FastReader',
    'Fixed',
    'Layout',
    'Peeker',
    'Probe',
    'Sizes',
    'compile_layout',
    'decode_text',
    'default_value',
    'spec_key',
]

ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR little-endian, no options
U32 = struct.Struct('<I')
_CACHE_LIMIT = 256  # layouts remembered per reader (string lengths seen); cleared beyond

#: CDR primitive -> (struct code, numpy code, size = alignment in bytes)
PRIMITIVES: dict[str, tuple[str, str, int]] = {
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
FLOATS = frozenset({'float32', 'float64'})
#: What rosidl gives a message with no fields (IDL structures need a member): one uint8.
EMPTY_MESSAGE_MEMBER = MsgField('structure_needs_at_least_one_member', 'uint8')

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


def default_value(field: MsgField) -> Any:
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
    if field.type not in PRIMITIVES:
        return None

    def one(token: str) -> Any:
        token = token.strip()
        if field.type == 'bool':
            return int(token.lower() in ('true', '1'))
        if field.type in FLOATS:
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
        for field in self.definitions.get(msg_type).fields or (EMPTY_MESSAGE_MEMBER,):
            self._field(field, prefix + field.name)

    def _field(self, field: MsgField, path: str) -> None:
        primitive = field.type in PRIMITIVES
        if field.type in ('wstring', 'time', 'duration'):
            raise ValueError(f'{self.msg_type}: field {path!r} of type {field.type!r} is not supported by the codec')
        default = default_value(field)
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
                element = PRIMITIVES[field.type][2] if primitive else 1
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
        code, np_code, size = PRIMITIVES[type_]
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
            if type_ in FLOATS:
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


class Layout:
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
        template['_encapsulation'] = np.frombuffer(ENCAPSULATION, 'V4')[0]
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
        scope: dict[str, Any] = {'encapsulation': ENCAPSULATION, 'pack': self.st.pack}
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
        if len(buf) < 4 + self.size or buf[:2] != ENCAPSULATION[:2]:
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
        return decode_text(t[self.index[path]])


def decode_text(raw: bytes) -> str:
    """A string item as unpacked (its NUL included) -> str."""
    return raw[:-1].decode('utf-8', errors='replace')


def spec_key(mapping: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    """A sizes/fixed mapping as a hashable key."""
    return tuple(sorted(mapping.items()))


@lru_cache(maxsize=512)
def compile_layout(definitions: MsgDefinitions, msg_type: str, sizes: tuple, fixed: tuple) -> Layout:
    """The layout of ``msg_type`` for ``sizes`` and ``fixed`` (as `spec_key` tuples)."""
    return Layout(_Builder(definitions, msg_type, dict(sizes), dict(fixed)))


class Probe:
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
        self._steps: dict[tuple[int, ...], tuple[str, int, int, int] | Layout] = {}

    def layout(self, buf: bytes) -> Layout | None:
        """The layout of ``buf``, or None if it is truncated or its counts are impossible."""
        steps = self._steps
        if len(steps) > _CACHE_LIMIT:
            steps.clear()
        read: tuple[int, ...] = ()
        try:
            step = steps.get(read) or self._step(read)
            while step.__class__ is tuple:
                _, count_at, element_size, is_string = step
                n = U32.unpack_from(buf, count_at)[0] - is_string  # a string's count has its NUL
                if n < 0 or count_at + 4 + n * element_size > len(buf):
                    return None
                read += (n,)
                step = steps.get(read) or self._step(read)
        except (struct.error, _BoundExceeded):
            return None
        return step  # type: ignore[return-value]

    def _step(self, read: tuple[int, ...]) -> tuple[str, int, int, int] | Layout:
        sizes = dict(self.sizes)
        for k, n in enumerate(read):
            before = self._steps[read[:k]]
            assert not isinstance(before, Layout)
            sizes[before[0]] = n
        try:
            b = _Builder(self.definitions, self.msg_type, sizes, self.fixed, probe=True, targets=self.targets)
            step: tuple[str, int, int, int] | Layout = Layout(b)
        except _Need as need:  # (path, buffer offset of its count, element bytes, 1 for a string)
            step = (need.path, 4 + need.pos, need.element_size, int(need.is_string))
        self._steps[read] = step
        return step


class FastReader:
    """Decodes one message type with expected sequence sizes (one or more alternatives) and any
    string lengths. The layout last used for a buffer length is tried first: its checks (every
    count) prove a match, so the hot path reads no count beforehand."""

    def __init__(self, definitions: MsgDefinitions, msg_type: str, alternatives: Sequence[tuple[Sizes, Fixed]]):
        self._probes = [Probe(definitions, msg_type, sizes, fixed) for sizes, fixed in alternatives]
        self._by_length: dict[int, Layout] = {}

    def unpack(self, buf: bytes) -> tuple[Layout, tuple] | None:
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


class Peeker:
    """Reads the scalar/string fields ``targets`` of a message (strings raw) without the rest.

    Like `FastReader`, the prefix layout last seen for a buffer length is tried first (its
    count checks prove it fits), else the counts are read by walking the definition.
    """

    def __init__(self, definitions: MsgDefinitions, msg_type: str, targets: tuple[str, ...]) -> None:
        self._probe = Probe(definitions, msg_type, {}, {}, targets)
        self._targets = targets
        self._by_length: dict[int, tuple[Layout, Callable[[tuple], tuple]]] = {}

    def __call__(self, buf: bytes) -> tuple | None:
        """The values, or None if ``buf`` is unreadable."""
        try:
            if buf[:2] != ENCAPSULATION[:2]:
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

"""CDR bytes of nested values by walking the .msg definitions field by field (no layout compiled).

`maisac_ros.wire.cdr.encode` compiles a byte layout for every set of string and sequence sizes:
the right thing for the per-pulse messages (one layout, many messages), too slow for a message of
many nested messages whose sizes change (a ``visualization_msgs/msg/MarkerArray``: tens of
markers, hundreds of points; ~40 ms there, ~1 ms here). `encode_tree` takes the values
`cdr.encode` takes (a nested message as a mapping, a string as str, a primitive array as a
sequence or array, a sequence of messages as a list; fields left out take their .msg default,
else zero / empty) and, for
a sequence of messages whose fields are all float64 (``geometry_msgs/msg/Point``), also an
(n, k) float array.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import numpy as np

from maisac_ros.wire.definitions import MsgDefinitions, MsgField
from maisac_ros.wire.layout import EMPTY_MESSAGE_MEMBER, PRIMITIVES

__all__ = ['TreeWriter', 'encode_tree']

_STRUCTS = {name: np.dtype(code) for name, (_, code, _) in PRIMITIVES.items()}


class TreeWriter:
    """A CDR payload written field by field: `message` appends a message's fields, `u32` a count;
    `copy` continues from what is written so far (a message whose first part is the same every
    time is written once, then copied and finished)."""

    __slots__ = ('defs', 'out', 'pos')

    def __init__(self, defs: MsgDefinitions) -> None:
        self.defs = defs
        self.out = bytearray(b'\x00\x01\x00\x00')  # little-endian CDR encapsulation
        self.pos = 0  # offset in the payload (alignment counts from here)

    def copy(self) -> TreeWriter:
        other = TreeWriter(self.defs)
        other.out, other.pos = bytearray(self.out), self.pos
        return other

    def data(self) -> bytes:
        """The CDR bytes so far (with the encapsulation header)."""
        return bytes(self.out)

    def _align(self, n: int) -> None:
        pad = -self.pos % n
        if pad:
            self.out += b'\x00' * pad
            self.pos += pad

    def _raw(self, data: bytes, align: int) -> None:
        self._align(align)
        self.out += data
        self.pos += len(data)

    def u32(self, n: int) -> None:
        self._raw(int(n).to_bytes(4, 'little'), 4)

    def string(self, text: str | bytes) -> None:
        data = (text.encode('utf-8') if isinstance(text, str) else bytes(text)) + b'\x00'
        self.u32(len(data))
        self._raw(data, 1)

    def primitives(self, type_: str, values: Any) -> None:
        dtype = _STRUCTS[type_]
        a = np.asarray(values, dtype=dtype).reshape(-1)
        if a.size:
            self._raw(a.tobytes(), dtype.itemsize)

    def message(self, msg_type: str, value: Mapping[str, Any]) -> None:
        for f in _fields(self.defs, msg_type):
            v = value.get(f.name)
            if f.array is None:
                self.single(f, v)
                continue
            if f.array == 'fixed':
                n = f.length or 0
            else:
                n = 0 if v is None else len(v)
                self.u32(n)
            if f.type in PRIMITIVES:
                self.primitives(f.type, np.zeros(n) if v is None else v)
            elif f.type == 'string':
                for text in v or [''] * n:
                    self.string(text)
            elif isinstance(v, np.ndarray) and _all_float64(self.defs, f.type):
                if v.size:  # a float64 struct needs 8-byte alignment: its rows follow each other
                    self._raw(np.ascontiguousarray(v, '<f8').tobytes(), 8)
            else:
                for element in v or [{}] * n:
                    self.message(f.type, element)

    def single(self, f: MsgField, v: Any) -> None:
        if v is None and f.default is not None:
            v = _default(f)
        if f.type in PRIMITIVES:
            dtype = _STRUCTS[f.type]
            self._raw(np.asarray(0 if v is None else v, dtype=dtype).tobytes(), dtype.itemsize)
        elif f.type == 'string':
            self.string('' if v is None else v)
        elif f.type == 'wstring':
            raise ValueError(f'{f.name}: wstring is not supported by the codec')
        else:
            self.message(f.type, v or {})


@lru_cache(maxsize=256)
def _fields(defs: MsgDefinitions, msg_type: str) -> tuple[MsgField, ...]:
    return defs.get(msg_type).fields or (EMPTY_MESSAGE_MEMBER,)


def _default(f: MsgField) -> Any:
    """A single field's .msg default (``float64 w 1.0``) as a value."""
    text = str(f.default).strip()
    if f.type == 'string':
        return text.strip('"\'')
    if f.type == 'bool':
        return text.lower() in ('true', '1')
    return float(text) if f.type in ('float32', 'float64') else int(text, 0)


@lru_cache(maxsize=64)
def _float64_fields(defs: MsgDefinitions, msg_type: str) -> bool:
    fields = defs.get(msg_type).fields
    return bool(fields) and all(f.type == 'float64' and f.array is None for f in fields)


def _all_float64(defs: MsgDefinitions, msg_type: str) -> bool:
    return _float64_fields(defs, msg_type)


def encode_tree(definitions: MsgDefinitions, msg_type: str, value: Mapping[str, Any]) -> bytes:
    """CDR bytes (with the encapsulation header) of ``value``, a ``msg_type`` of ``definitions``."""
    writer = TreeWriter(definitions)
    writer.message(msg_type, value)
    return writer.data()

"""Any message's CDR bytes from and to nested values, through the compiled layouts; the exact reader.

`encode` lays a message out with the layout compiled for its sizes
(:func:`maisac_ros.wire.layout.compile_layout`), so any message of any .msg definitions encodes
through the same code as the fast path. `FieldReader` reads a message field by field: slow, but
it names the field that is truncated or malformed; the fast path falls back to it when a
buffer does not fit its layout (:mod:`maisac_ros.wire.messages`), and `decode` is it over a
whole message. Decoded values: a nested message as a dict, a string as str, a primitive array as
a numpy array (bools as bool), an array of strings or messages as a list.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from maisac_ros.wire.definitions import MsgDefinitions, MsgField
from maisac_ros.wire.layout import EMPTY_MESSAGE_MEMBER, PRIMITIVES, U32, compile_layout, spec_key
from maisac_ros.wire.values import MalformedMessage

__all__ = ['FieldReader', 'decode', 'encode']


def encode(definitions: MsgDefinitions, msg_type: str, value: Mapping[str, Any]) -> bytes:
    """CDR bytes of any message from nested values (as `decode` returns them).

    ``value`` maps field names to values: a nested message as a mapping, a string as str, a
    primitive array as a sequence or 1-D array, an array of strings or messages as a list.
    Fields left out take their .msg default (zero, empty). Fixed arrays' sizes are checked.
    """
    values: dict[str, Any] = {}
    sizes: dict[str, int] = {}
    _flatten(value, '', values, sizes)
    layout = compile_layout(definitions, msg_type, spec_key(sizes), ())  # one layout per set of sizes
    return layout.encode_rows(1, values)[0]


def decode(definitions: MsgDefinitions, buf: bytes, msg_type: str) -> dict[str, Any]:
    """Any message's CDR bytes -> nested values (as `encode` takes them). Raises
    MalformedMessage naming a truncated field or a string without its NUL."""
    return FieldReader(buf, msg_type.rsplit('/', 1)[-1]).message(definitions, msg_type, '')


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


class FieldReader:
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
        return U32.unpack_from(self.buf, self._take(4, 4, field))[0]

    def string(self, field: str) -> str:
        n = self.u32(field)
        start = self._take(n, 1, field)
        if n == 0 or self.buf[start + n - 1] != 0:
            raise MalformedMessage(f'{self.what}.{field}', 'string without its NUL terminator')
        return bytes(self.buf[start : start + n - 1]).decode('utf-8', errors='replace')

    def primitives(self, type_: str, n: int, field: str) -> np.ndarray:
        _, np_code, size = PRIMITIVES[type_]
        if n == 0:
            out = np.empty(0, dtype=np_code)
        else:
            out = np.frombuffer(self.buf, dtype=np_code, count=n, offset=self._take(size * n, size, field))
        return out != 0 if type_ == 'bool' else out

    def message(self, defs: MsgDefinitions, msg_type: str, prefix: str) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in defs.get(msg_type).fields or (EMPTY_MESSAGE_MEMBER,):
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
            if f.type in PRIMITIVES:
                out[f.name] = self.primitives(f.type, n, path)
            else:
                if n > len(self.buf):
                    raise MalformedMessage(f'{self.what}.{path}', 'truncated message')
                out[f.name] = [self._single(defs, f, f'{path}[{i}]') for i in range(n)]
        return out

    def _single(self, defs: MsgDefinitions, f: MsgField, path: str) -> Any:
        if f.type in PRIMITIVES:
            value = self.primitives(f.type, 1, path)[0]
            return bool(value) if f.type == 'bool' else value.item()
        if f.type == 'string':
            return self.string(path)
        if f.type == 'wstring':
            raise ValueError(f'{self.what}.{path}: wstring is not supported by the codec')
        return self.message(defs, f.type, path + '.')

"""Bags recorded with other .msg definitions than the installed ones: their messages re-encoded.

A bag stores each channel's ``ros2msg`` schema (the .msg text of its type and dependencies).
When it differs from the installed definition — a bag recorded before a field was added, such
as the ``run_id`` of issue 11 — the recorded CDR bytes cannot go to today's nodes as they are:
their decoders would read the fields at the wrong offsets. `Reencoder` decodes such a message
with a :class:`~maisac_ros.ros.codec.Codec` over the bag's own schema and encodes it with the
installed one: a field the bag lacks takes its default (``run_id`` '': the message is of no
run, and an unbound node joins it), a field the installed type lacks is dropped. A field of
both whose type changed cannot be carried over and is refused up front.

The player (`maisac_ros.nodes.player`) uses it; `maisac view` and `maisac league` decode with the
bag's own schemas (mcap-ros2-support) and need no conversion.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from maisac_ros.errors import MaisacInputError
from maisac_ros.wire.definitions import MsgDefinition, MsgDefinitions, MsgField
from maisac_ros.wire.messages import Codec, installed

__all__ = ['Reencoder']


def _same_shape(a: MsgField, b: MsgField) -> bool:
    """The two fields hold the same kind of value (type, array kind and size, string bound)."""
    return (a.type, a.array, a.length, a.string_bound) == (b.type, b.array, b.length, b.string_bound)


class Reencoder:
    """Converts the CDR bytes of ``msg_type`` recorded with ``schema_text`` to the bytes of the
    ``target`` codec's definitions (default: the installed .msg files).

    Attributes
    ----------
    needed : bool               the definitions differ (else `__call__` returns its input)
    added, removed : list[str]  field paths the recorded messages lack / have beyond the target
    """

    def __init__(self, msg_type: str, schema_text: str, target: Codec = installed) -> None:
        self.msg_type = msg_type
        self.source = Codec(MsgDefinitions.from_schema(msg_type, schema_text))
        self.target = target
        self.added: list[str] = []
        self.removed: list[str] = []
        self._compare(msg_type, '')
        self.needed = bool(self.added or self.removed) or not self._identical(msg_type, set())

    def _defs(self, codec: Codec, msg_type: str) -> MsgDefinition:
        return codec.definitions.get(msg_type)

    def _compare(self, msg_type: str, prefix: str) -> None:
        old = {f.name: f for f in self._defs(self.source, msg_type).fields}
        new = {f.name: f for f in self._defs(self.target, msg_type).fields}
        self.added += [prefix + n for n in new if n not in old]
        self.removed += [prefix + n for n in old if n not in new]
        for name in old.keys() & new.keys():
            a, b = old[name], new[name]
            if not _same_shape(a, b):
                raise MaisacInputError(
                    'bag',
                    f'messages whose fields the installed {self.msg_type} can hold',
                    f'{prefix}{name} is {a.type}{a.array or ""} in the bag, {b.type}{b.array or ""} installed',
                )
            if a.is_message:
                self._compare(a.type, f'{prefix}{name}.')

    def _identical(self, msg_type: str, seen: set[str]) -> bool:
        """Field order and defaults equal too (the bytes are the same)."""
        if msg_type in seen:
            return True
        seen.add(msg_type)
        old, new = self._defs(self.source, msg_type).fields, self._defs(self.target, msg_type).fields
        if old != new:
            return False
        return all(self._identical(f.type, seen) for f in old if f.is_message)

    def describe(self) -> str:
        """e.g. ``maisac_msgs/msg/Pulse: fields added run_id, state.run_id``."""
        parts = []
        if self.added:
            parts.append('fields added ' + ', '.join(self.added))
        if self.removed:
            parts.append('fields dropped ' + ', '.join(self.removed))
        return f'{self.msg_type}: ' + ('; '.join(parts) or 'same fields, another layout')

    def __call__(self, data: bytes) -> bytes:
        """The recorded bytes as the target's definitions encode them."""
        if not self.needed:
            return data
        value = self.source.decode_message(data, self.msg_type)
        return self.target.encode_message(self.msg_type, self._conform(value, self.msg_type))

    def _conform(self, value: Mapping[str, Any], msg_type: str) -> dict[str, Any]:
        """``value`` with only the target's fields (nested messages too); missing ones are left
        out (encode_message writes their defaults)."""
        out: dict[str, Any] = {}
        for f in self._defs(self.target, msg_type).fields:
            if f.name not in value:
                continue
            v = value[f.name]
            if f.is_message:
                v = [self._conform(e, f.type) for e in v] if f.array is not None else self._conform(v, f.type)
            out[f.name] = v
        return out

"""Bags recorded with other .msg definitions than the installed ones: their messages re-encoded.

A bag stores each channel's ``ros2msg`` schema (the .msg text of its type and dependencies).
When it differs from the installed definition - a bag recorded before a field was added, such
as the ``run_id`` of issue 11 - the recorded CDR bytes cannot go to today's nodes as they are:
their decoders would read the fields at the wrong offsets. `Reencoder` decodes such a message
with mcap-ros2-support over the bag's own schema and encodes it with the installed types
(:mod:`maisac_ros.wire.dynamic`): a field the bag lacks takes its default (``run_id`` '': the
message is of no run, and an unbound node joins it), a field the installed type lacks is
dropped. A field of both whose type changed cannot be carried over and is refused up front.

The player (`maisac_ros.nodes.player`) uses it; `maisac view` and `maisac league` decode with the
bag's own schemas and need no conversion.
"""

from __future__ import annotations

from maisac_ros.errors import MaisacInputError
from maisac_ros.wire.definitions import MsgDefinition, MsgField
from maisac_ros.wire.dynamic import MessageTypes, installed_types

__all__ = ['Reencoder']


def _same_shape(a: MsgField, b: MsgField) -> bool:
    """The two fields hold the same kind of value (type, array kind and size, string bound)."""
    return (a.type, a.array, a.length, a.string_bound) == (b.type, b.array, b.length, b.string_bound)


class Reencoder:
    """Converts the CDR bytes of ``msg_type`` recorded with ``schema_text`` to the bytes of the
    ``target`` types (default: the installed .msg files).

    Attributes
    ----------
    needed : bool               the definitions differ (else `__call__` returns its input)
    added, removed : list[str]  field paths the recorded messages lack / have beyond the target
    source : MessageTypes       the bag's types (``source.definitions``: as parsed)
    """

    def __init__(self, msg_type: str, schema_text: str, target: MessageTypes = installed_types) -> None:
        self.msg_type = msg_type
        self.source = MessageTypes.from_schema(msg_type, schema_text)
        self.target = target
        self.added: list[str] = []
        self.removed: list[str] = []
        self._compare(msg_type, '')
        self.needed = bool(self.added or self.removed) or not self._identical(msg_type, set())

    def _defs(self, types: MessageTypes, msg_type: str) -> MsgDefinition:
        return types.definitions.get(msg_type)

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
        """The recorded bytes as the target's definitions encode them: the fields both have carry
        their values (nested messages too), the target's others their .msg defaults."""
        if not self.needed:
            return data
        return self.target.encode(self.source.decode(data, self.msg_type), self.msg_type)

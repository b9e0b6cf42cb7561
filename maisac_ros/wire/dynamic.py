"""Any message of any .msg definitions as an object with its fields as attributes, through
mcap-ros2-support's dynamic (de)serialisers.

The nodes' hot messages go through the fast path (:mod:`maisac_ros.wire.messages`); everything
else that reads or writes a whole message of some definitions - a bag's messages with the bag's
own schemas (`maisac view`, `maisac league`, the player's pacing), the live rerun view, an old
bag re-encoded for today's nodes (:mod:`maisac_ros.wire.reencode`) - uses `MessageTypes`:
mcap-ros2-support's decoders and encoders for one set of definitions, the installed .msg files
(`installed_types`) or the ``ros2msg`` schema a bag stores beside a channel (`schema_types`).
So a message reads the same way wherever it comes from: nested messages as objects, arrays as
lists (``uint8[]`` as bytes), strings as str.

Why this library (benchmarks/bench_codec.py compares it with rclpy and rosbags): its bytes are
rclpy's (and the fast path's), its decoder reads rclpy's buffers, which may end in a few bytes
past the message (rosbags refuses those), and its encoder writes a field that a message lacks
as the field's .msg default - what re-encoding an old bag needs.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property, lru_cache
from typing import Any

from maisac_ros.errors import MaisacInputError
from maisac_ros.wire.definitions import MsgDefinitions, ros2msg_schema_text, split_type

__all__ = ['MessageTypes', 'installed_types', 'schema_types']


def _type_name(msg_type: str) -> str:
    pkg, name = split_type(msg_type)
    return f'{pkg}/msg/{name}'


class MessageTypes:
    """Decoders and encoders of one set of .msg definitions.

    ``MessageTypes()``: the installed .msg files (the search paths of
    `maisac_ros.wire.definitions.MsgDefinitions`), each type read on its first use;
    `from_schema`: the types a bag's ``ros2msg`` schema holds (its root type and every dependency).
    """

    def __init__(self, schema: tuple[str, str] | None = None) -> None:
        self._schema = schema
        self._decoders: dict[str, Callable[[bytes], Any]] = {}
        self._encoders: dict[str, Callable[[Any], bytes]] = {}

    @classmethod
    def from_schema(cls, msg_type: str, schema_text: str) -> MessageTypes:
        """The types of a ``ros2msg`` schema (the .msg text of ``msg_type``, then each dependency
        after a line of '=' as ``MSG: pkg/Type`` and its text)."""
        return cls((_type_name(msg_type), schema_text))

    @cached_property
    def definitions(self) -> MsgDefinitions:
        """The same definitions, parsed (`MsgDefinitions`): the fields each type has."""
        if self._schema is None:
            return MsgDefinitions()
        return MsgDefinitions.from_schema(*self._schema)

    def _text(self, name: str) -> tuple[str, str]:
        """(root type, schema text) that defines ``name``."""
        if self._schema is None:
            return name, ros2msg_schema_text(name)
        return self._schema

    def _find(self, table: dict, make: Callable[[str, str], dict], msg_type: str) -> Callable:
        name = _type_name(msg_type)
        found = table.get(name)
        if found is None:
            root, text = self._text(name)
            try:
                made = make(root, text)
            except Exception as exc:  # mcap-ros2's parser: any error on a schema it cannot read
                raise MaisacInputError(f'schema of {root}', 'a ros2msg schema', str(exc).splitlines()[0]) from None
            if name not in made:
                raise MaisacInputError('msg_type', f'a type of the schema of {root}', msg_type)
            found = table[name] = made[name]
        return found

    def decode(self, data: bytes | memoryview, msg_type: str) -> Any:
        """CDR bytes of ``msg_type`` -> the message object (trailing bytes ignored)."""
        from mcap_ros2._dynamic import generate_dynamic

        return self._find(self._decoders, generate_dynamic, msg_type)(data)

    def encode(self, message: Any, msg_type: str) -> bytes:
        """A message of ``msg_type`` (an object with its fields as attributes, or a mapping) -> CDR
        bytes; a field it lacks is written as its .msg default, one the type lacks is left out."""
        from mcap_ros2._dynamic import serialize_dynamic

        return self._find(self._encoders, serialize_dynamic, msg_type)(message)


#: The installed .msg files' types (each read on first use).
installed_types = MessageTypes()


@lru_cache(maxsize=64)
def schema_types(msg_type: str, schema_text: str) -> MessageTypes:
    """The types of a bag channel's ``ros2msg`` schema (one `MessageTypes` per distinct schema);
    an empty schema: the installed types."""
    return MessageTypes.from_schema(msg_type, schema_text) if schema_text.strip() else installed_types

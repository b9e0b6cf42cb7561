"""ROS 2 ``.msg`` files: where they are, what fields they declare, and their ``ros2msg`` schema text.

A ``.msg`` file is read from ``<prefix>/share/<pkg>/msg/<Type>.msg`` for a prefix of the search
paths (default: this Python's ``sys.prefix``, then ``AMENT_PREFIX_PATH``) and, for the
project's own ``maisac_msgs``, from ``msg_defs/msg/`` of the source checkout when it is not
installed. The bag writer stores the text (`ros2msg_schema_text`); the layout compiler
(:mod:`maisac_ros.wire.layout`) builds its byte layouts from the parsed fields; a bag's schema
text reads back as definitions (`MsgDefinitions.from_schema`).

Parsed here: one field per line, ``type name [default]``; the type is a primitive
(`PRIMITIVE_TYPES`), ``string`` / ``wstring`` (optionally bounded, ``string<=N``), or another
message (``pkg/Type``, a bare ``Type`` of the same package, ``Header`` = ``std_msgs/Header``),
optionally an array: ``T[]`` (sequence), ``T[<=N]`` (bounded sequence), ``T[N]`` (fixed size).
Constants (``TYPE NAME=value``) are kept apart: they are not serialised.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from maisac_ros.errors import MaisacInputError
from maisac_ros.resources import checkout_root

#: Fixed-size primitive types of ROS 2 .msg files (``byte`` and ``char`` are one octet each).
PRIMITIVE_TYPES = frozenset(
    {
        'bool',
        'byte',
        'char',
        'float32',
        'float64',
        'int8',
        'uint8',
        'int16',
        'uint16',
        'int32',
        'uint32',
        'int64',
        'uint64',
    }
)

#: Field types that need no .msg file (plus ROS 1's time/duration, which appear in old schemas).
BUILTIN_TYPES = PRIMITIVE_TYPES | {'string', 'wstring', 'time', 'duration'}

#: Package whose .msg files are also found in ``msg_defs/msg/`` of the source checkout.
PROJECT_MSG_PACKAGE = 'maisac_msgs'

_TYPE_RE = re.compile(
    r'^(?P<base>[A-Za-z][\w/]*)(?:<=(?P<string_bound>\d+))?'
    r'(?:\[(?P<array>(?:<=)?\d*)\])?$'
)


def default_search_paths() -> list[str]:
    """Prefixes searched for ``share/<pkg>/msg/<Type>.msg``: sys.prefix, AMENT_PREFIX_PATH."""
    ament = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    paths = [sys.prefix] + [p for p in ament if p]
    return list(dict.fromkeys(paths))


def split_type(msg_type: str) -> tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type')."""
    parts = msg_type.split('/')
    if len(parts) == 3 and parts[1] == 'msg' and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise MaisacInputError('msg_type', "'pkg/msg/Type' or 'pkg/Type'", msg_type)


def find_msg_file(pkg: str, name: str, search_paths: Sequence[str | Path]) -> Path:
    """``<prefix>/share/<pkg>/msg/<name>.msg`` of the first prefix that has it; for
    `PROJECT_MSG_PACKAGE` then ``msg_defs/msg/<name>.msg`` of the checkout. MaisacInputError
    naming where it looked if none has it."""
    candidates = [Path(prefix) / 'share' / pkg / 'msg' / f'{name}.msg' for prefix in search_paths]
    root = checkout_root()
    if pkg == PROJECT_MSG_PACKAGE and root is not None:
        candidates.append(root / 'msg_defs' / 'msg' / f'{name}.msg')
    for path in candidates:
        if path.is_file():
            return path
    raise MaisacInputError(
        'msg_type',
        f'a type whose .msg is under <prefix>/share/<pkg>/msg/ for a prefix in {[str(p) for p in search_paths]}'
        + (' or in msg_defs/msg/ of the checkout' if pkg == PROJECT_MSG_PACKAGE and root is not None else ''),
        f'{pkg}/msg/{name}',
    )


@dataclass(frozen=True)
class MsgField:
    """One field of a .msg file.

    ``type`` is a primitive (`PRIMITIVE_TYPES`), ``'string'``, ``'wstring'`` or a message as
    ``'pkg/msg/Type'``; ``array`` is None (a single value), ``'fixed'`` (``length`` elements,
    no count on the wire) or ``'sequence'`` (a count, then the elements; ``length`` is the
    bound or None); ``string_bound`` the ``<=N`` of a bounded string; ``default`` the default
    value as written in the file (None if none).
    """

    name: str
    type: str
    array: str | None = None
    length: int | None = None
    string_bound: int | None = None
    default: str | None = None

    @property
    def is_message(self) -> bool:
        """True if the (element) type is another message."""
        return self.type not in BUILTIN_TYPES


@dataclass(frozen=True)
class MsgConstant:
    """A constant of a .msg file (``TYPE NAME=value``; not serialised)."""

    name: str
    type: str
    value: str


@dataclass(frozen=True)
class MsgDefinition:
    """The parsed .msg file of ``msg_type`` ('pkg/msg/Type'): its fields in order and constants."""

    msg_type: str
    fields: tuple[MsgField, ...]
    constants: tuple[MsgConstant, ...] = ()

    def field(self, name: str) -> MsgField:
        """The field called ``name``; KeyError naming the type if there is none."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f'{self.msg_type} has no field {name!r}')


def _resolve(base: str, pkg: str) -> str:
    """A field's type token (no array suffix) -> primitive name or 'pkg/msg/Type'."""
    if base in BUILTIN_TYPES:
        return base
    if '/' in base:
        dep_pkg, dep_name = split_type(base)
    elif base == 'Header':
        dep_pkg, dep_name = 'std_msgs', 'Header'
    else:
        dep_pkg, dep_name = pkg, base
    return f'{dep_pkg}/msg/{dep_name}'


def parse_msg(text: str, msg_type: str) -> MsgDefinition:
    """Parse the text of the .msg file of ``msg_type`` ('pkg/msg/Type' or 'pkg/Type').

    Lines are read as rosidl_adapter reads them (tests/ros/test_codec_from_msg.py compares the
    two on every installed .msg): a ``#`` starts a comment, a line with ``=`` after its type is
    a constant. Raises ValueError naming a line that is neither a field nor a constant.
    """
    pkg, name = split_type(msg_type)
    fields: list[MsgField] = []
    constants: list[MsgConstant] = []
    for raw in text.replace('\t', ' ').splitlines():
        line = raw.split('#', 1)[0].strip()  # as rosidl: a '#' anywhere starts a comment
        if not line:
            continue
        token, _, rest = line.partition(' ')
        rest = rest.strip()
        m = _TYPE_RE.match(token)
        if m is None or not rest:
            raise ValueError(f'cannot parse {pkg}/msg/{name} line {raw!r}')
        if '=' in rest:  # as rosidl: a constant
            constant, _, value = rest.partition('=')
            constants.append(MsgConstant(constant.strip(), m.group('base'), value.strip()))
            continue
        field_name, _, default = rest.partition(' ')
        array_spec, array, length = m.group('array'), None, None
        if array_spec is not None:
            array = 'fixed' if array_spec and not array_spec.startswith('<=') else 'sequence'
            digits = array_spec.removeprefix('<=')
            length = int(digits) if digits else None
        bound = m.group('string_bound')
        fields.append(
            MsgField(
                name=field_name,
                type=_resolve(m.group('base'), pkg),
                array=array,
                length=length,
                string_bound=None if bound is None else int(bound),
                default=default.strip() or None,
            )
        )
    return MsgDefinition(f'{pkg}/msg/{name}', tuple(fields), tuple(constants))


def msg_dependencies(text: str, pkg: str) -> list[str]:
    """Message field types of a .msg text as 'pkg/Type', in order of first use."""
    deps: list[str] = []
    for field in parse_msg(text, f'{pkg}/Unnamed').fields:
        if field.is_message:
            dep_pkg, dep_name = split_type(field.type)
            if f'{dep_pkg}/{dep_name}' not in deps:
                deps.append(f'{dep_pkg}/{dep_name}')
    return deps


class MsgDefinitions:
    """Parsed .msg definitions, read from the search paths on first use of each type.

    Parameters
    ----------
    search_paths : prefixes searched for ``share/<pkg>/msg/<Type>.msg``, first match wins
                   (default `default_search_paths()` at the first look-up); `find_msg_file`
                   adds the checkout's msg_defs/ for maisac_msgs.
    """

    def __init__(self, search_paths: Sequence[str | Path] | None = None) -> None:
        self._search_paths = None if search_paths is None else list(search_paths)
        self._parsed: dict[str, MsgDefinition] = {}

    @classmethod
    def from_schema(
        cls, msg_type: str, schema_text: str, search_paths: Sequence[str | Path] | None = None
    ) -> MsgDefinitions:
        """The definitions a ``ros2msg`` schema holds (a bag's: the .msg text of ``msg_type``, then
        each dependency after a line of '=' as ``MSG: pkg/Type`` and its text, as
        `ros2msg_schema_text` writes it); a type it does not hold is read from ``search_paths``."""
        out = cls(search_paths)
        pkg, name = split_type(msg_type)
        current = f'{pkg}/msg/{name}'  # the root's text comes first, without a MSG: line
        lines: list[str] = []
        sections: list[tuple[str, list[str]]] = []
        for line in schema_text.splitlines():
            if line.startswith('=' * 10) and set(line.strip()) == {'='}:
                sections.append((current, lines))
                current, lines = '', []
            elif not current and line.startswith('MSG: '):
                pkg, name = split_type(line[5:].strip())
                current = f'{pkg}/msg/{name}'
            else:
                lines.append(line)
        sections.append((current, lines))
        for key, text in sections:
            if key:
                out._parsed[key] = parse_msg('\n'.join(text), key)
        return out

    @property
    def search_paths(self) -> list[str | Path]:
        if self._search_paths is None:
            self._search_paths = list(default_search_paths())
        return self._search_paths

    def get(self, msg_type: str) -> MsgDefinition:
        """The definition of ``msg_type`` ('pkg/msg/Type' or 'pkg/Type'); MaisacInputError if
        its .msg is not found."""
        pkg, name = split_type(msg_type)
        key = f'{pkg}/msg/{name}'
        found = self._parsed.get(key)
        if found is None:
            text = find_msg_file(pkg, name, self.search_paths).read_text(encoding='utf-8')
            found = self._parsed[key] = parse_msg(text, key)
        return found

    def has_field(self, msg_type: str, path: str) -> bool:
        """True if ``msg_type`` has the (dotted, nested) field ``path``, e.g. ``state.run_id``."""
        *parents, leaf = path.split('.')
        for name in parents:
            try:
                msg_type = self.get(msg_type).field(name).type
            except KeyError:
                return False
        return any(f.name == leaf for f in self.get(msg_type).fields)

    def __repr__(self) -> str:
        return f'MsgDefinitions({self._search_paths!r})'


#: The line between a ``ros2msg`` schema's sections (rosbag2's).
SEPARATOR = '=' * 80


def ros2msg_schema_text(msg_type: str, search_paths: Sequence[str | Path] | None = None) -> str:
    """The ``ros2msg`` schema of `msg_type`: its .msg text, then each dependency (recursive,
    once each, depth-first in order of use) as a line of 80 '=', ``MSG: pkg/Type`` and its text.

    Raises MaisacInputError if a .msg file is not found under the search paths (default
    `default_search_paths()`).
    """
    paths = default_search_paths() if search_paths is None else list(search_paths)
    pkg, name = split_type(msg_type)
    texts: dict[str, str] = {}
    order: list[str] = []

    def visit(p: str, n: str, root: bool) -> None:
        key = f'{p}/{n}'
        if key in texts:
            return
        text = find_msg_file(p, n, paths).read_text(encoding='utf-8')
        texts[key] = text
        if not root:
            order.append(key)
        for dep in msg_dependencies(text, p):
            dep_pkg, dep_name = dep.split('/')
            visit(dep_pkg, dep_name, root=False)

    visit(pkg, name, root=True)
    parts = [texts[f'{pkg}/{name}'].rstrip('\n') + '\n']
    for key in order:
        parts.append(f'{SEPARATOR}\nMSG: {key}\n{texts[key].rstrip(chr(10))}\n')
    return ''.join(parts)

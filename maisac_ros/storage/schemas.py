"""`ros2msg` schema text of a message type (the `.msg` file and its dependencies), as rosbag2 writes it."""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from maisac_ros.errors import MaisacInputError

SEPARATOR = '=' * 80


#: Primitive field types of ROS 2 .msg files (plus ROS 1's time/duration, which need no .msg).
BUILTIN_TYPES = frozenset(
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
        'string',
        'wstring',
        'time',
        'duration',
    }
)


_TYPE_RE = re.compile(r'^(?P<base>[A-Za-z][\w/]*)(?:<=\d+)?(?:\[(?:<=)?\d*\])?$')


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


def _msg_file(pkg: str, name: str, search_paths: Sequence[str | Path]) -> Path:
    for prefix in search_paths:
        path = Path(prefix) / 'share' / pkg / 'msg' / f'{name}.msg'
        if path.is_file():
            return path
    raise MaisacInputError(
        'msg_type',
        f'a type whose .msg is under <prefix>/share/<pkg>/msg/ for a prefix in {[str(p) for p in search_paths]}',
        f'{pkg}/msg/{name}',
    )


def msg_dependencies(text: str, pkg: str) -> list[str]:
    """Non-builtin field types of a .msg text as 'pkg/Type', in order of first use."""
    deps: list[str] = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()  # the type token comes first and has no '#'
        if not line:
            continue
        token = line.split()[0]
        m = _TYPE_RE.match(token)
        if m is None:
            raise ValueError(f'cannot parse field type {token!r} in {pkg} .msg line {line!r}')
        base = m.group('base')
        if base in BUILTIN_TYPES:
            continue
        if '/' in base:
            dep_pkg, dep_name = split_type(base)
        elif base == 'Header':
            dep_pkg, dep_name = 'std_msgs', 'Header'
        else:
            dep_pkg, dep_name = pkg, base
        full = f'{dep_pkg}/{dep_name}'
        if full not in deps:
            deps.append(full)
    return deps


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
        text = _msg_file(p, n, paths).read_text(encoding='utf-8')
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

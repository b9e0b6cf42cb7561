"""`ros2msg` schema text of a message type (the `.msg` file and its dependencies), as rosbag2 writes it.

The .msg files are found and parsed by :mod:`maisac_ros.storage.msg_definitions`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from maisac_ros.storage.msg_definitions import default_search_paths, find_msg_file, msg_dependencies, split_type

__all__ = ['SEPARATOR', 'default_search_paths', 'ros2msg_schema_text', 'split_type']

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

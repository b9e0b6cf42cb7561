"""Paths mean what the user typed, from where they typed it.

Every path a user gives is made absolute against the working directory of the command that
received it (`absolute_path`), once, before anything starts: processes started later (the
nodes of a launch run in the project root) get the absolute path. Messages show a path as the
user would type it (`shown`: relative when under the working directory, else absolute).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ['absolute_path', 'shown']


def absolute_path(text: str | os.PathLike) -> Path:
    """``text`` against the current working directory (``~`` expanded, symlinks kept)."""
    return Path(os.path.abspath(os.path.expanduser(os.fspath(text))))


def shown(path: str | os.PathLike) -> str:
    """A path as the user would type it here: relative when under the working directory."""
    path = absolute_path(path)
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)

"""Atomic output files: a partial or failed write never replaces a good file.

Every output is written to a temporary file beside its final path (same folder, so the rename
cannot cross file systems; same suffix, so matplotlib and rerun still see the format) and renamed
over the final path only once it is complete. On an error the temporary file is removed and the
previous file, if any, is untouched.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ['atomic_output', 'temporary_sibling', 'write_json_atomic', 'write_text_atomic']


def temporary_sibling(path: str | Path) -> Path:
    """``dir/.name.<pid>.part.suffix`` beside ``path``: hidden, per process, same suffix."""
    path = Path(path)
    return path.with_name(f'.{path.stem}.{os.getpid()}.part{path.suffix}')


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write; it replaces ``path`` when the block ends without error.

    The parent folders are created. The temporary file is removed if the block raises (or if it
    never wrote it, nothing is renamed and the error is re-raised).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text_atomic(path: str | Path, text: str) -> Path:
    """`Path.write_text`, atomically (see `atomic_output`)."""
    with atomic_output(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json_atomic(path: str | Path, data: Any, indent: int | None = 1) -> Path:
    """``json.dumps(data)`` to ``path``, atomically."""
    return write_text_atomic(path, json.dumps(data, indent=indent))

"""How long a full design took on this machine: the launchers' estimate of the first design.

The optimizer node records the wall time of each full AO it runs as the graph's first design
(`record_design_time`); `maisac launch` / `maisac demo` print the last one measured for the same
design (`last_design_time`) instead of a constant: a full AO takes ~15 s on a quiet 2-core host and
minutes on a slow or busy one. The file is one small JSON per user and machine,
``$XDG_CACHE_HOME/maisac_ros/design_times.json`` (default ``~/.cache``), keyed by what makes the
work (scheme, rho, method, the config hash) and the host's CPU model; it is replaced atomically,
and a damaged or unreadable one counts as empty (it is only an estimate).
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import time
from pathlib import Path

from maisac_ros.config import Config
from maisac_ros.storage.atomic import write_json_atomic

__all__ = ['design_time_key', 'design_times_path', 'last_design_time', 'record_design_time']

#: Entries kept in the file (the most recent ones).
_KEEP = 200


def design_times_path() -> Path:
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'maisac_ros' / 'design_times.json'


def _cpu_model() -> str:
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def design_time_key(scheme: str, rho: float, config: Config) -> str:
    """The key of one kind of full design (scheme, rho, the config's method and hash) on this host."""
    method, sha = config.optimizer.method, config.sha256[:16]
    return f'{scheme}|rho={float(rho):g}|{method}|{sha}|{_cpu_model()}|{os.cpu_count()} CPUs'


def _read(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def last_design_time(key: str) -> float | None:
    """Seconds the last full design of ``key`` took on this machine, or None if none was measured."""
    entry = _read(design_times_path()).get(key)
    try:
        return float(entry['seconds']) if entry else None
    except (KeyError, TypeError, ValueError):
        return None


def record_design_time(key: str, seconds: float) -> None:
    """Remember that a full design of ``key`` took ``seconds`` (best effort: an unwritable cache is
    no error, the estimate is then missing next time)."""
    path = design_times_path()
    data = _read(path)
    data[key] = {'seconds': round(float(seconds), 3), 'when': time.strftime('%Y-%m-%dT%H:%M:%S')}
    if len(data) > _KEEP:
        for old in sorted(data, key=lambda k: str(data[k].get('when', '')))[: len(data) - _KEEP]:
            del data[old]
    with contextlib.suppress(OSError):
        write_json_atomic(path, data)

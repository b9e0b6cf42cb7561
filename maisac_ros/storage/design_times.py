"""How long a full design took on this machine: the launchers' estimate of the first design.

The optimizer node records each full AO it runs as the graph's first design
(`record_design_time`): its wall time and the CPU time the design used. `maisac launch` /
`maisac demo` print the last one measured for the same design (`last_design_time`) instead of a
constant: a full AO takes ~15 s on a quiet 2-core host and minutes on a slow or busy one. The CPU
time is what makes the estimate honest across loads: a design measured while the host was busy
(or in a small cgroup) took long in wall time but the same CPU time, and the text says which.
The file is one small JSON per user and machine,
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
from dataclasses import dataclass
from pathlib import Path

from maisac_ros.config import Config
from maisac_ros.storage.atomic import write_json_atomic

__all__ = [
    'DesignTime',
    'design_time_key',
    'design_time_text',
    'design_times_path',
    'last_design_time',
    'record_design_time',
]

#: Entries kept in the file (the most recent ones).
_KEEP = 200

#: Below this share of one CPU (CPU time / wall time) a measured design is said to have run on a
#: busy host: the AO is one thread of numpy work, so on a free core it gets ~1 CPU (BLAS threads can
#: push it above 1).
BUSY_SHARE = 0.7


@dataclass(frozen=True)
class DesignTime:
    """One measured full design.

    Attributes
    ----------
    seconds : float
        Wall time, s.
    cpu_seconds : float or None
        CPU time of the process over the same span, s (None in files written before it was kept).
    """

    seconds: float
    cpu_seconds: float | None = None

    @property
    def cpu_share(self) -> float | None:
        """CPU time per wall second (1 = one free core), or None if unknown."""
        if self.cpu_seconds is None or self.seconds <= 0:
            return None
        return self.cpu_seconds / self.seconds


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


def last_design_time(key: str) -> DesignTime | None:
    """The last full design of ``key`` measured on this machine, or None if none was (or the entry
    is damaged)."""
    entry = _read(design_times_path()).get(key)
    try:
        if not entry:
            return None
        cpu = entry.get('cpu_seconds')
        return DesignTime(float(entry['seconds']), None if cpu is None else float(cpu))
    except (AttributeError, KeyError, TypeError, ValueError):
        return None


def design_time_text(measured: DesignTime | None) -> str:
    """How the launchers say what the last design took, e.g. ``the last one on this machine took
    15 s`` or, measured on a busy host, ``... took 467 s (15 s of CPU: the host was busy then)``."""
    if measured is None:
        return 'no earlier one measured on this machine'
    text = f'the last one on this machine took {measured.seconds:.0f} s'
    share = measured.cpu_share
    if share is not None and share < BUSY_SHARE:
        text += f' ({measured.cpu_seconds:.0f} s of CPU: the host was busy then)'
    return text


def record_design_time(key: str, seconds: float, cpu_seconds: float | None = None) -> None:
    """Remember that a full design of ``key`` took ``seconds`` of wall time and ``cpu_seconds`` of
    the process's CPU time (best effort: an unwritable cache is no error, the estimate is then
    missing next time)."""
    path = design_times_path()
    data = _read(path)
    data[key] = {'seconds': round(float(seconds), 3), 'when': time.strftime('%Y-%m-%dT%H:%M:%S')}
    if cpu_seconds is not None:
        data[key]['cpu_seconds'] = round(float(cpu_seconds), 3)
    if len(data) > _KEEP:
        for old in sorted(data, key=lambda k: str(data[k].get('when', '')))[: len(data) - _KEEP]:
            del data[old]
    with contextlib.suppress(OSError):
        write_json_atomic(path, data)

"""Watching a running graph from the launcher: the progress line and the stall watch.

The monitor node writes a small progress JSON (``progress_file``, every 0.5 s; see
`maisac_ros.nodes.monitor`): what each node last did and when (CLOCK_MONOTONIC, the same clock
in every process of the machine). `RunWatch.tick`, called by the launcher every 0.1 s, reads
it and the node processes' state in ``/proc``, and

* shows progress: on a terminal one refreshing line (CPIs done, rate, pulses lost, the latest
  decisions, messages of other runs dropped), else a log line every ``progress_every`` CPIs;
* says so once when another maisac run announces itself on the same ROS domain;
* notices a stall within ``stall_timeout_s`` (`stall_reason`): a node process stopped
  (SIGSTOP/SIGTSTP: state T) that long, or no progress at all that long once CPIs flow, with
  the node the run waits for and what it last did (and each busy node's CPU use). Busy is not
  stalled: a node whose heartbeats (/maisac/activity, `maisac_ros.ros.activity`, collected by the
  monitor) show its computing thread's CPU time advancing within the timeout - the optimizer in a
  full AO or a replan, a slow detector - is computing, and the progress line says what it does.

No rclpy: only files and /proc.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from maisac_ros.graph.description import DESIGNER, PACER, REPORTER, feeds_consumers

__all__ = [
    'ProcessSample',
    'RunWatch',
    'StatusLine',
    'WatchSettings',
    'progress_text',
    'read_process',
    'stall_reason',
]

_CLK_TCK = os.sysconf('SC_CLK_TCK') if hasattr(os, 'sysconf') else 100
#: A node whose heartbeat showed its CPU time advancing this recently is computing (at least: a beat
#: every 0.5 s reaches the progress file, rewritten every 0.5 s, within a second on a quiet host;
#: several on a busy one), whatever the stall timeout.
BUSY_WINDOW_S = 4.0
#: The progress line shows a node's long computation while its beats advanced this recently.
_SHOWN_BUSY_S = 2.0
#: Process states of a stopped process (job control stop / tracing stop).
_STOPPED = ('T', 't')


@dataclass(frozen=True)
class ProcessSample:
    """A node process at one instant: its state letter (R, S, T, Z, ...) and CPU time [s]."""

    state: str
    cpu_s: float


def read_process(pid: int) -> ProcessSample | None:
    """``/proc/<pid>/stat``: state and user + system CPU time; None if the process is gone."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return None
    fields = text.rsplit(')', 1)[1].split()
    return ProcessSample(fields[0], (int(fields[11]) + int(fields[12])) / _CLK_TCK)


@dataclass
class WatchSettings:
    """stall_timeout_s: stop the run after this long without progress or with a stopped node
    (0 = never); a node that is computing (its heartbeats advance) is not stalled however long it
    takes; progress_every: without a terminal, a log line every this many CPIs; quiet_s: the
    longest a CPI may legitimately take (a paced free run's CPI period), added to the timeout."""

    stall_timeout_s: float = 5.0
    progress_every: int = 10
    quiet_s: float = 0.0


def _ago(now: float, t: float | None) -> str:
    return 'never' if t is None else f'{now - t:.1f} s ago'


def _last_action(progress: Mapping[str, Any], node: str, now: float) -> str:
    """What ``node`` was last seen doing, from the progress file."""
    rep = (progress.get('reported') or {}).get(node)
    if rep is not None and rep.get('cpi', -1) >= 0:
        return f'last reported CPI {rep["cpi"]} ({_ago(now, rep["t"])})'
    if node == PACER and progress.get('started'):
        s = progress['started']
        return f'last started CPI {s["cpi"]} ({_ago(now, s["t"])})'
    if node == DESIGNER and progress.get('design'):
        d = progress['design']
        return f'last sent the design for CPI {d["valid_from"]} ({_ago(now, d["t"])})'
    if node == REPORTER:
        return f'last wrote its progress {_ago(now, progress.get("written"))}'
    ready = (progress.get('ready') or {}).get(node)
    if ready is not None:
        return f'announced ready {_ago(now, ready)}, nothing since'
    return 'no report of it yet'


def _waiting_for(progress: Mapping[str, Any], now: float) -> tuple[str, str]:
    """(node, why) the run waits for when nothing moves (the most upstream node behind)."""
    consumers = list(progress.get('consumers') or [])
    reported = progress.get('reported') or {}
    last = {c: (reported.get(c) or {}).get('cpi', -1) for c in consumers}
    done = min(last.values(), default=-1) + 1  # every consumer reported CPIs < done
    if progress.get('timing') == 'lockstep':
        started = progress.get('started') or {}
        if started.get('cpi', -1) < done:
            design = progress.get('design') or {}
            if design.get('valid_from', -1) < done:
                return DESIGNER, f'no design for CPI {done} (lockstep waits for it)'
            return PACER, f'CPI {done} not started though its design is in'
        behind = sorted((c for c in consumers if last[c] < done), key=_upstream_first)
        if behind:
            return behind[0], f'CPI {done} not finished'
    low = min(last.values(), default=-1)
    behind = sorted((c for c in consumers if last[c] == low), key=_upstream_first)
    if behind and low < max(last.values(), default=-1):
        return behind[0], f'behind the others at CPI {low}'
    return PACER, f'no new CPI after CPI {done - 1}'


def computing(progress: Mapping[str, Any], node: str, now: float, within_s: float) -> dict | None:
    """The heartbeat of ``node``'s long computation if its CPU time advanced within ``within_s``
    (it is busy, not stalled), else None."""
    beat = (progress.get('activity') or {}).get(node)
    if beat is None or beat.get('done') or now - float(beat.get('advanced', -math.inf)) > within_s:
        return None
    return beat


def _busy_text(beat: Mapping[str, Any]) -> str:
    detail = f', {beat["detail"]}' if beat.get('detail') else ''
    return f'{beat["what"]}{detail} ({beat["elapsed_s"]:.0f} s, CPU {beat["cpu_s"]:.0f} s)'


def _upstream_first(node: str) -> tuple[int, str]:
    """Order for naming the node a stall waits for: one that feeds the other consumers (the
    channel) first - they wait for it."""
    return (0 if feeds_consumers(node) else 1, node)


def stall_reason(
    progress: Mapping[str, Any] | None,
    now: float,
    stopped_for: Mapping[str, float],
    cpu_busy: Mapping[str, float],
    quiet_for: float,
    settings: WatchSettings,
    local: Collection[str] | None = None,
) -> str | None:
    """Why the run counts as stalled, or None.

    progress : the monitor's progress JSON (None: none yet)
    stopped_for : node -> seconds its process has been stopped (state T)
    cpu_busy : node -> share of one CPU its process used over the last few seconds
    quiet_for : seconds since the progress last changed (anything: a status, a CPI, a design)
    local : the nodes this launcher runs (None: the whole graph); the others run on other hosts,
        where neither their process state nor their CPU use can be seen
    """
    timeout = settings.stall_timeout_s
    if timeout <= 0:
        return None
    longest_stopped = max(stopped_for.items(), key=lambda kv: kv[1], default=None)

    def stopped_node() -> str:
        assert longest_stopped is not None
        node, seconds = longest_stopped
        what = _last_action(progress or {}, node, now)
        return f"node '{node}' has been stopped (SIGSTOP or SIGTSTP: process state T) for {seconds:.1f} s; it {what}"

    if longest_stopped is not None and longest_stopped[1] >= timeout:
        return stopped_node()
    if progress is None or progress.get('finished'):
        return None
    flowing = progress.get('cpis_done', 0) > 0 or bool(progress.get('started')) or bool(progress.get('reported'))
    if not flowing or quiet_for < timeout + settings.quiet_s:
        return None
    if longest_stopped is not None:
        # quiet for the timeout (counted from the last progress, which can precede the stop by a
        # CPI) with a node stopped: that node is the reason, whatever the graph waits for
        return stopped_node()
    node, why = _waiting_for(progress, now)
    if computing(progress, node, now, max(timeout + settings.quiet_s, BUSY_WINDOW_S)) is not None:
        return None  # busy (its heartbeats' CPU time advances), not stalled: wherever it runs
    remote = local is not None and node not in local
    busy = ', '.join(f'{n} {100 * c:.0f} %' for n, c in sorted(cpu_busy.items()) if c >= 0.05)
    where, nodes = (' on another host', 'every node of this host') if remote else ('', 'every node')
    beat = (progress.get('activity') or {}).get(node)
    last_beat = (
        f'; its last heartbeat ({_ago(now, beat["t"])}): {_busy_text(beat)}'
        if beat is not None and not beat.get('done')
        else ''
    )
    return (
        f"no progress for {quiet_for:.1f} s: waiting for '{node}'{where} ({why}); it "
        f'{_last_action(progress, node, now)}{last_beat}'
        + (f'; CPU use over the last seconds: {busy}' if busy else f'; {nodes} idle')
        + ' (--stall-timeout S waits longer, 0 never stops a run)'
    )


def progress_text(progress: Mapping[str, Any], rate: float | None) -> str:
    """The compact progress line: CPIs, rate, losses, latest decisions, other runs."""
    n = progress.get('n_cpis') or 0
    done = progress.get('cpis_done', 0)
    now = float(progress.get('written') or 0.0)
    busy = [
        f'{node}: {_busy_text(beat)}'
        for node, beat in sorted((progress.get('activity') or {}).items())
        if computing(progress, node, now, _SHOWN_BUSY_S) is not None and beat['elapsed_s'] >= 1.0
    ]
    if not done and not progress.get('reported'):
        ready = sorted(progress.get('ready') or {})
        return f'starting: {len(ready)} nodes ready ({", ".join(ready)}); CPI 0 waits for them and design 0' + (
            ' | ' + ' | '.join(busy) if busy else ''
        )
    parts = [f'CPI {done}/{n}' if n else f'CPI {done}']
    if rate is not None:
        parts.append(f'{rate:.1f} CPI/s')
    lost = {c: r.get('lost', 0) for c, r in (progress.get('reported') or {}).items() if r.get('lost', 0)}
    parts.append('lost ' + (', '.join(f'{c} {v}' for c, v in sorted(lost.items())) if lost else '0') + ' pulses')
    latest = progress.get('latest') or {}
    if latest:
        eve = ' '.join(f'{d}={o}' for d, o in sorted((latest.get('eve') or {}).items()))
        bs = {True: 'BS det', False: 'BS -', None: ''}[latest.get('bs')]
        sinr = ' '.join(f'{s:.2f}' for s in latest.get('sinr_dl') or [])
        parts.append(
            f'CPI {latest.get("cpi")}: Eve {eve}' + (f', {bs}' if bs else '') + (f', SINR {sinr}' if sinr else '')
        )
    foreign = progress.get('foreign_total', 0)
    if foreign:
        parts.append(f'{foreign} msgs of other runs dropped')
    held = progress.get('held', 0)
    if held:
        parts.append(f'{held} CPIs with a held design (late replans)')
    return ' | '.join(parts + busy)


class StatusLine:
    """One refreshing line at the bottom of a terminal, with other output written above it
    (the nodes' echoed lines, the launcher's messages) without garbling; on a non-terminal
    `show` does nothing and `write` writes."""

    def __init__(self, out: TextIO = sys.stderr, tty: bool | None = None) -> None:
        self.out = out
        self.tty = out.isatty() if tty is None else tty
        self._text = ''
        self._lock = threading.Lock()

    def show(self, text: str) -> None:
        if not self.tty:
            return
        with self._lock:
            width = max(20, _columns() - 1)
            self._text = text[:width]
            self.out.write('\r\x1b[K' + self._text)
            self.out.flush()

    def write(self, text: str, stream: TextIO | None = None) -> None:
        """``text`` (with its newline) above the status line, on ``stream`` (default: the line's)."""
        stream = stream or self.out
        with self._lock:
            if self.tty and self._text:
                self.out.write('\r\x1b[K')
                self.out.flush()
            stream.write(text)
            stream.flush()
            if self.tty and self._text:
                self.out.write(self._text)
                self.out.flush()

    def clear(self) -> None:
        with self._lock:
            if self.tty and self._text:
                self.out.write('\r\x1b[K')
                self.out.flush()
            self._text = ''


def _columns() -> int:
    """The terminal's width (a pseudo-terminal may report 0: then COLUMNS, else 120)."""
    try:
        columns = os.get_terminal_size(sys.stderr.fileno()).columns
    except OSError:
        columns = 0
    return columns or int(os.environ.get('COLUMNS', '0') or 0) or 120


@dataclass
class RunWatch:
    """The launcher's view of a run (see the module docstring); `tick` once per launcher turn."""

    progress_file: Path | None
    settings: WatchSettings
    status: StatusLine
    message: Any  # callable(str): the launcher's one-line messages
    domain: str = ''
    #: the nodes this launcher runs (a part of a graph split over hosts), None = the whole graph
    local: Collection[str] | None = None
    last: dict | None = None
    _signature: Any = None
    _changed_at: float = field(default_factory=time.monotonic)
    _stopped_since: dict[str, float] = field(default_factory=dict)
    _cpu: dict[str, deque] = field(default_factory=dict)
    _told_runs: set[str] = field(default_factory=set)
    _rate: deque = field(default_factory=lambda: deque(maxlen=50))  # (t, cpis_done)
    _logged_cpis: int = 0
    _shown: str = ''
    _shown_at: float = 0.0

    def read(self) -> dict | None:
        if self.progress_file is None:
            return None
        try:
            return json.loads(self.progress_file.read_text())
        except (OSError, ValueError):
            return self.last  # not written yet, or being replaced

    def tick(self, processes: Sequence[tuple[str, int]], now: float | None = None) -> str | None:
        """Update the display; the stall reason if the run is stalled (the launcher stops it)."""
        now = time.monotonic() if now is None else now
        progress = self.read()
        if progress is not None:
            self._follow(progress, now)
        stopped, busy = self._processes(processes, now)
        return stall_reason(progress, now, stopped, busy, now - self._changed_at, self.settings, self.local)

    def _follow(self, progress: dict, now: float) -> None:
        self.last = progress
        reported = progress.get('reported') or {}
        signature = (
            progress.get('cpis_done'),
            progress.get('last_result'),
            tuple(sorted((c, r.get('cpi'), r.get('t')) for c, r in reported.items())),
            (progress.get('started') or {}).get('t'),
            (progress.get('design') or {}).get('t'),
        )
        if signature != self._signature:
            self._signature, self._changed_at = signature, now
        done = int(progress.get('cpis_done') or 0)
        if not self._rate or self._rate[-1][1] != done:
            self._rate.append((now, done))
        for run_id, nodes in (progress.get('other_runs') or {}).items():
            if run_id not in self._told_runs:
                self._told_runs.add(run_id)
                where = f'ROS_DOMAIN_ID {self.domain}' if self.domain else 'this ROS domain'
                self.message(
                    f'another maisac run is on {where} (run {run_id}: {", ".join(nodes)}); this run '
                    f'({progress.get("run_id")}) uses only its own messages and counts the others, but both '
                    'share the bandwidth: give each run its own ROS_DOMAIN_ID to keep them apart entirely'
                    + (
                        ''
                        if self.local is None
                        else f'; if it is a part of this graph on another host, launch it with --run-id '
                        f'{progress.get("run_id")}'
                    )
                )
        text = progress_text(progress, self.rate())
        if self.status.tty:
            if text != self._shown or now - self._shown_at >= 1.0:  # a changed line at once
                self._shown, self._shown_at = text, now
                self.status.show(text)
        else:
            every = max(1, self.settings.progress_every)
            if done >= self._logged_cpis + every or (done and done == progress.get('n_cpis') != self._logged_cpis):
                self._logged_cpis = done - done % every  # the next line at the next multiple of N
                if done == progress.get('n_cpis'):
                    self._logged_cpis = done
                self.message(text)

    def rate(self) -> float | None:
        """CPIs per second over the last ~10 s of progress."""
        if len(self._rate) < 2:
            return None
        (t0, c0), (t1, c1) = self._rate[0], self._rate[-1]
        for t, c in self._rate:
            if t1 - t <= 10.0:
                t0, c0 = t, c
                break
        return (c1 - c0) / (t1 - t0) if t1 > t0 else None

    def _processes(self, processes: Sequence[tuple[str, int]], now: float) -> tuple[dict, dict]:
        stopped: dict[str, float] = {}
        busy: dict[str, float] = {}
        for name, pid in processes:
            sample = read_process(pid)
            if sample is None:
                continue
            if sample.state in _STOPPED:
                since = self._stopped_since.setdefault(name, now)
                stopped[name] = now - since
            else:
                self._stopped_since.pop(name, None)
            history = self._cpu.setdefault(name, deque())
            history.append((now, sample.cpu_s))
            while len(history) > 2 and now - history[0][0] > 3.0:
                history.popleft()
            if len(history) >= 2 and history[-1][0] > history[0][0]:
                busy[name] = (history[-1][1] - history[0][1]) / (history[-1][0] - history[0][0])
        return stopped, busy

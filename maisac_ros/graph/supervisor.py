"""Run the graph's processes and stop them cleanly (``maisac launch`` / ``demo``; the processes and
their parameters come from `maisac_ros.graph.build.build_graph`).

Each node runs as ``python -m maisac_ros.nodes.<module> --ros-args -r __node:=<name>
--params-file <run>/params.yaml`` (`ProcessSpec.command`) in its own process group (``setsid``),
with the project's ROS environment (``graph.environment.ros_environment()``: LOCALHOST discovery,
project log dir). The `Launcher`

* writes the run's params file;
* forwards Ctrl-C / SIGTERM to every group, then SIGTERM, then SIGKILL: all gone within
  ``STOP_TIMEOUT_S`` (5 s); every signal comes with a SIGCONT, so a stopped (SIGSTOP) node
  shuts down cleanly too (a stopped recorder still finalises its bag); children also get
  SIGKILL if the launcher itself dies (``PR_SET_PDEATHSIG``), so no orphan survives;
* stops the whole run, naming the node and its exit status, when any node exits non-zero (or
  a node that should keep running exits at all);
* finishes when the processes marked ``completes`` (bs_tx, the monitor) exit 0;
* calls ``on_tick`` every 0.1 s (`maisac_ros.graph.watch.RunWatch`: the progress line and the
  stall watch); a reason it returns stops the run like a failed node.

A part of a graph split over hosts (``maisac launch --nodes``) finishes when the ``completes``
nodes it runs exit 0; a part that runs neither bs_tx nor the monitor runs until it is stopped.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from maisac_ros.graph.build import GraphOptions, ProcessSpec, build_graph
from maisac_ros.graph.environment import ros_environment
from maisac_ros.graph.watch import read_process
from maisac_ros.resources import project_root
from maisac_ros.yamlio import dump_ros_params

__all__ = ['FINALISE_LIMIT_S', 'STOP_TIMEOUT_S', 'Launcher', 'run_graph']

STOP_TIMEOUT_S = 5.0
_SIGINT_GRACE_S = 3.0  # SIGINT -> SIGTERM
_SIGTERM_GRACE_S = 1.5  # SIGTERM -> SIGKILL
_REAP_TIMEOUT_S = 10.0  # after SIGKILL: the longest the launcher waits for every process to be gone
#: A process that finalises its output (ProcessSpec.finalises) and still works may take this long
#: from SIGINT on (then SIGTERM, SIGKILL as for the others).
FINALISE_LIMIT_S = 30.0


def _child_setup(cpus: tuple[int, ...] | None) -> Callable[[], None]:
    """preexec_fn: the child gets SIGKILL if the launcher dies (Linux PR_SET_PDEATHSIG) and runs
    on ``cpus`` (None = any)."""

    def setup() -> None:
        try:
            libc = ctypes.CDLL('libc.so.6', use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
        except OSError:
            pass
        if cpus:
            os.sched_setaffinity(0, cpus)

    return setup


def _describe(code: int) -> str:
    if code < 0:
        try:
            return f'signal {signal.Signals(-code).name}'
        except ValueError:
            return f'signal {-code}'
    return f'exit code {code}'


class _Child:
    def __init__(
        self, spec: ProcessSpec, proc: subprocess.Popen, log: TextIO, echo: TextIO | None, status: Any = None
    ) -> None:
        self.spec = spec
        self.proc = proc
        self.tail: deque[str] = deque(maxlen=12)
        self.status = status  # a watch.StatusLine: echoed lines go above the progress line
        self.thread = threading.Thread(target=self._pump, args=(log, echo), daemon=True)
        self.thread.start()

    def _pump(self, log: TextIO, echo: TextIO | None) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            log.write(line)
            log.flush()
            self.tail.append(line.rstrip())
            if echo is not None:
                if self.status is not None:
                    self.status.write(f'[{self.spec.name}] {line}', echo)
                else:
                    echo.write(f'[{self.spec.name}] {line}')
                    echo.flush()
        log.close()


class Launcher:
    """Runs a list of ProcessSpecs; ``run()`` blocks until done, a failure, or Ctrl-C.

    Returns 0 (the ``completes`` processes exited 0), 1 (a node failed) or 130 (interrupted).
    """

    def __init__(
        self,
        specs: Sequence[ProcessSpec],
        params: dict,
        run_dir: Path,
        echo: bool = False,
        env: dict[str, str] | None = None,
        out: TextIO = sys.stderr,
        status: Any = None,
        peers: Sequence[str] = (),
    ) -> None:
        self.specs = list(specs)
        self.status = status  # a watch.StatusLine (the progress line), or None
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.params_file = self.run_dir / 'params.yaml'
        self.params_file.write_text(dump_ros_params(params))
        self.env = ros_environment(env, peers)
        self.env.setdefault('PYTHONUNBUFFERED', '1')
        self.echo = echo
        self.out = out
        self.children: list[_Child] = []
        self.failure: str | None = None
        self._interrupted = False

    def message(self, text: str) -> None:
        if self.status is not None:
            self.status.write(f'maisac launch: {text}\n', self.out)
            return
        self.out.write(f'maisac launch: {text}\n')
        self.out.flush()

    def processes(self) -> list[tuple[str, int]]:
        """(node name, pid) of every process started."""
        return [(c.spec.name, c.proc.pid) for c in self.children]

    def start(self) -> None:
        layout: dict[tuple[int, ...], list[str]] = {}
        for spec in self.specs:
            if spec.cpus:
                layout.setdefault(spec.cpus, []).append(spec.name)
        if layout:
            self.message(
                'pinned: ' + '; '.join(f'CPU {",".join(map(str, c))}: {" ".join(n)}' for c, n in layout.items())
            )
        for spec in self.specs:
            log = open(self.run_dir / f'{spec.name}.log', 'w')
            proc = subprocess.Popen(
                spec.command(self.params_file),
                env=self.env,
                cwd=str(project_root()),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                bufsize=1,
                start_new_session=True,
                preexec_fn=_child_setup(spec.cpus),  # noqa: PLW1509 - prctl + affinity only, no locks taken
            )
            self.children.append(_Child(spec, proc, log, sys.stdout if self.echo else None, self.status))

    def poll(self) -> str | None:
        """'done', 'failed' or None (still running); sets ``failure`` with the reason."""
        completes = [c for c in self.children if c.spec.completes]
        for c in self.children:
            code = c.proc.poll()
            if code is None:
                continue
            if code != 0:
                self.failure = f'node {c.spec.name!r} stopped with {_describe(code)}'
                return 'failed'
            if not c.spec.completes:
                self.failure = f'node {c.spec.name!r} exited on its own (status 0) before the run was complete'
                return 'failed'
        if completes and all(c.proc.poll() == 0 for c in completes):
            return 'done'
        return None

    def stop(self) -> float:
        """SIGINT every group, then SIGTERM, then SIGKILL; returns the seconds it took (<= 5)."""
        t0 = time.monotonic()
        for sig, grace in (
            (signal.SIGINT, _SIGINT_GRACE_S),
            (signal.SIGTERM, _SIGTERM_GRACE_S),
            (signal.SIGKILL, STOP_TIMEOUT_S - _SIGINT_GRACE_S - _SIGTERM_GRACE_S - 0.2),
        ):
            alive = [c for c in self.children if c.proc.poll() is None]
            if not alive:
                break
            for c in alive:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(c.proc.pid, sig)
                    if sig != signal.SIGKILL:
                        os.killpg(c.proc.pid, signal.SIGCONT)  # a stopped node gets it too
            deadline = time.monotonic() + grace
            while time.monotonic() < deadline and any(c.proc.poll() is None for c in alive):
                time.sleep(0.02)
            if sig == signal.SIGINT:
                self._let_finish(alive, t0)
            if sig != signal.SIGKILL and any(c.proc.poll() is None for c in alive):
                names = [c.spec.name for c in alive if c.proc.poll() is None]
                self.message(f'{names} still running after {signal.Signals(sig).name}: escalating')
        # Nothing of the run outlives the launcher: every process group gets a SIGKILL (a node's
        # leader may have exited while a process it started lives on), and the launcher returns
        # only once each group is empty - a SIGKILLed process of a throttled or busy host can take
        # longer than the grace to be gone.
        alive_groups = {c.spec.name: c.proc.pid for c in self.children}
        for name in self.survivors():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(alive_groups[name], signal.SIGKILL)
        deadline = time.monotonic() + _REAP_TIMEOUT_S
        for c in self.children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        while time.monotonic() < deadline and self.survivors():
            time.sleep(0.02)
        left = self.survivors()
        if left:
            self.message(f'processes of the run still alive after SIGKILL: {left}')
        for c in self.children:
            c.thread.join(timeout=0.5)
        return time.monotonic() - t0

    def _let_finish(self, alive: Sequence[_Child], t0: float) -> None:
        """After SIGINT's grace: a process that finalises a file (the recorder's bag: its index and
        summary, which a slow disk or host can stretch over seconds) and still works - its CPU time
        advanced in the last half second - gets more time, up to FINALISE_LIMIT_S since the stop
        began. Cutting it short would leave the user an unfinalised bag (`maisac recover`)."""
        finishing = [c for c in alive if c.spec.finalises and c.proc.poll() is None]
        if not finishing:
            return
        told = False
        last = {c.spec.name: read_process(c.proc.pid) for c in finishing}
        while time.monotonic() - t0 < FINALISE_LIMIT_S:
            time.sleep(0.5)
            working = []
            for c in finishing:
                if c.proc.poll() is not None:
                    continue
                now, before = read_process(c.proc.pid), last.get(c.spec.name)
                if now is not None and before is not None and now.cpu_s > before.cpu_s:
                    working.append(c.spec.name)
                last[c.spec.name] = now
            if not working:
                return
            if not told:
                self.message(
                    f'{", ".join(working)} still finalising its output: waiting (at most {FINALISE_LIMIT_S:g} s)'
                )
                told = True

    def survivors(self) -> dict[str, list[int]]:
        """{node: pids} of the processes still alive in each node's process group (not zombies)."""
        groups = {c.proc.pid: c.spec.name for c in self.children}
        found: dict[str, list[int]] = {}
        for entry in Path('/proc').iterdir():
            if not entry.name.isdigit():
                continue
            try:
                fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
            except OSError:
                continue
            state, pgid = fields[0], int(fields[2])
            if pgid in groups and state not in ('Z', 'X'):
                found.setdefault(groups[pgid], []).append(int(entry.name))
        return found

    def _on_signal(self, signum, frame) -> None:
        self._interrupted = True

    def run(self, timeout_s: float | None = None, on_tick: Callable[[], str | None] | None = None) -> int:
        main_thread = threading.current_thread() is threading.main_thread()
        saved = {}
        if main_thread:
            for sig in (signal.SIGINT, signal.SIGTERM):
                saved[sig] = signal.signal(sig, self._on_signal)
        try:
            self.start()
            deadline = None if timeout_s is None else time.monotonic() + timeout_s
            state = None
            while state is None and not self._interrupted:
                state = self.poll()
                if state is None and deadline is not None and time.monotonic() > deadline:
                    self.failure = f'the run did not finish within {timeout_s:g} s'
                    state = 'failed'
                if state is None:
                    problem = on_tick() if on_tick is not None else None
                    if problem:
                        self.failure = problem
                        state = 'failed'
                        break
                    time.sleep(0.1)
            if self.status is not None:
                self.status.clear()
            if self._interrupted:
                self.message('interrupted: stopping every node')
                took = self.stop()
                self.message(f'stopped in {took:.1f} s')
                return 130
            if state == 'failed':
                self.message(f'{self.failure}; stopping the run')
                bad = next((c for c in self.children if c.proc.poll() not in (None, 0)), None)
                self.stop()
                if bad is not None:
                    time.sleep(0.05)
                    lines = list(bad.tail)
                    if lines:
                        self.message(f'last lines of {bad.spec.name} ({self.run_dir / (bad.spec.name + ".log")}):')
                        for line in lines:
                            self.out.write(f'  | {line}\n')
                return 1
            self.stop()
            return 0
        finally:
            if self.children and any(c.proc.poll() is None for c in self.children):
                self.stop()
            for sig, handler in saved.items():
                signal.signal(sig, handler)


def run_graph(
    options: GraphOptions,
    run_dir: Path,
    extra: Sequence[ProcessSpec] = (),
    echo: bool = False,
    timeout_s: float | None = None,
    on_tick: Callable[[], str | None] | None = None,
    out: TextIO = sys.stderr,
) -> int:
    """Build and run the graph; the exit status of `maisac launch`."""
    specs, params = build_graph(options, extra)
    launcher = Launcher(specs, params, run_dir, echo=echo, out=out, peers=options.peers)
    launcher.message(f'{len(specs)} nodes ({", ".join(s.name for s in specs)}); logs in {run_dir}')
    return launcher.run(timeout_s=timeout_s, on_tick=on_tick)

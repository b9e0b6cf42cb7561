"""Heartbeats of long computations: `ActivityBeat` publishes /maisac/activity while a node is busy.

Busy is not stalled. A node that computes for longer than a beat period - the optimizer's first
design (a full AO: seconds to minutes on a slow host) and its replans, a slow detector's map -
says so every ``period_s`` (`NodeActivity`): what it computes, its latest progress and the CPU
time its computing thread has used since the work began. `maisac launch`'s stall watch
(`maisac_ros.graph.watch`, through the monitor's progress file) and bs_tx's waits count a node whose
beats show that CPU time advancing as busy; a node that is stopped (SIGSTOP) or stuck waiting
sends no advancing beat, and is reported as before.

The beats come from a thread of their own, so they flow while the computation holds the node's
executor or worker thread; the CPU time is that computing thread's own clock
(``pthread_getcpuclockid``), not the process's, so DDS's threads and the beat thread itself do not
count. Work shorter than one period sends nothing: the per-CPI hot path pays two attribute writes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from builtin_interfaces.msg import Time
from maisac_msgs.msg import NodeActivity
from std_msgs.msg import Header

from maisac_ros.graph import topics
from maisac_ros.wire.messages import FRAME_ID

__all__ = ['BEAT_PERIOD_S', 'Activity', 'ActivityBeat']

#: Seconds between two beats of one activity (the stall watch's timeout is 5 s by default).
BEAT_PERIOD_S = 0.5


@dataclass
class Activity:
    """One long computation in progress; the computing thread may update ``detail``."""

    what: str
    cpi: int
    started: float  # CLOCK_MONOTONIC
    clock_id: int | None  # the computing thread's CPU clock (None: not available here)
    cpu_at_start: float
    detail: str = ''
    beats: int = 0
    last_beat: float = field(default=0.0)

    def cpu_s(self) -> float:
        """CPU seconds the computing thread has used since the activity began."""
        if self.clock_id is None:
            return 0.0
        try:
            return time.clock_gettime(self.clock_id) - self.cpu_at_start
        except OSError:  # the thread has ended
            return 0.0


def _thread_clock() -> tuple[int | None, float]:
    try:
        clock_id = time.pthread_getcpuclockid(threading.get_ident())
        return clock_id, time.clock_gettime(clock_id)
    except (AttributeError, OSError):
        return None, 0.0


class ActivityBeat:
    """The heartbeats of one node: ``with beat.busy('full AO of proposed') as a: ...`` (``a.detail``
    for progress). One activity at a time per node: a nested or concurrent one replaces the
    outer until it ends."""

    def __init__(self, node, run_id: Callable[[], str], period_s: float = BEAT_PERIOD_S) -> None:
        self._run_id = run_id  # read at each beat: an unbound node joins a run later
        self.period_s = float(period_s)
        self._pub = node.publisher(topics.ACTIVITY)
        self._name = node.get_fully_qualified_name()
        self._current: Activity | None = None
        self._lock = threading.Lock()  # one publish at a time (beat thread vs. the last beat)
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, name='activity-beat', daemon=True)
        self._thread.start()

    @contextmanager
    def busy(self, what: str, cpi: int = -1) -> Iterator[Activity]:
        """Mark the calling thread busy with ``what`` (for CPI ``cpi``) while the block runs."""
        clock_id, cpu0 = _thread_clock()
        activity = Activity(what, int(cpi), time.monotonic(), clock_id, cpu0)
        outer, self._current = self._current, activity
        try:
            yield activity
        finally:
            self._current = outer
            if activity.beats:  # the watch saw it busy: say it is over
                self._publish(activity, done=True)

    def close(self) -> None:
        """Stop the beat thread (before the node is destroyed)."""
        self._closed.set()
        self._thread.join(timeout=1.0)

    def _run(self) -> None:
        tick = self.period_s / 5
        while not self._closed.wait(tick):
            activity = self._current
            if activity is None:
                continue
            now = time.monotonic()
            if now - activity.started >= self.period_s and now - activity.last_beat >= self.period_s:
                self._publish(activity, done=False)

    def _publish(self, activity: Activity, done: bool) -> None:
        now = time.monotonic()
        wall = time.time()
        sec = int(wall)
        msg = NodeActivity(
            header=Header(stamp=Time(sec=sec, nanosec=int((wall - sec) * 1e9)), frame_id=FRAME_ID),
            run_id=self._run_id(),
            node=self._name,
            activity=activity.what,
            detail=activity.detail,
            cpi=activity.cpi,
            elapsed_s=now - activity.started,
            cpu_s=activity.cpu_s(),
            done=done,
        )
        with self._lock:
            if self._closed.is_set() and not done:
                return
            try:
                self._pub.publish(msg)
            except Exception:  # the context is shutting down: beats are best effort
                return
        activity.beats += 1
        activity.last_beat = now

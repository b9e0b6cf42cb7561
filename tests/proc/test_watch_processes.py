"""The launcher's watch on real processes (maisac_ros/graph/watch.py): /proc states of a child stopped
with SIGSTOP, the stall it names and the clock that starts over when it runs again. (The logic on
hand-made progress: tests/unit/test_watch.py.)"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from maisac_ros.graph.watch import RunWatch, StatusLine, WatchSettings, read_process
from tests.helpers.progress import CONSUMERS
from tests.helpers.progress import progress as _progress


@pytest.fixture
def stopped_child():
    proc = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])
    try:
        yield proc
    finally:
        proc.kill()
        proc.wait()


def _state(pid: int, want: str, timeout_s: float = 5.0) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sample = read_process(pid)
        if sample is not None and sample.state == want:
            return want
        time.sleep(0.02)
    return read_process(pid).state


def test_watch_reads_proc_states_and_names_a_stopped_process(tmp_path, stopped_child):
    progress = tmp_path / 'progress.json'
    progress.write_text(json.dumps(_progress({c: 3 for c in CONSUMERS}, started=4, design=4)))
    messages: list[str] = []
    line = StatusLine(io.StringIO(), tty=False)
    watch = RunWatch(progress, WatchSettings(stall_timeout_s=0.5), line, messages.append)
    processes = [('channel', stopped_child.pid), ('bs_tx', os.getpid())]
    t0 = time.monotonic()
    assert watch.tick(processes, t0) is None
    os.kill(stopped_child.pid, signal.SIGSTOP)
    assert _state(stopped_child.pid, 'T') == 'T'
    assert watch.tick(processes, t0 + 0.1) is None  # stopped just now
    why = watch.tick(processes, t0 + 0.7)
    assert why is not None and why.startswith("node 'channel' has been stopped (SIGSTOP or SIGTSTP") and '0.6 s' in why
    os.kill(stopped_child.pid, signal.SIGCONT)
    assert _state(stopped_child.pid, 'S') == 'S'
    progress.write_text(json.dumps(_progress({c: 4 for c in CONSUMERS}, started=5, design=5)))  # it moves on
    assert watch.tick(processes, t0 + 0.8) is None  # running again: the clock starts over
    assert 'no progress for 0.6 s' in watch.tick(processes, t0 + 1.4)  # and then nothing more happens
    assert read_process(2**22 + 12345) is None  # no such process

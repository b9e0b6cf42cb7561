"""`maisac launch` you can watch (real processes): on a terminal one refreshing progress line
(CPIs, rate, losses, the latest decisions) that ends before the summary table; without one a
log line every ``--progress-every`` CPIs. (Stalls: tests/ros/test_faults.py; the logic:
tests/unit/test_watch.py.)"""

from __future__ import annotations

import os
import pty
import re
import subprocess
import sys

import pytest

from maisac_ros.resources import project_root

STARTS_GRAPH = (
    'starts the graph as separate processes: discovery of late joiners on a loaded 2-core machine can '
    "exceed the test's wait"
)
MAISAC = [sys.executable, '-m', 'maisac_ros.commands.main']
ARGS = ['launch', '--cpis', '4', '--budget', 'init', '--rho', '0.2', '--detectors', 'paper', '--quiet']


def _run_on_a_terminal(args: list[str], env: dict) -> tuple[int, str]:
    """Run under a pseudo-terminal (stdout and stderr are the terminal); (status, what it showed)."""
    pid, fd = pty.fork()
    if pid == 0:  # the child: exec at once
        os.chdir(project_root())
        os.execve(sys.executable, [sys.executable, *MAISAC[1:], *args], {**env, 'COLUMNS': '200'})
    chunks = []
    while True:
        try:
            data = os.read(fd, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status), b''.join(chunks).decode(errors='replace')


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_progress_line_on_a_terminal(tmp_path, ros_env):
    code, shown = _run_on_a_terminal([*ARGS, '--output', str(tmp_path / 'run')], ros_env)
    assert code == 0, shown[-3000:]
    redraws = re.findall(r'\r\x1b\[K([^\r\n]*)', shown)
    progress = [r for r in redraws if r.startswith('CPI ')]
    assert progress, shown[-3000:]
    for line in progress:  # e.g. CPI 3/4 | 1.2 CPI/s | lost 0 pulses | CPI 2: Eve paper=other, BS det, SINR ...
        assert re.match(r'CPI [0-4]/4( \| [\d.]+ CPI/s)? \| lost 0 pulses( \| CPI \d+: Eve paper=\w+)?', line), line
    assert any('Eve paper=' in line and 'SINR' in line for line in progress)
    assert any(r.startswith('starting: ') for r in redraws)  # before CPI 0: who is ready
    # the line is cleared before the table: the table starts where the line was, at the line's start
    assert '\r\x1b[K4 CPIs, lockstep, seed ' in shown, shown[-3000:]
    assert 'pulses lost per consumer: bs_sensing 0, channel 0, eve_paper 0, ue_rx 0' in shown
    assert 'maisac launch: run complete' in shown


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_progress_log_lines_without_a_terminal(tmp_path, ros_env):
    r = subprocess.run(
        [*MAISAC, *ARGS, '--progress-every', '2', '--output', str(tmp_path / 'run')],
        env=ros_env,
        cwd=str(project_root()),
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    lines = [line for line in r.stderr.splitlines() if re.match(r'maisac launch: CPI \d', line)]
    done = [int(re.match(r'maisac launch: CPI (\d)/4', line).group(1)) for line in lines]
    assert done and done[0] >= 2 and done == sorted(set(done)), r.stderr[-3000:]  # from CPI 2 on, every 2
    assert '\x1b[K' not in r.stderr  # no terminal: no redraws
    assert '4 CPIs, lockstep' in r.stdout and 'Eve detector' in r.stdout
    assert (tmp_path / 'run' / 'summary.txt').read_text().strip() in r.stdout

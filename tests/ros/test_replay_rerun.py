"""rerun_viz node: a bag replayed into the live node gives the same rerun recording as the
offline ``maisac view`` of that bag (maps, antenna points and scalars of every CPI)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from maisac_ros.resources import project_root
from tests.helpers.rrd import read_rrd
from tests.helpers.synthetic_run import EVE_ACTUAL, synthetic_run

#: Why a test that starts the graph may be retried (tests/ros/conftest.py).
STARTS_GRAPH = (
    'starts the graph as separate processes: discovery of late joiners on a loaded 2-core machine can '
    "exceed the test's wait"
)


def _summary(rrd: dict) -> dict:
    """entity -> sorted CPIs of its non-static rows carrying data."""
    out = {}
    for path, rows in rrd.items():
        cpis = sorted(c for c, cols in rows if c is not None and cols)
        if cpis:
            out[path] = cpis
    return out


@pytest.mark.timing_sensitive(reason=STARTS_GRAPH)
def test_live_rerun_viz_equals_offline_view(ros_env, tmp_path):
    from maisac_ros.commands.main import main

    run = synthetic_run(tmp_path / 'run.mcap', n_cpi=3, eve_indices=[EVE_ACTUAL])
    assert main(['view', str(run.bag), '-o', str(tmp_path / 'offline.rrd'), '--quiet']) == 0

    live = tmp_path / 'live.rrd'
    logs = [open(tmp_path / 'viz.log', 'w'), open(tmp_path / 'player.log', 'w')]
    viz = subprocess.Popen(
        [sys.executable, '-m', 'maisac_ros.nodes.rerun_viz', '--ros-args', '-p', f'output_file:={live}'],
        env=ros_env,
        cwd=str(project_root()),
        stdout=logs[0],
        stderr=subprocess.STDOUT,
    )
    player = None
    try:
        player = subprocess.Popen(
            [
                sys.executable,
                '-m',
                'maisac_ros.nodes.player',
                '--ros-args',
                '-p',
                f'bag:={run.bag}',
                '-p',
                'rate:=5.0',
                '-p',
                "wait_for:=['/maisac/obs/eve', '/maisac/design']",
                '-p',
                'settle_s:=1.0',
                '-p',
                'wait_timeout_s:=30.0',
            ],
            env=ros_env,
            cwd=str(project_root()),
            stdout=logs[1],
            stderr=subprocess.STDOUT,
        )
        assert player.wait(60) == 0
        time.sleep(1.5)
        viz.send_signal(signal.SIGINT)
        assert viz.wait(20) == 0
    finally:
        for p in (player, viz):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(10)
        for log in logs:
            log.close()
    offline, online = _summary(read_rrd(tmp_path / 'offline.rrd')), _summary(read_rrd(live))
    every = list(range(run.n_cpi))
    for path in (
        '/maps/bs/power_db',
        '/maps/eve/power_db',
        '/decisions/eve/paper',
        '/decisions/bs',
        '/link/sinr_db/measured/k0',
        '/optimizer/psi_eve',
    ):
        assert online[path] == offline[path] == every, path
    assert online['/antennas/tx'] == offline['/antennas/tx']
    assert set(online) == set(offline)

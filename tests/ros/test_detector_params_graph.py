"""One syntax for detector parameters in the graph (issue 18): ``maisac launch -p
eve_<detector>.<param>=V`` (before: refused, ``detector_params={"ratio_db": 8}`` needed), the node's
own ``-p <param>:=V`` for its detector, each checked against the detector's declaration before
anything starts; and the league says when the bag's live run used other settings than its own."""

from __future__ import annotations

import subprocess
import sys

import pytest

from maisac_ros.commands.main import main

MAISAC = [sys.executable, '-m', 'maisac_ros.commands.main']


def test_launch_refuses_a_bad_detector_value_before_anything_starts(capsys, tmp_path):
    for param, message in (
        ('eve_ca_cfar.pfa=1.5', 'eve_ca_cfar.pfa: must be a number in (0, 1) (got 1.5)'),
        ('eve_ca_cfar.guard=[1]', 'eve_ca_cfar.guard: must be two integers >= 0, e.g. [1, 1] (got [1])'),
        ('eve_paper.beta_th=0', 'eve_paper.beta_th: must be a number > 0 (got 0)'),
        ('eve_go_cfar.split=x', "eve_go_cfar.split: must be one of delay|both (got 'x')"),
    ):
        code = main(
            ['launch', '--detectors', 'paper', 'ca_cfar', 'go_cfar', '-p', param, '--output', str(tmp_path / 'r')]
        )
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and line == f'maisac launch: error: {message}', line
    code = main(['launch', '--detectors', 'ca_cfar', '-p', 'eve_ca_cfar.pfaa=1', '--output', str(tmp_path / 'r')])
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and 'eve_ca_cfar: unknown parameter pfaa' in line and line.endswith('guard, training, pfa')
    assert not (tmp_path / 'r').exists()


def test_the_node_takes_its_detectors_parameters(ros_env):
    r = subprocess.run(
        [sys.executable, '-m', 'maisac_ros.nodes.eve_detector', '--ros-args', '-p', 'detector:=ca_cfar', '-p',
         'pfa:=1.5'],
        env=ros_env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2 and r.stderr.strip() == (
        'eve_detector: error: eve_detector.pfa: must be a number in (0, 1) (got 1.5)'
    ), r.stderr
    r = subprocess.run(
        [sys.executable, '-m', 'maisac_ros.nodes.eve_detector', '--ros-args', '-p', 'detector:=ca_cfar', '-p',
         'pfa:=0.001', '-p', 'detector_params:=\'{"pfa": 0.01}\''],
        env=ros_env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2 and 'eve_detector.pfa: must be given once (as pfa or in detector_params)' in r.stderr


@pytest.mark.timing_sensitive(reason='starts the graph as separate processes on a shared 2-core machine')
def test_launch_sets_them_and_the_league_says_when_its_settings_differ(ros_env, tmp_path):
    bag = tmp_path / 'run.mcap'
    r = subprocess.run(
        MAISAC + ['launch', '--cpis', '4', '--budget', 'init', '--rho', '0.2', '--detectors', 'paper', 'ca_cfar',
                  '-p', 'eve_ca_cfar.pfa=1e-3', '-p', 'eve_ca_cfar.guard=[0,1]', '--record', str(bag),
                  '--output', str(tmp_path / 'run'), '--quiet'],
        env=ros_env, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    log = (tmp_path / 'run' / 'eve_ca_cfar.log').read_text()
    assert "detector ca_cfar {'guard': (0, 1), 'pfa': 0.001}" in log
    league = MAISAC + ['league', str(bag), '--detectors', 'paper', 'ca_cfar', '-o', str(tmp_path / 'l')]
    r = subprocess.run(league, env=ros_env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    warnings = [line for line in r.stderr.splitlines() if 'warning' in line]
    assert warnings == [
        "maisac league: warning: the live ca_cfar ran with other settings than the league's (its defaults): its "
        "threshold differs in 4 of the 4 CPIs compared; give the live run's with --param ca_cfar.<param>=VALUE "
        '(its params.yaml, node eve_ca_cfar)'
    ], r.stderr
    r = subprocess.run(
        league + ['--param', 'ca_cfar.pfa=1e-3', '--param', 'ca_cfar.guard=[0,1]'],
        env=ros_env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0 and 'warning' not in r.stderr, r.stderr
    row = next(line for line in r.stdout.splitlines() if line.startswith('ca_cfar ') and ' code ' in line)
    assert row.split()[-1] == '4/4', row  # the same settings: the same decisions as the live node

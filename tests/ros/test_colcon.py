"""`colcon build` of the repository's ament_python package: the install layout `ros2 run` and
`ros2 launch` rely on (lib/<pkg>/<executable>, the ament index marker, share/<pkg>/package.xml,
config and launch files), and an installed node executable that starts."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from maisac_ros.graph.description import GRAPH_NODES, TOOL_NODES
from maisac_ros.resources import project_root

NODES = [node.name for node in GRAPH_NODES + TOOL_NODES]  # every node of maisac_ros/graph/description.py
COLCON = Path(sys.executable).parent / 'colcon'


@pytest.fixture(scope='module')
def install(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp('colcon')
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix)
    r = subprocess.run(
        [
            str(COLCON),
            '--log-base',
            str(work / 'log'),
            'build',
            '--base-paths',
            str(project_root()),
            '--packages-select',
            'maisac_ros',
            '--build-base',
            str(work / 'build'),
            '--install-base',
            str(work / 'install'),
        ],
        cwd=str(work),
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return work / 'install' / 'maisac_ros'


def test_colcon_install_layout(install):
    for node in NODES + ['maisac']:
        exe = install / 'lib' / 'maisac_ros' / node
        assert exe.is_file() and os.access(exe, os.X_OK), exe  # ros2 run maisac_ros <node>
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'maisac_ros').is_file()
    share = install / 'share' / 'maisac_ros'
    assert (share / 'package.xml').is_file()
    for f in (
        'config/emulator.yaml',
        'config/paper.yaml',
        'config/fastdds_fast_discovery.xml',
        'config/foxglove/maisac_layout.json',
        'launch/emulator.launch.py',
    ):
        assert (share / f).is_file(), f
    site = next((install / 'lib').glob('python3*/site-packages'))
    assert (site / 'maisac_ros' / 'nodes' / 'bs_tx.py').is_file()
    for module in ('graph/build.py', 'model/signals.py', 'storage/writer.py', 'commands/main.py'):
        assert (site / 'maisac_ros' / module).is_file(), module


def test_installed_executable_starts(install, ros_env):
    exe = install / 'lib' / 'maisac_ros' / 'eve_detector'
    site = next((install / 'lib').glob('python3*/site-packages'))
    env = dict(ros_env, PYTHONPATH=str(site), AMENT_PREFIX_PATH=f'{install}:{sys.prefix}')
    r = subprocess.run([str(exe), '--help'], env=env, capture_output=True, text=True, timeout=60, cwd=str(install))
    assert r.returncode == 0 and 'usage: eve_detector' in r.stdout, r.stderr[-2000:]
    r = subprocess.run(
        [str(exe), '--ros-args', '-p', 'detector:=nonesuch'],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=str(install),
    )
    assert r.returncode == 2 and 'eve_detector.detector: must be one of' in r.stderr, r.stderr[-2000:]

"""Every command that runs no node works, as a user runs it, and every module below `ros` (wire/,
graph/, the core) imports, with rclpy and the ROS packages not importable (the layers, and no
import of ROS below `ros`: tests/unit/test_layers.py)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.helpers.layers import REPO, rclpy_free_modules, ros_package_names

#: Run `maisac` with rclpy and every ROS message package made unimportable.
BLOCKED = textwrap.dedent(
    """
    import sys
    BLOCKED_PACKAGES = {blocked}

    class Blocker:
        def find_spec(self, name, path=None, target=None):
            if name.split('.')[0] in BLOCKED_PACKAGES:
                raise ImportError(f'{name} is blocked in this test')
            return None

    sys.meta_path.insert(0, Blocker())
    from maisac_ros.commands.main import main
    sys.exit(main(sys.argv[1:]))
    """
).replace('{blocked}', repr(ros_package_names()))

#: Small budgets so that each optimisation takes a moment.
QUICK = [
    '--set',
    'optimizer.stage_iterations={mws: 1, hc: 1, edd: 0, bcp: 0}',
    '--set',
    'optimizer.beam.powell_maxiter=2',
    '--set',
    'optimizer.random_starts=1',
    '--set',
    'evaluation.trials_per_point=1',
    '--set',
    'optimizer.rho_list=[0.5]',
]


def _maisac(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-c', BLOCKED, *args], cwd=cwd, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    from tests.helpers.synthetic_run import synthetic_run

    return synthetic_run(tmp_path_factory.mktemp('bag') / 'run.mcap', n_cpi=2).bag


@pytest.mark.parametrize(
    'args,writes',
    [
        (['init-design', '--rho', '0.5', '-o', 'd.npz'], 'd.npz'),
        (['evaluate', 'd.npz', '--trials', '1', '--json', 'e.json'], 'e.json'),
        (['plot-maps', 'd.npz', '-o', 'maps.png'], 'maps.png'),
        ([*QUICK, 'optimize', '--scheme', 'proposed', '--rho', '0.5', '-o', 'o.npz'], 'o.npz'),
        ([*QUICK, 'reproduce', 'fig2', '--out', 'repro', '--jobs', '1'], 'repro/results.json'),
        (['view', '{bag}', '-o', 'run.rrd', '--quiet'], 'run.rrd'),
        (['league', '{bag}', '-o', 'league'], 'league/league.json'),
        (['recover', '{bag}', '--json', 'recover.json'], 'recover.json'),
        (['bag', 'info', '{bag}', '--json', 'info.json'], 'info.json'),
    ],
    ids=lambda v: v[0] if isinstance(v, list) and v[0] != '--set' else None,
)
def test_command_runs_without_rclpy(tmp_path_factory, bag, args, writes):
    work = tmp_path_factory.getbasetemp() / 'no_rclpy'  # shared: evaluate reads init-design's file
    work.mkdir(exist_ok=True)
    r = _maisac([a.replace('{bag}', str(bag)) for a in args], work)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (work / writes).is_file()


def test_the_blocker_blocks(tmp_path):
    r = subprocess.run(
        [sys.executable, '-c', BLOCKED.replace('from maisac_ros.commands.main import main', 'import rclpy')],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode != 0 and 'blocked in this test' in r.stderr


def test_every_rclpy_free_module_imports_without_rclpy():
    modules = ['.'.join(p.relative_to(REPO).with_suffix('').parts) for p in rclpy_free_modules()]
    modules = [m.removesuffix('.__init__') for m in modules]
    code = BLOCKED.replace(
        'from maisac_ros.commands.main import main\nsys.exit(main(sys.argv[1:]))',
        'import importlib\nfor m in sys.argv[1:]:\n    importlib.import_module(m)\nprint(len(sys.argv) - 1)',
    )
    r = subprocess.run([sys.executable, '-c', code, *modules], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip() == str(len(modules))

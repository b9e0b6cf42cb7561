"""`maisac` in a child process, as a user runs it: the console script, the example plug-in's
README commands, a reader of its output that goes away."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from maisac_ros.config import load_config
from maisac_ros.detectors.registry import make_detector
from maisac_ros.errors import MaisacInputError
from maisac_ros.resources import project_root
from tests.helpers.plugins import EXAMPLE, install_example


@pytest.fixture
def plugin_path(tmp_path, monkeypatch):
    """The example package 'installed' into tmp_path: on the children's PYTHONPATH, and here."""
    install_example(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for mod in [m for m in sys.modules if m.startswith('example_det')]:
        del sys.modules[mod]


def test_console_script(tmp_path):
    exe = Path(sys.executable).parent / 'maisac'
    if not exe.is_file():
        pytest.skip('console script not installed in this environment')
    path = tmp_path / 'cs.npz'
    done = subprocess.run(
        [str(exe), 'init-design', '--rho', '0.3', '-o', str(path)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert path.is_file()
    done = subprocess.run([str(exe), 'evaluate', str(path)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and 'SINR_BS' in done.stdout
    corrupt = tmp_path / 'corrupt.npz'
    corrupt.write_bytes(b'\x00' * 64)
    done = subprocess.run([str(exe), 'evaluate', str(corrupt)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and 'Traceback' not in done.stderr
    assert 'corrupt.npz' in done.stderr


def test_example_readme_commands_are_true(plugin_path):
    """Issue 18: the README's check command imported maisac_ros.detector_registry (gone) and it
    did not say that `maisac launch --detectors paper <yours>` runs the plug-in. Its `python -c`
    commands run here (with the example 'installed' as above) and print what the README says."""
    import subprocess

    readme = (EXAMPLE / 'README.md').read_text()
    commands = re.findall(r'^\.venv/bin/python -c "(.*)"\n# (.*)$', readme, flags=re.M)
    assert commands, 'no python -c command with its expected output in the README'
    for code, expected in commands:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(plugin_path), *sys.path]))
        r = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == expected.strip()
    assert (
        '.venv/bin/maisac launch --cpis 5 --detectors paper peak_to_median -p eve_peak_to_median.ratio_db=8' in readme
    )
    assert '--param peak_to_median.ratio_db=8' in readme and '-p ratio_db:=8.0' in readme
    # the values the README shows are checked against the example's declaration
    with pytest.raises(MaisacInputError, match=r'peak_to_median.ratio_db: must be a number >= 0 \(got -1\)'):
        make_detector('peak_to_median', load_config(), ratio_db=-1)


def test_a_reader_that_goes_away_is_no_traceback():
    """`maisac bag info B | head -1`: the pipe closes while the command prints; exit 1, nothing on
    stderr (the write is made to fail for certain: a real pipe fails only when its buffer fills)."""
    import subprocess
    import sys

    code = (
        'import sys\n'
        'import maisac_ros.storage.bag_info as bag_info\n'
        'from maisac_ros.commands.main import main\n'
        'def closed(*_):\n'
        '    raise BrokenPipeError(32, "Broken pipe")\n'
        'bag_info.format_bag_info = closed\n'
        "sys.exit(main(['bag', 'info', sys.argv[1]]))\n"
    )
    bag = project_root() / 'tests' / 'data' / 'bag_before_layout.mcap'
    r = subprocess.run([sys.executable, '-c', code, str(bag)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and r.stderr == '', r.stderr

"""Detector registry: built-ins, errors, and third-party entry points (faked dist-info)."""

from __future__ import annotations

import os
import shutil
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.detectors.base import OUTCOMES, decide
from maisac_ros.detectors.cfar import CACFAR, GOCFAR, OSCFAR, ArgmaxDetector
from maisac_ros.detectors.paper import PaperDetector
from maisac_ros.detectors.registry import ENTRY_POINT_GROUP, available_detectors, make_detector
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.surrogates import map_regions

EXAMPLE = Path(__file__).resolve().parent.parent / 'examples' / 'custom_detector'
BUILTINS = {'paper', 'ca_cfar', 'os_cfar', 'go_cfar', 'argmax'}


@pytest.fixture(scope='module')
def config():
    return load_config()


def test_builtins_listed():
    assert set(available_detectors()) >= BUILTINS


def test_paper_factory_uses_scenario_regions(config):
    det = make_detector('paper', config)
    assert isinstance(det, PaperDetector)
    regions = map_regions(config.scenario, config.sensing)
    np.testing.assert_array_equal(det.off_mask, regions.off_both)
    assert det.beta_th == config.sensing.beta_th
    assert make_detector('paper', config, beta_th=3.0).beta_th == 3.0


@pytest.mark.parametrize(
    'name,cls', [('ca_cfar', CACFAR), ('os_cfar', OSCFAR), ('go_cfar', GOCFAR), ('argmax', ArgmaxDetector)]
)
def test_cfar_factories(config, name, cls):
    det = make_detector(name, config)
    assert type(det) is cls and det.name == name


def test_params_forwarded(config):
    det = make_detector('os_cfar', config, guard=(0, 1), training=(1, 2), pfa=1e-3)
    assert (det.guard, det.training, det.pfa) == ((0, 1), (1, 2), 1e-3)
    assert make_detector('go_cfar', config, split='both').split == 'both'


def test_unknown_name(config):
    with pytest.raises(MaisacInputError) as err:
        make_detector('cfar9000', config)
    assert err.value.field == 'detector' and err.value.got == 'cfar9000'
    assert err.value.allowed.startswith('one of ')
    for name in BUILTINS:
        assert name in err.value.allowed


def test_unknown_parameter(config):
    with pytest.raises(MaisacInputError, match='pfa'):
        make_detector('argmax', config, pfa=0.1)
    with pytest.raises(MaisacInputError, match='beta_th'):
        make_detector('paper', config, guard=(1, 1))
    with pytest.raises(MaisacInputError, match='pfa'):
        make_detector('ca_cfar', config, pfa=2.0)


# --- third-party entry points ---------------------------------------------------------------


def _fake_dist(root: Path, dist: str, entry_points: dict[str, str]) -> None:
    info = root / f'{dist}-0.0.dist-info'
    info.mkdir()
    (info / 'METADATA').write_text(f'Metadata-Version: 2.1\nName: {dist}\nVersion: 0.0\n')
    lines = [f'[{ENTRY_POINT_GROUP}]'] + [f'{k} = {v}' for k, v in entry_points.items()]
    (info / 'entry_points.txt').write_text('\n'.join(lines) + '\n')


@pytest.fixture
def plugin_path(tmp_path, monkeypatch):
    """The example package 'installed' into tmp_path (module + dist-info from its pyproject)."""
    project = tomllib.loads((EXAMPLE / 'pyproject.toml').read_text())['project']
    eps = project['entry-points'][ENTRY_POINT_GROUP]
    shutil.copy(EXAMPLE / 'example_det.py', tmp_path / 'example_det.py')
    _fake_dist(tmp_path, project['name'].replace('-', '_'), eps)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for mod in [m for m in sys.modules if m.startswith(('example_det', 'other_plugins'))]:
        del sys.modules[mod]


def test_example_plugin_found_and_runs(config, plugin_path):
    factories = available_detectors()
    assert 'peak_to_median' in factories and set(factories) >= BUILTINS
    det = make_detector('peak_to_median', config, ratio_db=6.0)
    assert det.name == 'peak_to_median' and det.ratio_db == 6.0
    sc = config.scenario
    rng = np.random.default_rng(0)
    maps = rng.exponential(size=(3, sc.delay_bins.size, sc.doppler_bins_hz.size))
    maps[:, sc.true_index[0], sc.true_index[1]] = 100.0
    detected, eta = det.detect(maps)
    assert detected.shape == eta.shape == maps.shape
    median = np.median(maps.reshape(3, -1), axis=-1)
    np.testing.assert_allclose(eta[:, 0, 0], median * 10**0.6)
    assert [OUTCOMES[o] for o in decide(det, maps, sc).outcome] == ['true'] * 3


def test_example_is_small():
    lines = (EXAMPLE / 'example_det.py').read_text().splitlines()
    assert len(lines) <= 40


def test_factory_entry_points_and_shadowing(config, plugin_path, caplog):
    (plugin_path / 'other_plugins.py').write_text(
        'from maisac_ros.detectors.cfar import CACFAR\n'
        'def make(config, scale=1.0):\n'
        '    assert config is not None\n'
        '    return CACFAR(pfa=1e-2 * scale)\n'
        'def broken(config):\n'
        '    return 42\n'
    )
    _fake_dist(
        plugin_path,
        'other_plugins',
        {
            'scaled_ca': 'other_plugins:make',
            'broken': 'other_plugins:broken',
            'missing': 'no_such_module:Thing',
            'argmax': 'other_plugins:make',
            'ca_cfar': 'maisac_ros.detectors.cfar:CACFAR',
        },
    )  # as maisac_ros' own setup.py may declare
    with caplog.at_level('WARNING', logger='maisac_ros.detectors.registry'):
        factories = available_detectors()
    assert [r.getMessage() for r in caplog.records] == [
        'detector entry point argmax = other_plugins:make shadows a built-in: ignored'
    ]
    assert {'scaled_ca', 'broken', 'missing', 'peak_to_median'} <= set(factories)
    assert make_detector('scaled_ca', config, scale=0.5).pfa == pytest.approx(5e-3)
    assert type(make_detector('argmax', config)) is ArgmaxDetector  # built-in wins
    with pytest.raises(TypeError, match='not a maisac_ros.detectors.Detector'):
        make_detector('broken', config)
    with pytest.raises(ModuleNotFoundError):
        make_detector('missing', config)
    assert type(make_detector('ca_cfar', config)) is CACFAR  # others unaffected


def test_example_readme_commands_are_true(plugin_path):
    """Issue 18: the README's check command imported maisac_ros.detector_registry (gone) and it
    did not say that `maisac launch --detectors paper <yours>` runs the plug-in. Its `python -c`
    commands run here (with the example 'installed' as above) and print what the README says."""
    import re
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

"""Detector registry: built-ins, errors, and third-party entry points (faked dist-info)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.detectors.base import OUTCOMES, decide
from maisac_ros.detectors.cfar import CACFAR, GOCFAR, OSCFAR, ArgmaxDetector
from maisac_ros.detectors.paper import PaperDetector
from maisac_ros.detectors.registry import available_detectors, make_detector
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.surrogates import map_regions
from maisac_ros.resources import project_root
from tests.helpers.plugins import EXAMPLE, fake_dist, install_example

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


@pytest.fixture
def plugin_path(tmp_path, monkeypatch):
    """The example package 'installed' into tmp_path (module + dist-info from its pyproject)."""
    install_example(tmp_path)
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


def test_the_example_is_what_its_readme_says(plugin_path):
    """The example's README: a plug-in detector must not use the scenario's true or dummy bins,
    its `parameters` declare what it takes; the project README and docs/record_replay.md count its
    node's lines."""
    import inspect
    import re

    from example_det import PeakToMedianDetector

    from maisac_ros.detectors.base import Detector

    assert issubclass(PeakToMedianDetector, Detector)
    taken = list(inspect.signature(PeakToMedianDetector.__init__).parameters)[1:]
    assert taken == [p.name for p in PeakToMedianDetector.parameters] == ['ratio_db']
    source = (EXAMPLE / 'example_det.py').read_text()
    assert not re.search(r'true_(bin|index)|dummy_(bin|index)|scenario', source)  # knows no bin
    node = (EXAMPLE / 'peak_to_median_node.py').read_text().splitlines()
    said = re.search(r'with a (\d+)-line node', (project_root() / 'README.md').read_text())
    assert said and int(said.group(1)) == len(node)
    said = re.search(
        r'peak_to_median_node.py` \((\d+) lines\)', (project_root() / 'docs' / 'record_replay.md').read_text()
    )
    assert said and int(said.group(1)) == len(node)


def test_factory_entry_points_and_shadowing(config, plugin_path, caplog):
    (plugin_path / 'other_plugins.py').write_text(
        'from maisac_ros.detectors.cfar import CACFAR\n'
        'def make(config, scale=1.0):\n'
        '    assert config is not None\n'
        '    return CACFAR(pfa=1e-2 * scale)\n'
        'def broken(config):\n'
        '    return 42\n'
    )
    fake_dist(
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

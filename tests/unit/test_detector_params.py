"""One syntax for detector parameters (issue 18): every detector declares its parameters
(`DetectorParam`: name, default, range), and every value is checked against them wherever it is
given - the league's ``--param <detector>.<param>=V``, `make_detector`, the Eve node's own
parameters and ``detector_params`` - with one line naming the parameter and its range."""

from __future__ import annotations

import pytest

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from maisac_ros.detectors.params import DetectorParam, check_detector_params, signature_params
from maisac_ros.detectors.registry import detector_parameters, make_detector
from maisac_ros.errors import MaisacInputError


def test_every_builtin_declares_its_parameters():
    assert [p.name for p in detector_parameters('paper')] == ['beta_th']
    assert [p.name for p in detector_parameters('ca_cfar')] == ['guard', 'training', 'pfa']
    assert [p.name for p in detector_parameters('os_cfar')] == ['guard', 'training', 'pfa', 'rank_fraction']
    assert [p.name for p in detector_parameters('go_cfar')] == ['guard', 'training', 'pfa', 'split']
    assert detector_parameters('argmax') == ()
    with pytest.raises(MaisacInputError, match='detector: must be one of'):
        detector_parameters('nope')


@pytest.mark.parametrize(
    ('name', 'params', 'message'),
    [
        ('ca_cfar', {'pfa': 1.5}, 'ca_cfar.pfa: must be a number in (0, 1) (got 1.5)'),
        ('ca_cfar', {'pfa': 0}, 'ca_cfar.pfa: must be a number in (0, 1) (got 0)'),
        ('ca_cfar', {'pfaa': 0.1}, 'ca_cfar.pfaa: must be a parameter of the ca_cfar detector (guard, training, pfa)'),
        ('ca_cfar', {'guard': [1]}, 'ca_cfar.guard: must be two integers >= 0, e.g. [1, 1] (got [1])'),
        ('ca_cfar', {'guard': [1, -1]}, 'ca_cfar.guard: must be two integers >= 0'),
        ('os_cfar', {'rank_fraction': 0.0}, 'os_cfar.rank_fraction: must be a number in (0, 1] (got 0.0)'),
        ('go_cfar', {'split': 'x'}, "go_cfar.split: must be one of delay|both (got 'x')"),
        ('paper', {'beta_th': -1}, 'paper.beta_th: must be a number > 0 (got -1)'),
        ('paper', {'beta_th': 'a'}, "paper.beta_th: must be a number > 0 (got 'a')"),
        ('argmax', {'x': 1}, 'argmax.x: must be a parameter of the argmax detector (none)'),
    ],
)
def test_a_bad_value_is_one_line_naming_the_parameter(name, params, message):
    with pytest.raises(MaisacInputError) as info:
        make_detector(name, load_config(), **params)
    assert str(info.value).startswith(message), str(info.value)


def test_good_values_are_converted_and_reach_the_detector():
    det = make_detector('ca_cfar', load_config(), pfa=1e-3, guard=[0, 1])
    assert det.pfa == 1e-3 and det.guard == (0, 1)
    assert make_detector('paper', load_config(), beta_th=3).beta_th == 3.0
    assert check_detector_params('os_cfar', detector_parameters('os_cfar'), {'rank_fraction': 1}, 'eve_os') == {
        'rank_fraction': 1.0
    }


def test_a_plugin_without_declarations_gets_them_from_its_signature():
    class Mine:
        def __init__(self, ratio_db: float = 10.0, n: int = 3, mode: str = 'a', win=(1, 2)):
            pass

    declared = {p.name: p for p in signature_params(Mine.__init__, skip=1)}
    assert {n: p.kind for n, p in declared.items()} == {'ratio_db': 'number', 'n': 'integer', 'mode': 'text',
                                                         'win': 'pair'}  # fmt: skip
    assert declared['ratio_db'].validate(8, 'x.ratio_db') == 8.0
    with pytest.raises(MaisacInputError, match=r'x.n: must be an integer \(got 2.5\)'):
        declared['n'].validate(2.5, 'x.n')
    with pytest.raises(ValueError):
        DetectorParam('p', 'float', 1.0, 'no such kind')


def test_the_league_checks_each_param_against_the_declaration(capsys, tmp_path):
    from maisac_ros.resources import project_root

    bag = project_root() / 'tests' / 'data' / 'bag_before_run_id.mcap'
    assert main(['league', str(bag), '-o', str(tmp_path / 'l'), '--param', 'ca_cfar.pfa=2']) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == 'maisac league: error: ca_cfar.pfa: must be a number in (0, 1) (got 2)'
    assert not (tmp_path / 'l').exists()

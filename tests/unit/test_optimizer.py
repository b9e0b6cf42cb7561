"""The stage-wise AO: feasibility of saved designs, monotone stages, the accept rule, schemes."""

import itertools

import numpy as np
import pytest

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from maisac_ros.model.design import initial_design
from maisac_ros.optim.beam import beamspace
from maisac_ros.optim.optimizer import optimize
from maisac_ros.optim.stages import better
from tests.helpers.feasible import assert_feasible_from_file

# a reduced budget keeps the suite fast; the stage logic is the same as with Table I's budgets
SMALL = {
    'optimizer.stage_iterations': {'mws': 2, 'hc': 2, 'edd': 1, 'bcp': 1},
    'optimizer.random_starts': 1,
    'optimizer.beam.powell_maxiter': 4,
}


def small_config(**extra):
    return load_config(overrides={**SMALL, **extra})


@pytest.mark.parametrize('scheme', ['proposed', 'b2', 'b3'])
def test_optimize_writes_feasible_designs(tmp_path, scheme):
    config = small_config()
    out = tmp_path / f'{scheme}.npz'
    overrides = [
        '--set=optimizer.stage_iterations={mws: 2, hc: 2, edd: 1, bcp: 1}',
        '--set=optimizer.random_starts=1',
        '--set=optimizer.beam.powell_maxiter=4',
    ]
    assert main(overrides + ['optimize', '--scheme', scheme, '--rho', '0.5', '-o', str(out), '--quiet']) == 0
    d = assert_feasible_from_file(out, config)
    assert d.scheme == scheme and d.metrics['feasible'] and d.config_sha256 == config.sha256
    if scheme == 'b3':  # positions fixed at the initialisation
        init = initial_design(config, 0.5, config.optimizer.seed)
        np.testing.assert_array_equal(d.p_tx, init.p_tx)
        np.testing.assert_array_equal(d.p_rx, init.p_rx)


def test_each_stage_never_lowers_its_objective_and_hard_stages_stay_feasible():
    # two iterations of every stage, so that each stage's history has a step to compare
    config = small_config(**{'optimizer.stage_iterations': {'mws': 2, 'hc': 2, 'edd': 2, 'bcp': 2}})
    d = optimize(config, 'proposed', 0.5)
    history = d.metrics['history']
    stages = [stage for stage, _ in itertools.groupby(history, key=lambda h: h['stage'])]
    assert stages == ['mws', 'hc', 'edd', 'bcp'], stages
    for (stage, _start), rows in itertools.groupby(history, key=lambda h: (h['stage'], h['start'])):
        rows = list(rows)
        assert len(rows) == 2, (stage, rows)
        search = [h['search'] for h in rows]
        assert all(b >= a - 1e-12 for a, b in itertools.pairwise(search)), (stage, search)
        if stage != 'mws':  # the hard stages start feasible (MWS made it so) and stay feasible
            assert all(h['feasible'] for h in rows), stage
            phi = [h['objective'] for h in rows]
            assert all(b >= a - 1e-12 for a, b in itertools.pairwise(phi)), (stage, phi)
    assert d.metrics['feasible']


def test_accept_rule_is_feasibility_first():
    # feasible incumbent: only feasible, strictly better candidates
    np.testing.assert_array_equal(
        better(np.array([2.0, 0.5, 3.0]), np.array([0.0, 0.0, 0.1]), 1.0, 0.0), [True, False, False]
    )
    # infeasible incumbent: any feasible candidate, or a smaller violation
    np.testing.assert_array_equal(
        better(np.array([-5.0, 9.0, 9.0]), np.array([0.0, 0.2, 0.6]), 1.0, 0.5), [True, True, False]
    )


def test_beamspace_is_orthonormal_and_spans_the_matched_directions():
    config = load_config()
    d = initial_design(config, 0.5, 1)
    basis = beamspace(d.p_tx, config, np.random.default_rng(0))
    assert basis.shape == (config.scenario.n_tx, config.optimizer.n_b)
    np.testing.assert_allclose(basis.conj().T @ basis, np.eye(config.optimizer.n_b), atol=1e-12)
    # the initial matched beamformer lies in span(B): projecting it loses nothing
    np.testing.assert_allclose(basis @ (basis.conj().T @ d.w), d.w, atol=1e-12)


def test_b1_is_the_shared_initialisation():
    config = small_config()
    b1 = optimize(config, 'b1', 0.4, seed=5)
    init = initial_design(config, 0.4, 5)
    np.testing.assert_array_equal(b1.w, init.w)
    np.testing.assert_array_equal(b1.p_tx, init.p_tx)
    np.testing.assert_allclose(np.sum(np.abs(b1.w) ** 2), config.scenario.p_max - config.scenario.p_sen)


def test_optimize_is_reproducible_for_a_seed():
    config = small_config()
    a, b = optimize(config, 'proposed', 0.5, seed=3), optimize(config, 'proposed', 0.5, seed=3)
    np.testing.assert_array_equal(a.w, b.w)
    np.testing.assert_array_equal(a.p_tx, b.p_tx)


def test_bad_scheme_is_a_one_line_error(capsys):
    assert main(['optimize', '--scheme', 'b9', '--rho', '0.5', '-o', '/tmp/x.npz', '--quiet']) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and '--scheme' in err and 'proposed|b1|b2|b3' in err

"""Batched / incremental objective evaluation against per-candidate full recomputation."""

from dataclasses import fields

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.design import analyse, initial_design
from maisac_ros.model.geometry import feasible
from maisac_ros.optim.evaluator import TX, Evaluator, Moves
from maisac_ros.optim.positions import all_moves
from maisac_ros.optim.stages import make_state, stage_spec

MODES = [
    {},
    {'scenario.signals_before_cpi': 'zero'},
    {'scenario.echo_tx_state': 'tx'},
    {
        'scenario.echo_tx_state': 'tx',
        'scenario.signals_before_cpi': 'zero',
        'scenario.rho_si': 0.2,
        'scenario.ul_power': [1e-2, 2e-2],
    },
]


def dynamic_design(overrides, seed=3):
    """A random W on a gently moving trajectory, so every pulse differs."""
    cfg = load_config(overrides=overrides)
    d = initial_design(cfg, 0.5, seed)
    rng = np.random.default_rng(seed)
    p_tx = d.p_tx + np.cumsum(rng.uniform(-1e-3, 1e-3, d.p_tx.shape) * [1, 1, 0], axis=0)
    p_rx = d.p_rx + np.cumsum(rng.uniform(-1e-3, 1e-3, d.p_rx.shape) * [1, 1, 0], axis=0)
    w = d.w * np.exp(1j * rng.uniform(0, 2 * np.pi, d.w.shape))
    return cfg, d.code, w, p_tx, p_rx


def apply_move(p_tx, p_rx, moves: Moves, i):
    # written out here (not Moves.apply) so the test does not trust the code under test
    p_tx, p_rx = p_tx.copy(), p_rx.copy()
    (p_tx if moves.array[i] == TX else p_rx)[moves.pulse[i], moves.antenna[i]] = moves.position[i]
    return p_tx, p_rx


def assert_surrogates_close(got, want, index=None):
    for f in fields(want):
        g = np.asarray(getattr(got, f.name))
        if index is not None:
            g = g[index]
        np.testing.assert_allclose(g, getattr(want, f.name), rtol=1e-8, atol=1e-12, err_msg=f.name)


@pytest.mark.parametrize('receiver', ['matched', 'aware'])
@pytest.mark.parametrize('overrides', MODES)
def test_incremental_sweep_equals_full_recomputation_per_candidate(overrides, receiver):
    cfg, code, w, p_tx, p_rx = dynamic_design({**overrides, 'sensing.bs_receiver': receiver})
    ev = Evaluator(cfg, code, 0.5)
    state = make_state(ev, stage_spec('hc'), w, p_tx, p_rx)
    moves = all_moves(state, 0.004)
    assert len(moves) == 4 * cfg.scenario.n_pulses * (cfg.scenario.n_tx + cfg.scenario.n_rx)
    batch = ev.sweep(state.pc, w, p_tx, p_rx, moves)
    full = ev.sweep(state.pc, w, p_tx, p_rx, moves, incremental=False)
    kernel = DDKernel.build(code, cfg.scenario)
    rng = np.random.default_rng(0)
    for i in rng.choice(len(moves), 25, replace=False):
        # independent: the candidate's whole trajectory through design.analyse
        ref = analyse(w, *apply_move(p_tx, p_rx, moves, i), cfg, kernel).surrogates
        assert_surrogates_close(batch, ref, i)
        assert_surrogates_close(full, ref, i)


@pytest.mark.parametrize('receiver', ['matched', 'aware'])
def test_single_design_surrogates_equal_analyse(receiver):
    cfg, code, w, p_tx, p_rx = dynamic_design({'sensing.bs_receiver': receiver})
    ev = Evaluator(cfg, code, 0.5)
    ref = analyse(w, p_tx, p_rx, cfg, DDKernel.build(code, cfg.scenario))
    assert_surrogates_close(ev.surrogates(ev.channels(p_tx, p_rx), w), ref.surrogates)
    np.testing.assert_allclose(ev.analyse(ev.channels(p_tx, p_rx), w).eve_maps, ref.eve_maps, rtol=1e-12)


def test_move_feasibility_matches_the_full_constraint_check():
    cfg = load_config()
    d = initial_design(cfg, 0.3, 11)
    ev = Evaluator(cfg, d.code, 0.3)
    state = make_state(ev, stage_spec('hc'), d.w, d.p_tx, d.p_rx)
    for step in (0.006, 0.013):  # 13 mm > Delta = 12 mm: every move breaks (1b)/(1c)
        moves = all_moves(state, step)
        got = ev.move_feasible(d.p_tx, d.p_rx, moves)
        want = np.array(
            [feasible(*apply_move(d.p_tx, d.p_rx, moves, i), ev.regions, cfg.geometry) for i in range(len(moves))]
        )
        np.testing.assert_array_equal(got, want)
        assert want.any() == (step < cfg.geometry.max_step_tx_m)

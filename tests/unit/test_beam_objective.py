"""The beam block's fast objective (`optim.beam_objective`) against `Evaluator.surrogates`, and the
beam block against scipy's Powell run straightforwardly on that objective: the same numbers and the
same design, to the last bit."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
from scipy.optimize import minimize

from maisac_ros.config import load_config
from maisac_ros.model.design import initial_design
from maisac_ros.model.surrogates import Surrogates
from maisac_ros.optim.beam import _power_limit, beam_update, beamspace
from maisac_ros.optim.beam_objective import BeamObjective
from maisac_ros.optim.evaluator import Evaluator
from maisac_ros.optim.stages import State, better, make_state, score, stage_spec
from tests.helpers.designs import THREE_DL_USERS, beams_around, every_stage_spec

LAZY = [f.name for f in fields(Surrogates)]


def _setup(receiver: str = 'matched', **overrides):
    config = load_config(overrides={'sensing.bs_receiver': receiver, **overrides})
    design = initial_design(config, 0.5, 42)
    ev = Evaluator(config, design.code, 0.5)
    return config, design, ev, ev.channels(design.p_tx, design.p_rx)


@pytest.mark.parametrize('receiver', ['matched', 'aware'])
def test_every_surrogate_equals_the_evaluators_to_the_last_bit(receiver):
    _, design, ev, pc = _setup(receiver)
    objective = BeamObjective(ev, pc)
    for w in beams_around(design.w, np.random.default_rng(5), 12):
        want = ev.surrogates(pc, w)
        got = objective.point(w)
        for name in LAZY:
            np.testing.assert_array_equal(np.asarray(getattr(got, name)), np.asarray(getattr(want, name)), err_msg=name)


@pytest.mark.parametrize('receiver', ['matched', 'aware'])
def test_every_surrogate_equals_the_evaluators_with_three_dl_users(receiver):
    """Sums over K_dl of three terms, where the order of the additions shows (in the DL SINR)."""
    _, design, ev, pc = _setup(receiver, **THREE_DL_USERS)
    assert design.w.shape[-1] == 3
    objective = BeamObjective(ev, pc)
    for w in beams_around(design.w, np.random.default_rng(7), 12):
        want = ev.surrogates(pc, w)
        got = objective.point(w)
        for name in LAZY:
            np.testing.assert_array_equal(np.asarray(getattr(got, name)), np.asarray(getattr(want, name)), err_msg=name)


def test_every_stages_score_equals_the_evaluators_in_any_order_of_reading():
    config, design, ev, pc = _setup()
    objective = BeamObjective(ev, pc)
    specs = every_stage_spec(ev.surrogates(pc, design.w), config)
    for w in beams_around(design.w, np.random.default_rng(6), 8):
        want = ev.surrogates(pc, w)
        for spec in specs:
            got = score(spec, objective.point(w), config)  # type: ignore[arg-type]  # a BeamPoint has every field score reads
            for a, b in zip(got, score(spec, want, config), strict=True):
                assert float(a) == float(b), spec.name


def test_it_applies_only_where_it_gives_the_evaluators_numbers():
    _, _, ev, pc = _setup()
    assert BeamObjective.applies(ev, pc)
    _, _, ev_zero, pc_zero = _setup(**{'scenario.signals_before_cpi': 'zero'})
    assert not BeamObjective.applies(ev_zero, pc_zero)  # Eve's floor varies over the delays there
    with pytest.raises(ValueError):
        BeamObjective(ev_zero, pc_zero)


def _straightforward_beam_update(ev, spec, state, rng):
    """The beam block as it was written first: scipy's Powell on `Evaluator.surrogates`, every call
    evaluated, the best accepted iterate kept."""
    config = ev.config
    basis = beamspace(state.p_tx, config, rng)
    c0 = basis.conj().T @ state.w
    x0 = np.concatenate([c0.real.ravel(), c0.imag.ravel()])
    best, calls = state, 0

    def f(x):
        nonlocal best, calls
        calls += 1
        half = x.size // 2
        w = _power_limit(basis @ (x[:half] + 1j * x[half:]).reshape(basis.shape[1], config.scenario.k_dl), config)
        sur = ev.surrogates(state.pc, w)
        phi, search, viol = score(spec, sur, config)
        if better(search, viol, best.search, best.violation):
            best = State(w, state.p_tx, state.p_rx, state.pc, sur, float(phi), float(search), float(viol))
        return -float(search)

    minimize(f, x0, method='Powell', options={'maxiter': config.optimizer.powell_maxiter, 'xtol': 1e-3})
    return best, calls


@pytest.mark.parametrize(('stage', 'receiver'), [('mws', 'matched'), ('edd', 'matched'), ('hc', 'aware')])
def test_the_beam_block_finds_the_design_scipys_powell_finds_on_the_evaluator(stage, receiver):
    _, design, ev, pc = _setup(receiver, **{'optimizer.beam.powell_maxiter': 3})
    spec = stage_spec(stage)
    state = make_state(ev, spec, design.w, design.p_tx, design.p_rx, pc)
    new, n_new = beam_update(ev, spec, state, np.random.default_rng(11))
    old, n_old = _straightforward_beam_update(ev, spec, state, np.random.default_rng(11))
    assert new is not state and n_new == n_old > 100
    np.testing.assert_array_equal(new.w, old.w)
    assert (new.phi, new.search, new.violation) == (old.phi, old.search, old.violation)
    for name in LAZY:
        np.testing.assert_array_equal(getattr(new.surrogates, name), getattr(old.surrogates, name), err_msg=name)


def test_the_accept_rule_decides_one_candidate_as_it_decides_a_batch():
    """`better`'s scalar path (the beam block's) against its array path, on ties and near-ties too."""
    rng = np.random.default_rng(3)
    base = [(1.0, 0.0), (-2.5, 0.0), (0.0, 0.0), (3.0, 0.7), (-1.0, 1e-9)]
    for search_0, viol_0 in base:
        tie = search_0 + 1e-12 * max(abs(search_0), 1e-12)
        search = np.concatenate([rng.normal(search_0, 1.0, 200), [search_0, tie, np.nextafter(tie, np.inf)]])
        viol = np.concatenate([np.where(rng.random(200) < 0.5, 0.0, rng.random(200)), [0.0, 0.0, 0.0]])
        viol[-6:-3] = [viol_0, viol_0 * (1 - 1e-12), np.nextafter(viol_0 * (1 - 1e-12), 0)]
        batch = better(search, viol, search_0, viol_0)
        one = [better(s, v, search_0, viol_0) for s, v in zip(search, viol, strict=True)]
        one_0d = [better(np.asarray(s), np.asarray(v), search_0, viol_0) for s, v in zip(search, viol, strict=True)]
        np.testing.assert_array_equal(batch, one)
        np.testing.assert_array_equal(batch, one_0d)
        assert batch.any() and not batch.all()

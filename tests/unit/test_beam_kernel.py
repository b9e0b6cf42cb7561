"""The beam block's compiled objective (`optim.beam_kernel`, ``optimizer.beam.evaluation: compiled``)
against `Evaluator.surrogates` (every field and every stage's score to rounding), and the beam block
on it against scipy's Powell run straightforwardly on the same objective (the same design, bit for bit)."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest
from scipy.optimize import minimize

from maisac_ros.config import load_config
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.design import design_report, initial_design
from maisac_ros.model.surrogates import Surrogates
from maisac_ros.optim.beam import _power_limit, beam_update, beamspace
from maisac_ros.optim.beam_kernel import _EVE_ROWS, _SCALARS, CompiledBeamObjective, CompiledPoint
from maisac_ros.optim.beam_objective import BeamObjective
from maisac_ros.optim.evaluator import Evaluator
from maisac_ros.optim.optimizer import optimize
from maisac_ros.optim.stages import State, better, make_state, score, stage_spec
from tests.helpers.designs import THREE_DL_USERS, beams_around, every_stage_spec

FIELDS = [f.name for f in fields(Surrogates)]


def _setup(receiver: str = 'matched', **overrides):
    settings = {'sensing.bs_receiver': receiver, 'optimizer.beam.evaluation': 'compiled', **overrides}
    config = load_config(overrides=settings)
    design = initial_design(config, 0.5, 42)
    ev = Evaluator(config, design.code, 0.5)
    pc = ev.channels(design.p_tx, design.p_rx)
    return config, design, ev, pc, CompiledBeamObjective(BeamObjective(ev, pc))


def _assert_close(got, want, name: str) -> None:
    """Rounding's distance: 1e-12 of the field's largest magnitude (a difference of two surrogates,
    Psi_E or a Delta, loses the digits its terms share)."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape, name
    scale = max(float(np.max(np.abs(want), initial=0.0)), 1e-300)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * scale, err_msg=name)


@pytest.mark.parametrize('overrides', [{}, THREE_DL_USERS], ids=['two DL users', 'three DL users'])
@pytest.mark.parametrize('receiver', ['matched', 'aware'])
def test_every_surrogate_equals_the_evaluators_to_rounding(receiver, overrides):
    _, design, ev, pc, objective = _setup(receiver, **overrides)
    for w in beams_around(design.w, np.random.default_rng(5), 12):
        want, got = ev.surrogates(pc, w), objective.point(w)
        for name in FIELDS:
            _assert_close(getattr(got, name), getattr(want, name), name)


def test_a_point_carries_every_surrogate_in_its_layout():
    """The kernel's scalars and Eve's rows land on the fields of their names (`CompiledPoint.of`)."""
    assert sorted(CompiledPoint._fields) == sorted(FIELDS)
    scalars, eve = np.arange(len(_SCALARS), dtype=float), np.arange(len(_EVE_ROWS) * 3, dtype=float).reshape(-1, 3)
    point = CompiledPoint.of(scalars, eve, np.zeros((2, 2)))
    for i, name in enumerate(_SCALARS):
        assert getattr(point, name) == i, name
    for i, name in enumerate(_EVE_ROWS):
        np.testing.assert_array_equal(getattr(point, name), eve[i], err_msg=name)


def test_every_stages_score_equals_the_evaluators_to_rounding():
    config, design, ev, pc, objective = _setup()
    specs = every_stage_spec(ev.surrogates(pc, design.w), config)
    for w in beams_around(design.w, np.random.default_rng(6), 8):
        want = ev.surrogates(pc, w)
        for spec in specs:
            got = score(spec, objective.point(w), config)  # type: ignore[arg-type]  # a CompiledPoint has every field
            for a, b in zip(got, score(spec, want, config), strict=True):
                _assert_close(a, b, spec.name)


def test_a_beam_point_is_the_point_of_its_power_limited_beamformer():
    config, design, _, _, objective = _setup()
    basis = beamspace(design.p_tx, config, np.random.default_rng(3))
    c0 = basis.conj().T @ design.w
    budget = config.scenario.beam_budget
    for gain in (0.5, 1.0, 3.0):  # below, at and above the power budget
        x = gain * np.concatenate([c0.real.ravel(), c0.imag.ravel()])
        half = x.size // 2
        w_numpy = _power_limit(basis @ (x[:half] + 1j * x[half:]).reshape(basis.shape[1], -1), config)
        w, point = objective.beam_point(x, basis, budget)
        np.testing.assert_allclose(w, w_numpy, rtol=1e-13, atol=1e-15)
        assert np.sum(np.abs(w) ** 2) <= budget * (1 + 1e-12)
        want = objective.point(w_numpy)
        for name in FIELDS:
            _assert_close(getattr(point, name), getattr(want, name), name)


def _straightforward_beam_update(objective, config, spec, state, rng):
    """scipy's Powell on the compiled objective, every call evaluated, the best accepted iterate kept."""
    basis = beamspace(state.p_tx, config, rng)
    c0 = basis.conj().T @ state.w
    x0 = np.concatenate([c0.real.ravel(), c0.imag.ravel()])
    best, calls = (state.w, state.phi, state.search, state.violation), 0

    def f(x):
        nonlocal best, calls
        calls += 1
        w, point = objective.beam_point(x, basis, config.scenario.beam_budget)
        phi, search, viol = score(spec, point, config)
        if better(search, viol, best[2], best[3]):
            best = (w, float(phi), float(search), float(viol))
        return -float(search)

    minimize(f, x0, method='Powell', options={'maxiter': config.optimizer.powell_maxiter, 'xtol': 1e-3})
    return best, calls


@pytest.mark.parametrize(('stage', 'receiver'), [('mws', 'matched'), ('edd', 'matched'), ('hc', 'aware')])
def test_the_beam_block_finds_the_design_scipys_powell_finds_on_the_compiled_objective(stage, receiver):
    config, design, ev, pc, objective = _setup(receiver, **{'optimizer.beam.powell_maxiter': 3})
    spec = stage_spec(stage)
    state = make_state(ev, spec, design.w, design.p_tx, design.p_rx, pc)
    new, n_new = beam_update(ev, spec, state, np.random.default_rng(11))
    rng = np.random.default_rng(11)
    (w, phi, search, viol), n_old = _straightforward_beam_update(objective, config, spec, state, rng)
    assert isinstance(new, State) and new is not state and n_new == n_old > 100
    np.testing.assert_array_equal(new.w, w)
    assert (new.phi, new.search, new.violation) == (phi, search, viol)
    assert better(new.search, new.violation, state.search, state.violation)
    # the state's surrogates are the evaluator's own of the chosen W
    want = ev.surrogates(pc, new.w)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(new.surrogates, name), getattr(want, name), err_msg=name)


def test_the_compiled_evaluation_is_hashed_only_when_chosen():
    """'numpy' (the default) keeps every earlier design's config hash; 'compiled' finds other designs."""
    default = load_config()
    assert default.optimizer.beam_evaluation == 'numpy'
    assert load_config(overrides={'optimizer.beam.evaluation': 'numpy'}).sha256 == default.sha256
    compiled = load_config(overrides={'optimizer.beam.evaluation': 'compiled'})
    assert compiled.sha256 != default.sha256
    assert compiled.problem_sha256 == default.problem_sha256


def test_a_compiled_design_carries_its_config_and_its_own_metrics():
    """`optimize` end to end with the compiled beam points (short budgets): the design names the
    compiled config, its metrics are `design_report`'s of its W and trajectories, and the beam
    block improved on the initialisation's stage objective."""
    short = {
        'optimizer.beam.evaluation': 'compiled',
        'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 0, 'bcp': 0},
        'optimizer.beam.powell_maxiter': 4,
        'optimizer.random_starts': 1,
    }
    config = load_config(overrides=short)
    design = optimize(config, 'proposed', 0.5, 42)
    assert design.config_sha256 == config.sha256 != load_config().sha256
    report = design_report(design, config)
    for key in ('psi_eve', 'sinr_bs_true', 'feasible', 'delta_dom'):
        assert design.metrics[key] == report[key], key
    init = initial_design(config, 0.5, 42)
    assert design.metrics['psi_eve'] > design_report(init, config)['psi_eve']


def test_compiled_without_numba_is_refused_by_the_config(monkeypatch):
    """A ROS install without numba hears it when the config is read, in one line, not mid-design."""
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, 'find_spec', lambda name, *a: None if name == 'numba' else find_spec(name, *a))
    with pytest.raises(MaisacInputError) as info:
        load_config(overrides={'optimizer.beam.evaluation': 'compiled'})
    assert info.value.field == 'optimizer.beam.evaluation'
    assert 'numba' in str(info.value) and '\n' not in str(info.value)
    assert load_config().optimizer.beam_evaluation == 'numpy'  # the default needs no numba

"""The gradient design method: its stage objective's gradient against finite differences, the
projected L-BFGS against scipy's L-BFGS-B, feasible designs from the CLI, the accept rule, the
warm replan and its fallback, and the config keys."""

from dataclasses import fields, replace

import numpy as np
import pytest
from scipy.optimize import minimize

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.design import analyse, design_report, initial_design
from maisac_ros.model.geometry import regions_for
from maisac_ros.model.scene import SceneMotion
from maisac_ros.optim.gradient_method import (
    DesignProblem,
    GradientSettings,
    StageObjective,
    first_pass,
    replan,
    solve_stage,
)
from maisac_ros.optim.lbfgs import minimize_box
from maisac_ros.optim.optimizer import optimize
from maisac_ros.optim.smooth_surrogates import Smoothing, SurrogateModel
from maisac_ros.optim.stages import better, preserve_floors, stage_spec
from maisac_ros.optim.warm import WarmBudget, WarmReplanner
from maisac_ros.resources import project_root
from maisac_ros.storage.design_file import load_design
from tests.helpers.feasible import assert_feasible

GRADIENT = {'optimizer.method': 'gradient'}
# reduced budgets keep the suite fast; the stage logic is the same as with the shipped ones
SMALL = {
    **GRADIENT,
    'optimizer.random_starts': 1,
    'optimizer.gradient.iterations': {'mws': 25, 'hc': 10, 'edd': 10, 'bcp': 10},
}


@pytest.fixture(scope='module')
def designed():
    """A gradient design (shipped budgets) - the start of the replan tests."""
    config = load_config(overrides=GRADIENT)
    return config, optimize(config, 'proposed', 0.5)


def moving_start(config, seed=3, power=1.3):
    """A trajectory near its step and spacing limits and a W beyond the power budget, so every
    penalty and the power rescaling are active."""
    d = initial_design(config, 0.5, seed)
    rng = np.random.default_rng(seed)
    step = config.geometry.max_step_tx_m
    p_tx = d.p_tx + np.cumsum(rng.uniform(-0.55, 0.55, d.p_tx.shape) * step * [1, 1, 0], axis=0) * 0.9
    p_rx = d.p_rx + np.cumsum(rng.uniform(-0.4, 0.4, d.p_rx.shape) * step * [1, 1, 0], axis=0) * 0.9
    regions = regions_for(0.5, config.geometry)
    for p, reg in ((p_tx, regions.tx), (p_rx, regions.rx)):
        p[..., 0] = np.clip(p[..., 0], reg.x_lo, reg.x_hi)
        p[..., 1] = np.clip(p[..., 1], reg.y_lo, reg.y_hi)
    return d.w * power * np.exp(1j * rng.uniform(0, 1, d.w.shape)), p_tx, p_rx


@pytest.mark.parametrize(
    'stage, move, power, receiver',
    [
        ('mws', True, 1.3, 'matched'),
        ('bcp', True, 0.7, 'matched'),
        ('b3', False, 1.3, 'matched'),
        ('b2', True, 0.7, 'matched'),
        ('hc', True, 1.3, 'aware'),  # the BS's reference moves with P_t (sensing.bs_receiver: aware)
        ('b2', True, 0.7, 'aware'),
    ],
)
def test_stage_objective_gradient_matches_finite_differences(stage, move, power, receiver):
    config = load_config(overrides={**GRADIENT, 'sensing.bs_receiver': receiver})
    w, p_tx, p_rx = moving_start(config, power=power)
    problem = DesignProblem(config, initial_design(config, 0.5, 3).code, 0.5)
    start = problem.point(stage_spec(stage), w, p_tx, p_rx)
    want = analyse(w, p_tx, p_rx, config, DDKernel.build(problem.code, config.scenario)).surrogates
    np.testing.assert_allclose(start.surrogates.sinr_bs_true, want.sinr_bs_true, rtol=1e-9)  # the receiver's map
    spec = (
        stage_spec('bcp', {k: v * 1.1 for k, v in preserve_floors(start.surrogates, config).items()})
        if stage == 'bcp'
        else stage_spec(stage)
    )
    objective = StageObjective(problem, spec, start, Smoothing(0.2, 12.0, 0.1), 1e-3, 1.0, move)
    x = problem.pack(w, p_tx, p_rx, move)
    objective(x)
    rng = np.random.default_rng(1)
    objective.lam = {k: rng.uniform(0, 2, np.shape(g)) for k, g in objective.terms.items()}  # AL terms active
    active = {k: int(np.sum(objective.lam[k] - 1.0 * g > 0)) for k, g in objective.terms.items()}
    assert active['scalar'] + active['dl'] > 0 and (not move or active['step0'] + active['space0'] > 0), active
    _, grad = objective(x)
    for _ in range(4):
        d = rng.standard_normal(x.size) * 0.01
        h = 1e-4
        fd = (objective(x + h * d)[0] - objective(x - h * d)[0]) / (2 * h)
        assert float(grad @ d) == pytest.approx(fd, rel=1e-5, abs=1e-7 * float(np.abs(grad) @ np.abs(d))), stage


def test_minimize_box_finds_the_bounded_minimum_scipy_finds():
    rng = np.random.default_rng(0)
    n = 40
    a = rng.standard_normal((n, n)) / np.sqrt(n)
    hess, b = a @ a.T + 0.05 * np.eye(n), rng.standard_normal(n)
    lo, hi = -0.3 * np.ones(n), 0.4 * np.ones(n)

    def fun(x):
        return 0.5 * x @ hess @ x - b @ x, hess @ x - b

    ours = minimize_box(fun, np.zeros(n), lo, hi, maxiter=500, gtol=1e-7)
    ref = minimize(
        fun,
        np.zeros(n),
        jac=True,
        method='L-BFGS-B',
        bounds=list(zip(lo, hi, strict=True)),
        options={'maxiter': 2000, 'ftol': 1e-15, 'gtol': 1e-12},
    )
    assert ours.converged
    np.testing.assert_allclose(ours.x, ref.x, atol=1e-6)
    assert np.any(ours.x == hi) and np.any(ours.x == lo)  # bounds active at the solution
    assert np.all((ours.x >= lo) & (ours.x <= hi))
    # the warm replan's line search (first trial from the last accepted step): the same minimum
    adaptive = minimize_box(fun, np.zeros(n), lo, hi, maxiter=500, gtol=1e-7, first_trial=0.05)
    assert adaptive.converged and 0 < adaptive.step <= 1
    np.testing.assert_allclose(adaptive.x, ref.x, atol=1e-6)


@pytest.mark.parametrize('scheme', ['proposed', 'b2', 'b3'])
def test_gradient_cli_writes_feasible_designs(tmp_path, scheme):
    out = tmp_path / f'{scheme}.npz'
    sets = [
        '--set=optimizer.method=gradient',
        '--set=optimizer.random_starts=1',
        '--set=optimizer.gradient.iterations={mws: 25, hc: 10, edd: 10, bcp: 10}',
    ]
    assert main(sets + ['optimize', '--scheme', scheme, '--rho', '0.5', '-o', str(out), '--quiet']) == 0
    config = load_config(overrides=SMALL)
    d = load_design(out, config)
    assert_feasible(d, config)
    assert d.scheme == scheme and d.metrics['feasible'] and d.metrics['method'] == 'gradient'
    assert d.config_sha256 == config.sha256
    init = initial_design(config, 0.5, config.optimizer.seed)
    if scheme == 'b3':  # positions fixed at the initialisation
        np.testing.assert_array_equal(d.p_tx, init.p_tx)
        np.testing.assert_array_equal(d.p_rx, init.p_rx)
    else:
        assert not np.array_equal(d.p_tx, init.p_tx)


def test_each_stage_returns_a_better_point_than_its_start_under_the_accept_rule():
    """From benchmark 1 (infeasible), each stage's 15 iterations find a point the accept rule
    prefers to the stage's start (strictly: a solver that returned its start fails), and what the
    stage reports of it is what the stage's objective gives that point afresh."""
    config = load_config(overrides=SMALL)
    init = initial_design(config, 0.5, 42)  # infeasible: SINR_BS 3.56 < 4
    problem = DesignProblem(config, init.code, 0.5)
    settings = GradientSettings.from_config(config)
    point = problem.point(stage_spec('mws'), init.w, init.p_tx, init.p_rx)
    assert problem.point(stage_spec('hc'), init.w, init.p_tx, init.p_rx).violation > 0
    for name in ('mws', 'hc', 'edd', 'bcp'):
        spec = stage_spec('bcp', preserve_floors(point.surrogates, config)) if name == 'bcp' else stage_spec(name)
        start = problem.point(spec, point.w, point.p_tx, point.p_rx)
        point, _ = solve_stage(problem, spec, start, settings, 15)
        assert better(point.search, point.violation, start.search, start.violation), (name, start.search, point.search)
        again = problem.point(spec, point.w, point.p_tx, point.p_rx)
        assert (float(again.search), float(again.violation)) == pytest.approx(
            (float(point.search), float(point.violation)), rel=1e-12, abs=1e-15
        ), name
        if name != 'mws':
            assert point.violation <= 0, name  # feasible from HC on (the start was)
    # the exact surrogates of the returned point are the evaluator's
    ref = analyse(point.w, point.p_tx, point.p_rx, config, DDKernel.build(init.code, config.scenario)).surrogates
    assert float(point.surrogates.psi_eve) == pytest.approx(float(ref.psi_eve), rel=1e-9)


def test_gradient_method_is_reproducible():
    config = load_config(overrides=SMALL)
    a, b = optimize(config, 'proposed', 0.5, seed=3), optimize(config, 'proposed', 0.5, seed=3)
    np.testing.assert_array_equal(a.w, b.w)
    np.testing.assert_array_equal(a.p_tx, b.p_tx)


def test_replan_is_feasible_in_each_moved_scene_and_carries_its_state(designed):
    config, design = designed
    sc = config.scenario
    motion = SceneMotion(
        np.array([0.0, 2.0, 0.0]),
        np.array([[0.5, 0.0, 0.0]] * sc.k_dl),
        np.zeros((sc.k_ul, 3)),
        np.zeros(3),
        sc.n_pulses * sc.pri_s,
    )
    previous, state = design, None
    changed = 0
    for k in range(1, 6):
        config_k = motion.config_at(config, k)
        r = replan(previous, config_k, 'bcp', 4, state)
        assert r.design is not None, k
        assert_feasible(r.design, config_k)
        report = design_report(r.design, config_k)
        assert report['feasible']
        # the report on the replan's own exact surrogates (what WarmReplanner passes) is the same
        fast = design_report(r.design, config_k, surrogates=r.point.surrogates)
        assert fast['feasible'] and fast['violations'] == report['violations']
        np.testing.assert_allclose(fast['psi_eve'], report['psi_eve'], rtol=1e-9)
        np.testing.assert_allclose(fast['sinr_dl'], report['sinr_dl'], rtol=1e-9)
        assert r.state.pairs[0] and set(r.state.multipliers) >= {'scalar', 'dl', 'step0', 'space1'}
        assert 0 < r.state.step <= 1  # the last accepted line-search step, for the next CPI's first trial
        changed += not np.array_equal(r.design.p_tx, previous.p_tx)
        previous, state = r.design, r.state
    assert changed == 5


def test_warm_replanner_keeps_the_previous_design_when_no_point_is_feasible(designed):
    config, design = designed
    impossible = load_config(overrides={**GRADIENT, 'sensing.sinr_bs_min': 1e4})
    warm = WarmReplanner(config, 'proposed', 0.5, 42, WarmBudget(gradient_iterations=2))
    step = warm.next(design, impossible)
    assert not step.fresh and warm.fallbacks == 1 and step.reason
    np.testing.assert_array_equal(step.design.w, design.w)
    np.testing.assert_array_equal(step.design.p_tx, design.p_tx)
    assert not step.design.metrics['feasible']  # reported in the scene it was kept for
    ok = warm.next(design, config)
    assert ok.fresh and ok.design.metrics['feasible'] and warm.fallbacks == 1 and warm.replans == 2


def test_paper_method_is_the_default_and_unchanged_by_the_new_keys():
    config = load_config()
    assert config.optimizer.method == 'paper'
    tuned = load_config(overrides={'optimizer.gradient.rounds': 7})  # gradient keys: no effect on paper
    small = {
        'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 0, 'bcp': 0},
        'optimizer.random_starts': 1,
        'optimizer.beam.powell_maxiter': 2,
    }
    a = optimize(load_config(overrides=small), 'proposed', 0.5)
    b = optimize(
        replace(
            tuned,
            optimizer=replace(
                tuned.optimizer,
                stage_iterations=small['optimizer.stage_iterations'],
                random_starts=1,
                powell_maxiter=2,
            ),
        ),
        'proposed',
        0.5,
    )
    np.testing.assert_array_equal(a.w, b.w)
    assert a.metrics['method'] == 'paper'


@pytest.mark.parametrize(
    'setting, needle',
    [
        ('optimizer.method=newton', 'optimizer.method: must be one of paper|gradient'),
        ('optimizer.gradient.rounds=0', 'optimizer.gradient.rounds'),
        ('optimizer.gradient.peak_order=0.5', 'optimizer.gradient.peak_order'),
        ('optimizer.gradient.iterations={mws: 1}', 'optimizer.gradient.iterations.hc'),
    ],
)
def test_bad_gradient_settings_are_one_line_errors(capsys, setting, needle):
    assert main(['--set', setting, 'optimize', '--rho', '0.5', '-o', '/tmp/never.npz', '--quiet']) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0 and needle in err, err


def test_reproduce_runs_the_gradient_method(tmp_path):
    out = tmp_path / 'repro'
    sets = [
        '--set=optimizer.method=gradient',
        '--set=optimizer.random_starts=1',
        '--set=optimizer.gradient.iterations={mws: 25, hc: 10, edd: 10, bcp: 10}',
    ]
    assert main(sets + ['reproduce', 'fig2', '--out', str(out), '--jobs', '1', '--trials', '2', '--quiet']) == 0
    config = load_config(overrides=SMALL)
    designs = sorted(out.rglob('*.npz'))
    schemes = set()
    for path in designs:
        d = load_design(path, config)
        schemes.add(d.scheme)
        if d.scheme != 'b1':  # B1 is the initialisation, not designed
            assert d.metrics['method'] == 'gradient' and d.metrics['feasible'], path
    assert schemes == {'proposed', 'b1', 'b2', 'b3'}


def test_balanced_config_is_the_paper_scenario_with_the_gradient_method_and_edd_reweighted():
    balanced = load_config(project_root() / 'config' / 'gradient_balanced.yaml')
    paper = load_config()
    assert balanced.optimizer.method == 'gradient'
    changed = {k for k in paper.optimizer.weights if balanced.optimizer.weights[k] != paper.optimizer.weights[k]}
    assert changed == {'lambda_e_dom', 'lambda_e_thr', 'lambda_e_pk'}
    # everything else is paper.yaml's: with the optimizer section swapped back, the same config hash
    assert replace(balanced, optimizer=paper.optimizer).sha256 == paper.sha256


def _moved(config, k):
    sc = config.scenario
    motion = SceneMotion(
        np.array([0.0, 2.0, 0.0]), np.array([[0.5, 0.0, 0.0]] * sc.k_dl), np.zeros((sc.k_ul, 3)), np.zeros(3), 1.6e-3
    )
    return motion.config_at(config, k)


def test_constants_reused_from_the_last_cpi_are_a_fresh_builds(designed):
    """SurrogateModel.build(previous=) and DesignProblem(previous=) in a moved scene: every field as
    a build from nothing; with other map regions (another dummy bin) nothing of them is reused."""
    config, design = designed
    kernel = DDKernel.build(design.code, config.scenario)
    last = SurrogateModel.build(config, design.code, kernel)
    moved = _moved(config, 7)
    other = load_config(overrides={**GRADIENT, 'scenario.dummy_bin': [2, 1250.0]})
    for scene in (moved, other):
        reused = SurrogateModel.build(scene, design.code, kernel, previous=last)
        fresh = SurrogateModel.build(scene, design.code, kernel)
        assert reused.regions_key == fresh.regions_key
        for f in fields(SurrogateModel):
            if f.name != 'regions_key':
                np.testing.assert_array_equal(getattr(reused, f.name), getattr(fresh, f.name), err_msg=f.name)
    assert not np.array_equal(SurrogateModel.build(other, design.code, kernel, previous=last).int_dum, last.int_dum)
    problem = DesignProblem(config, design.code, 0.5, last)
    again = DesignProblem(moved, design.code, 0.5, SurrogateModel.build(moved, design.code, kernel), previous=problem)
    for move in (True, False):
        np.testing.assert_array_equal(again.bounds(move).lb, DesignProblem(moved, design.code, 0.5).bounds(move).lb)
    elsewhere = DesignProblem(config, design.code, 0.3, last, previous=problem)  # another rho: its own regions
    assert elsewhere.regions == regions_for(0.3, config.geometry) != problem.regions


@pytest.mark.parametrize(
    'stage, move, receiver', [('bcp', True, 'matched'), ('b3', False, 'matched'), ('bcp', True, 'aware')]
)
def test_a_warm_chains_first_pass_is_the_exact_start_and_the_first_evaluation(designed, stage, move, receiver):
    """first_pass: its exact surrogates are an exact forward's at the same point, its re-smoothed
    pass a smoothed forward's, and the stage's first evaluation that reuses it returns what
    evaluating from nothing returns (positions moved or not, the paper's or the aware BS receiver)."""
    config, design = designed
    moved = _moved(replace(config, sensing=replace(config.sensing, bs_receiver=receiver)), 3)
    problem = DesignProblem(moved, design.code, 0.5)
    settings = GradientSettings.from_config(moved)
    first = first_pass(problem, stage, design, settings, move)
    assert first is not None
    start = first.point
    assert first.psi_scale == max(abs(float(start.surrogates.psi_eve)), 1.0)
    exact = problem.evaluate(start.w, start.p_tx, start.p_rx).surrogates
    for f in fields(exact):
        np.testing.assert_array_equal(getattr(start.surrogates, f.name), getattr(exact, f.name), err_msg=f.name)
    np.testing.assert_allclose(start.w, design.w, rtol=1e-12, atol=1e-15)  # the packed start: the design
    spec = stage_spec(stage, preserve_floors(start.surrogates, moved)) if stage == 'bcp' else stage_spec(stage)
    smoothed = problem.evaluate(start.w, start.p_tx, start.p_rx, settings.smoothing(0, first.psi_scale))
    for f in fields(exact):  # the re-smoothed twin: a smoothed forward's numbers
        np.testing.assert_array_equal(getattr(first.tape.surrogates, f.name), getattr(smoothed.surrogates, f.name))
    args = (
        problem,
        spec,
        start,
        settings.smoothing(0, first.psi_scale),
        settings.margin,
        settings.replan_penalty,
        move,
    )
    primed, plain = StageObjective(*args), StageObjective(*args)
    primed.primed = (first.x, first.v, first.factor, start.w, start.p_tx, start.p_rx, first.tape)
    (f1, g1), (f0, g0) = primed(first.x.copy()), plain(first.x.copy())
    assert f1 == f0
    np.testing.assert_array_equal(g1, g0)
    assert primed.primed is None  # used once


def test_a_replan_with_the_last_cpis_problem_is_the_same_replan(designed):
    config, design = designed
    first = replan(design, _moved(config, 1), iterations=2)
    assert first.design is not None
    moved = _moved(config, 2)
    a = replan(first.design, moved, iterations=2, state=first.state, problem=first.problem)
    b = replan(first.design, moved, iterations=2, state=first.state)
    assert a.design is not None and b.design is not None and a.evaluations == b.evaluations
    for key in ('w', 'p_tx', 'p_rx'):
        np.testing.assert_array_equal(getattr(a.design, key), getattr(b.design, key))

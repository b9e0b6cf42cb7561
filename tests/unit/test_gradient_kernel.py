"""The compiled stage objective (``optimizer.gradient.evaluation: compiled``) against `StageObjective`:
the same value, gradient, constraint terms and accept-rule decisions to rounding at points where
every penalty is active, the same exact surrogates as `forward`, a warm replan chain that stays
feasible and close to the numpy one, and the option's config key."""

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.design import design_report, initial_design
from maisac_ros.model.scene import SceneMotion
from maisac_ros.optim.gradient_kernel import CompiledStageObjective, two_loop_recursion
from maisac_ros.optim.gradient_method import DesignProblem, StageObjective, replan
from maisac_ros.optim.lbfgs import two_loop_recursion as numpy_two_loop
from maisac_ros.optim.optimizer import optimize
from maisac_ros.optim.smooth_surrogates import EXACT, Smoothing
from maisac_ros.optim.stages import preserve_floors, stage_spec
from tests.unit.test_gradient_method import GRADIENT, moving_start

COMPILED = {**GRADIENT, 'optimizer.gradient.evaluation': 'compiled'}
SURROGATE_FIELDS = [
    's_bs_true', 'i_bs_true', 'sinr_bs_true', 'eta_bs', 's_bs_off', 'xi_bs', 'pi_bs', 'theta_bs', 's_eve_true',
    's_eve_dummy', 'sinr_eve_true', 'sinr_eve_dummy', 'eta_eve', 's_eve_off', 'psi_eve', 'delta_dom', 'delta_thr',
    'delta_pk', 'true_crossing', 'sinr_dl', 'v_bs', 'v_dl',
]  # fmt: skip


def _problems(overrides: dict):
    numpy_config = load_config(overrides={**GRADIENT, **overrides})
    compiled_config = load_config(overrides={**COMPILED, **overrides})
    code = initial_design(numpy_config, 0.5, 3).code
    return DesignProblem(numpy_config, code, 0.5), DesignProblem(compiled_config, code, 0.5)


def _close_surrogates(got, want, rtol=1e-11):
    for name in SURROGATE_FIELDS:
        a, b = np.asarray(getattr(got, name), float), np.asarray(getattr(want, name), float)
        np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * max(float(np.max(np.abs(b), initial=0.0)), 1e-300))


@pytest.mark.parametrize(
    'stage, move, power, overrides',
    [
        ('mws', True, 1.3, {}),
        ('hc', True, 0.7, {}),
        ('edd', True, 1.3, {}),
        ('bcp', True, 0.7, {}),
        ('b3', False, 1.3, {}),
        ('b2', True, 0.7, {}),
        ('hc', True, 1.3, {'sensing.bs_receiver': 'aware'}),  # the reference follows P_t (its vjp)
        ('edd', True, 0.7, {'scenario.signals_before_cpi': 'zero'}),  # Eve's floor differs by delay
        ('mws', True, 1.3, {'sensing.sinr_bs_min': 0.0, 'sensing.sinr_dl_min': [0.0, 0.1]}),  # one DL floor on
        ('hc', True, 0.7, {'sensing.sinr_bs_min': 0.0, 'sensing.sinr_dl_min': [0.0, 0.0]}),  # no SINR group
    ],
)
@pytest.mark.parametrize('smoothing', [Smoothing(0.2, 12.0, 0.1), EXACT])
def test_the_compiled_objective_is_the_numpy_one_to_rounding(stage, move, power, overrides, smoothing):
    """f, df/dx, every constraint group's g, and the best point the accept rule keeps."""
    numpy_problem, compiled_problem = _problems(overrides)
    assert compiled_problem.compiled is not None and numpy_problem.compiled is None
    w, p_tx, p_rx = moving_start(numpy_problem.config, power=power)
    start = numpy_problem.point(stage_spec(stage), w, p_tx, p_rx)
    _close_surrogates(compiled_problem.point(stage_spec(stage), w, p_tx, p_rx).surrogates, start.surrogates)
    if stage == 'bcp':  # floors above the start: the BCP floor terms are active
        spec = stage_spec(
            'bcp', {k: v * 1.1 for k, v in preserve_floors(start.surrogates, numpy_problem.config).items()}
        )
    else:
        spec = stage_spec(stage)
    args = (spec, start, smoothing, 1e-3, 1.0, move)
    ours, theirs = compiled_problem.objective(*args), numpy_problem.objective(*args)
    assert isinstance(ours, CompiledStageObjective) and type(theirs) is StageObjective
    x = numpy_problem.pack(w, p_tx, p_rx, move)
    ours(x), theirs(x)
    assert ours.terms.keys() == theirs.terms.keys()
    rng = np.random.default_rng(1)
    lam = {k: rng.uniform(0, 2, np.shape(g)) for k, g in theirs.terms.items()}  # every AL term active
    ours.lam, theirs.lam = ({k: v.copy() for k, v in lam.items()} for _ in range(2))
    for step in (0.0, 0.02, -0.03):  # the start, and points along a random direction
        x_k = x + step * rng.standard_normal(x.size)
        (f_ours, g_ours), (f_theirs, g_theirs) = ours(x_k), theirs(x_k)
        assert f_ours == pytest.approx(f_theirs, rel=1e-12)
        np.testing.assert_allclose(g_ours, g_theirs, rtol=0, atol=1e-12 * np.max(np.abs(g_theirs)))
        for name, g in theirs.terms.items():
            np.testing.assert_allclose(ours.terms[name], g, rtol=0, atol=1e-12 * max(np.max(np.abs(g)), 1.0))
        assert ours.stats.evaluations == theirs.stats.evaluations
        best_ours, best_theirs = ours.best, theirs.best
        assert (best_ours.search, best_ours.violation) == pytest.approx(
            (best_theirs.search, best_theirs.violation), rel=1e-12, abs=1e-12
        )
        np.testing.assert_allclose(best_ours.w, best_theirs.w, rtol=1e-12)
        _close_surrogates(best_ours.surrogates, best_theirs.surrogates)
    ours.update_multipliers(), theirs.update_multipliers()
    for name, value in theirs.lam.items():
        np.testing.assert_allclose(ours.lam[name], value, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('pairs', [0, 1, 4, 10])
def test_the_compiled_two_loop_recursion_is_numpys(pairs):
    """L-BFGS's direction from the same pairs: the compiled recursion against `lbfgs.two_loop_recursion`,
    and both against the inverse-Hessian estimate built as a matrix (the BFGS update of each pair)."""
    rng = np.random.default_rng(pairs)
    n = 30
    a = rng.standard_normal((n, n))
    hess = a @ a.T / n + np.eye(n)
    s_hist = [rng.standard_normal(n) for _ in range(pairs)]
    y_hist = [hess @ s for s in s_hist]
    rho = [1.0 / float(s @ y) for s, y in zip(s_hist, y_hist, strict=True)]
    pg = rng.standard_normal(n)
    want = numpy_two_loop(pg, s_hist, y_hist, rho, 0.1)
    np.testing.assert_allclose(two_loop_recursion(pg, s_hist, y_hist, rho, 0.1), want, rtol=1e-12, atol=1e-14)
    if pairs:
        h = np.eye(n) * float(s_hist[-1] @ y_hist[-1]) / float(y_hist[-1] @ y_hist[-1])
        for s, y, r in zip(s_hist, y_hist, rho, strict=True):
            v = np.eye(n) - r * np.outer(y, s)
            h = v.T @ h @ v + r * np.outer(s, s)
        np.testing.assert_allclose(want, -h @ pg, rtol=1e-9, atol=1e-12)
    else:
        assert np.max(np.abs(want)) == pytest.approx(0.1) and np.allclose(
            want / np.linalg.norm(want), -pg / np.linalg.norm(pg)
        )


def test_a_compiled_replan_chain_stays_feasible_and_near_the_numpy_one():
    """Ten CPIs of the moving scene: each design meets the new scene's constraints by the numpy
    `design_report`, and the first replan's design is the numpy one's to rounding (3 L-BFGS
    iterations from the same start amplify the last bits only a little)."""
    config = load_config(overrides=GRADIENT)
    compiled = load_config(overrides=COMPILED)
    design = optimize(config, 'proposed', 0.5, 42)
    sc = config.scenario
    motion = SceneMotion(
        np.array([0.0, 2.0, 0.0]), np.array([[0.5, 0.0, 0.0]] * sc.k_dl), np.zeros((sc.k_ul, 3)), np.zeros(3),
        sc.n_pulses * sc.pri_s,
    )  # fmt: skip
    chains = {}
    for label, cfg in (('numpy', config), ('compiled', compiled)):
        previous, state, problem, designs = design, None, None, []
        for k in range(1, 11):
            scene = motion.config_at(cfg, k)
            result = replan(previous, scene, 'bcp', 3, state, problem=problem)
            state, problem = result.state, result.problem
            if result.design is not None:
                assert design_report(result.design, motion.config_at(config, k))['feasible'], (label, k)
                previous = result.design
            designs.append(previous)
        chains[label] = designs
    first_numpy, first_compiled = chains['numpy'][0], chains['compiled'][0]
    np.testing.assert_allclose(first_compiled.w, first_numpy.w, rtol=0, atol=1e-8 * np.max(np.abs(first_numpy.w)))
    np.testing.assert_allclose(first_compiled.p_tx, first_numpy.p_tx, rtol=0, atol=1e-12)
    psi = [
        float(design_report(d, motion.config_at(config, 10))['psi_eve'])
        for d in (chains['numpy'][-1], chains['compiled'][-1])
    ]
    assert psi[1] == pytest.approx(psi[0], rel=0.1)


def test_a_robust_problem_keeps_the_numpy_objective():
    """Sampled worlds are not in the kernel: their problem is `StageObjective`'s under either option."""
    config = load_config(overrides={**COMPILED, 'optimizer.robust.position_jitter_m': 1e-4})
    from maisac_ros.optim.robust import design_worlds

    problem = DesignProblem(config, initial_design(config, 0.5, 3).code, 0.5, worlds=design_worlds(config))
    assert problem.compiled is None


def test_the_evaluation_is_hashed_only_when_compiled():
    """'numpy' (the default) keeps every earlier design's config hash; 'compiled' finds other designs."""
    default = load_config(overrides=GRADIENT)
    assert default.optimizer.gradient_evaluation == 'numpy'
    assert load_config(overrides={**GRADIENT, 'optimizer.gradient.evaluation': 'numpy'}).sha256 == default.sha256
    compiled = load_config(overrides=COMPILED)
    assert compiled.optimizer.gradient_evaluation == 'compiled'
    assert compiled.sha256 != default.sha256
    assert compiled.problem_sha256 == default.problem_sha256


def test_compiled_without_numba_is_refused_by_the_config(monkeypatch):
    """A ROS install without numba hears it when the config is read, in one line, not mid-replan."""
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, 'find_spec', lambda name, *a: None if name == 'numba' else find_spec(name, *a))
    with pytest.raises(MaisacInputError) as info:
        load_config(overrides=COMPILED)
    assert info.value.field == 'optimizer.gradient.evaluation'
    assert 'numba' in str(info.value) and '\n' not in str(info.value)
    assert load_config(overrides=GRADIENT).optimizer.gradient_evaluation == 'numpy'  # the default needs no numba

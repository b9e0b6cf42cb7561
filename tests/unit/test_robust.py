"""A design that expects the world (``optimizer.robust``, docs/model.md §12).

* off by default and out of every hash; on, in config_sha256 but not in problem_sha256 (the stored
  numbers with it off: test_regression_values); bad keys: one line, exit 2 (test_cli_inputs);
* the sampled worlds are `model.world.realise`'s draws for as many trials of such a world;
* the design model of a sampled world (`model.sampled_worlds`) is the world's own synthesis
  (`signals.propagate_links` of `realise`'s links) expected over the symbols - computed
  independently, by probing the synthesis with each symbol alone - in every signal mode, for both BS
  receivers; Eve's surrogates in a jittered world are the design model's at the jittered positions;
* the gradient method's pass in a world equals the evaluator's, and its gradient matches finite
  differences; the robust objective (mean, CVaR) is the aggregate of S separate evaluations, its
  sweep that of each moved design, its gradient matches finite differences;
* a robust design (both methods) reports its worlds' surrogates and stays a design of the problem.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest

from maisac_ros.config import WorldConfig, load_config
from maisac_ros.model.bs_receiver import bs_sampled_reference, reference_gain
from maisac_ros.model.ddmap import DDKernel, SampledMapReference
from maisac_ros.model.design import analyse, design_matches
from maisac_ros.model.signals import probing_code, propagate_links, sensing_vector
from maisac_ros.model.surrogates import Surrogates, surrogates
from maisac_ros.model.world import realise
from maisac_ros.optim.evaluator import Evaluator, Moves
from maisac_ros.optim.gradient_method import DesignProblem
from maisac_ros.optim.optimizer import optimize
from maisac_ros.optim.robust import HIGHER_IS_BETTER, ROBUST_STREAM, RobustEvaluator, design_worlds
from maisac_ros.optim.smooth_surrogates import DIFFERENTIABLE, EXACT, Smoothing, SurrogateModel, backward, forward

JITTER, CSI = 1e-3, 0.3
ROBUST = {
    'optimizer.robust.position_jitter_m': JITTER,
    'optimizer.robust.csi_error': CSI,
    'optimizer.robust.samples': 3,
}
MODES = [
    {},
    {'sensing.bs_receiver': 'aware'},
    {'scenario.signals_before_cpi': 'zero', 'scenario.echo_tx_state': 'tx'},
]
SMOOTH = Smoothing(psi_temperature=0.3, peak_order=12.0, hinge_temperature=0.2)
QUICK = {
    'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
    'optimizer.beam.powell_maxiter': 2,
    'optimizer.random_starts': 1,
    'optimizer.gradient.iterations': {'mws': 4, 'hc': 3, 'edd': 3, 'bcp': 3},
}


def moving(config, seed=3):
    """A random W at full power on a gently moving trajectory (every pulse differs)."""
    from test_ddmap import random_dynamic_design

    return random_dynamic_design(config, seed=seed)


def _fields_close(got: Surrogates, want: Surrogates, rtol=1e-9, atol=1e-12):
    for f in fields(want):
        np.testing.assert_allclose(
            np.asarray(getattr(got, f.name)), np.asarray(getattr(want, f.name)), rtol=rtol, atol=atol, err_msg=f.name
        )


# ----------------------------------------------------------------------------- settings and hashes
def test_robust_is_off_by_default_and_out_of_every_hash():
    base = load_config()
    assert base.optimizer.robust is None
    # every key written out, every strength 0: still off, the same hashes
    zero = load_config(
        overrides={
            'optimizer.robust': {
                'position_jitter_m': 0.0,
                'csi_error': 0.0,
                'samples': 5,
                'aggregate': 'cvar',
                'cvar_alpha': 0.5,
                'constraints': 'both',
                'seed': 9,
            }
        }
    )
    assert zero.optimizer.robust is None and zero.sha256 == base.sha256
    on = load_config(overrides={'optimizer.robust.position_jitter_m': JITTER})
    assert on.optimizer.robust is not None
    assert on.optimizer.robust.samples == 32 and on.optimizer.robust.constraints == 'model'
    # how a design is found (config_sha256), not what it means (problem_sha256)
    assert on.sha256 != base.sha256 and on.problem_sha256 == base.problem_sha256
    assert load_config(overrides={**ROBUST, 'optimizer.robust.seed': 1}).sha256 != load_config(overrides=ROBUST).sha256
    both = load_config(overrides={**ROBUST, 'optimizer.robust.constraints': 'both'})
    assert both.sha256 != load_config(overrides=ROBUST).sha256 and both.problem_sha256 == base.problem_sha256


@pytest.mark.parametrize(
    'key,value,needle',
    [
        ('position_jitter_m', -1e-3, '[0, 1]'),
        ('csi_error', 11, '[0, 10]'),
        ('samples', 0, '[1, 1000]'),
        ('aggregate', 'median', 'mean|cvar'),
        ('cvar_alpha', 0, '(0, 1]'),
        ('constraints', 'worlds', 'model|both'),
        ('seed', -1, 'integer'),
        ('nope', 1, 'known key'),
    ],
)
def test_bad_robust_keys_name_the_key_and_the_range(key, value, needle):
    from maisac_ros.errors import MaisacInputError

    with pytest.raises(MaisacInputError) as err:
        load_config(overrides={'optimizer.robust.position_jitter_m': JITTER, f'optimizer.robust.{key}': value})
    assert f'optimizer.robust.{key}' in str(err.value) and needle in str(err.value), str(err.value)


# ----------------------------------------------------------------------------- the sampled worlds
def _world_config(config):
    robust = config.optimizer.robust
    return replace(config, world=WorldConfig(position_jitter_m=robust.position_jitter_m, csi_error=robust.csi_error))


def _streams(config):
    seed = config.optimizer.robust.seed
    return lambda impairment: np.random.default_rng([seed, ROBUST_STREAM, impairment])


def test_sampled_worlds_are_the_draws_of_the_world_for_as_many_trials():
    config = load_config(overrides=ROBUST)
    sc = config.scenario
    _, p_tx, p_rx = moving(config)
    worlds = design_worlds(config)
    assert worlds is not None and worlds.count == 3
    real = realise(p_tx, p_rx, _world_config(config), sc.eve_grid_m, _streams(config), 3)
    np.testing.assert_allclose(p_tx + worlds.tx_offset, real.p_tx, rtol=0, atol=1e-15)
    np.testing.assert_allclose(p_rx + worlds.rx_offset, real.p_rx, rtol=0, atol=1e-15)
    assert np.all(worlds.tx_offset[..., 2] == 0) and np.all(worlds.rx_offset[..., 2] == 0)
    assert np.std(worlds.tx_offset[..., :2]) == pytest.approx(JITTER, rel=0.15)
    # the CSI errors: the world's channel minus the LoS channel at the world's positions
    from maisac_ros.model import channels as ch

    np.testing.assert_allclose(
        real.links.h_dl - ch.dl_channels(real.p_tx, sc),
        np.broadcast_to(worlds.dl_error[:, None], real.links.h_dl.shape),
        atol=1e-15,
    )
    np.testing.assert_allclose(
        real.links.h_si - ch.si_channel(real.p_tx, real.p_rx, sc),
        np.broadcast_to(worlds.si_error[:, None], real.links.h_si.shape),
        atol=1e-15,
    )
    alpha = ch.bs_round_trip_gain(sc)
    echo = real.links.echoes[0]
    np.testing.assert_allclose(echo.bs_error, worlds.bs_echo_error * alpha * np.sqrt(sc.n_rx), atol=1e-15)
    np.testing.assert_allclose(echo.eve_error, worlds.eve_echo_error * echo.eve_gain[:, None], atol=1e-15)
    # without a strength nothing is drawn
    jitter_only = design_worlds(load_config(overrides={'optimizer.robust.position_jitter_m': JITTER}))
    assert jitter_only is not None and not jitter_only.has_csi_error


def _synthesis_expected(links, w, code, p_tx, config, count):
    """E over the symbols of the BS's and Eve's DD maps and each DL user's SINR in a world, from the
    world's synthesis itself: the observation is linear in the code part and in each symbol (DL
    symbol k at pulse n, UL symbol j at pulse n: independent, zero mean, unit power), so E|A|^2 is
    the sum of |A|^2 of each part's response (noise-free, as the design model's maps)."""
    sc = config.scenario
    L, N, K, J = sc.n_pulses, sc.n_tx, sc.k_dl, sc.k_ul
    no_x, no_ul = np.zeros((count, L, N), complex), np.zeros((count, L, J), complex)
    parts = [
        propagate_links(np.broadcast_to(code[:, None] * sensing_vector(sc), no_x.shape).copy(), no_ul, links, sc, None)
    ]
    for k in range(K):
        for n in range(L):
            x = no_x.copy()
            x[:, n, :] = w[:, k]
            parts.append(propagate_links(x, no_ul, links, sc, None))
    for j in range(J):
        for n in range(L):
            u = no_ul.copy()
            u[:, n, j] = 1.0
            parts.append(propagate_links(no_x, u, links, sc, None))
    bs_ref, eve_ref = bs_sampled_reference(code, p_tx, config), SampledMapReference.build(code, sc)
    bs = sum(bs_ref.map(part[1]) for part in parts)
    eve = sum(eve_ref.map(part[2]) for part in parts)
    # user k's y_k[l]: the code part, h_k^H w_m (DL symbol m at pulse l), the UL users at pulse l
    sinr = np.empty((count, L, K))
    for s in range(count):
        for l in range(L):
            for k in range(K):
                gains = [abs(parts[1 + m * L + l][3][s, l, k]) ** 2 for m in range(K)]
                ul = sum(abs(parts[1 + K * L + j * L + l][3][s, l, k]) ** 2 for j in range(J))
                sens = abs(parts[0][3][s, l, k]) ** 2
                sinr[s, l, k] = gains[k] / (sum(gains) - gains[k] + ul + sens + sc.noise_power)
    return bs, eve, sinr


@pytest.mark.parametrize('overrides', MODES)
def test_design_model_of_a_world_is_the_worlds_synthesis_expected_over_the_symbols(overrides):
    config = load_config(overrides={**overrides, **ROBUST})
    sc = config.scenario
    w, p_tx, p_rx = moving(config)
    code = probing_code(sc)
    worlds = design_worlds(config)
    real = realise(p_tx, p_rx, _world_config(config), sc.eve_grid_m, _streams(config), worlds.count)
    bs, eve, sinr = _synthesis_expected(real.links, w, code, p_tx, config, worlds.count)
    want = surrogates(bs, eve, sinr, config)
    ev = RobustEvaluator(config, code, 0.5, worlds)
    with_model = ev.world_surrogates(ev.channels(p_tx, p_rx), w)
    got = with_model.take(slice(1, None))
    _fields_close(got, want, rtol=1e-9)
    # world 0 of the evaluator is the design model itself (what the constraints also read)
    nominal = Evaluator(config, code, 0.5)
    s0 = nominal.surrogates(nominal.channels(p_tx, p_rx), w)
    _fields_close(with_model.take(0), s0, rtol=1e-10)
    # the world is not the design model: its numbers moved (the BS's most: the combiner's mismatch)
    assert np.all(np.abs(got.sinr_bs_true - s0.sinr_bs_true) > 1e-3 * abs(float(s0.sinr_bs_true)))


def test_eve_in_a_jittered_world_is_the_design_model_at_the_jittered_positions():
    """Eve sees the Tx array only: without a CSI error her surrogates in a world are the design
    model's at the world's positions, fed explicitly (the BS's are not: it combines with the
    positions it believes)."""
    config = load_config(overrides={'optimizer.robust.position_jitter_m': 2e-3, 'optimizer.robust.samples': 4})
    w, p_tx, p_rx = moving(config)
    code = probing_code(config.scenario)
    worlds = design_worlds(config)
    ev = RobustEvaluator(config, code, 0.5, worlds)
    got = ev.world_surrogates(ev.channels(p_tx, p_rx), w).take(slice(1, None))  # world 0: the design model
    kernel = DDKernel.build(code, config.scenario)
    for s in range(worlds.count):
        nominal = analyse(w, p_tx + worlds.tx_offset[s], p_rx + worlds.rx_offset[s], config, kernel).surrogates
        for name in (
            's_eve_true',
            's_eve_dummy',
            'sinr_eve_true',
            'sinr_eve_dummy',
            'psi_eve',
            'delta_dom',
            'delta_pk',
        ):
            np.testing.assert_allclose(np.asarray(getattr(got, name))[s], getattr(nominal, name), rtol=1e-10)
        assert abs(float(got.sinr_bs_true[s]) - float(nominal.sinr_bs_true)) > 1e-3


@pytest.mark.parametrize('overrides', MODES)
def test_forward_in_a_world_equals_the_evaluator_in_that_world(overrides):
    config = load_config(overrides={**overrides, **ROBUST})
    w, p_tx, p_rx = moving(config)
    code = probing_code(config.scenario)
    worlds = design_worlds(config)
    ev = RobustEvaluator(config, code, 0.5, worlds)
    want = ev.world_surrogates(ev.channels(p_tx, p_rx), w).take(slice(1, None))  # world 0: the design model
    m = SurrogateModel.build(config, code)
    reference = reference_gain(p_tx, config.scenario) if config.sensing.bs_receiver == 'aware' else None
    for s in range(worlds.count):
        got = forward(m, w, p_tx, p_rx, EXACT, reference, world=worlds.take(s)).surrogates
        _fields_close(got, want.take(s))


# ----------------------------------------------------------------------------- gradients
def _directional_fd(fun, arrays, direction, h=1e-4):
    plus = tuple(a + h * d for a, d in zip(arrays, direction, strict=True))
    minus = tuple(a - h * d for a, d in zip(arrays, direction, strict=True))
    return (fun(*plus) - fun(*minus)) / (2 * h)


def _inner(grad, direction):
    """<G, d> with the real-gradient convention G = dJ/dRe + j dJ/dIm."""
    return float(sum(np.sum(np.real(np.conj(g) * d)) for g, d in zip(grad, direction, strict=True)))


def _random_directions(arrays, rng, scales=(0.05, 2e-4, 2e-4)):
    """One direction per variable group (W, P_t, P_r; x/y only) and one over all of them."""
    out = []
    for group in range(len(arrays) + 1):
        direction = []
        for i, (a, scale) in enumerate(zip(arrays, scales, strict=True)):
            d = rng.standard_normal(a.shape) + (1j * rng.standard_normal(a.shape) if np.iscomplexobj(a) else 0)
            if a.ndim == 3:
                d = d * [1, 1, 0]
            direction.append(d * scale if group in (i, len(arrays)) else np.zeros_like(a))
        out.append(direction)
    return out


@pytest.mark.parametrize('overrides', MODES)
@pytest.mark.parametrize('term', DIFFERENTIABLE)
def test_gradient_in_a_world_matches_finite_differences(overrides, term):
    config = load_config(overrides={**overrides, **ROBUST})
    w, p_tx, p_rx = moving(config)
    code = probing_code(config.scenario)
    m = SurrogateModel.build(config, code)
    world = design_worlds(config).take(1)
    sc = config.scenario
    aware = config.sensing.bs_receiver == 'aware'
    rng = np.random.default_rng(abs(hash(term)) % 2**32)
    weight = rng.standard_normal((sc.n_pulses, sc.k_dl)) if term == 'sinr_dl' else 1.0

    def value(w_, p_tx_, p_rx_):
        ref = reference_gain(p_tx_, sc) if aware else None
        return float(
            np.sum(weight * np.asarray(getattr(forward(m, w_, p_tx_, p_rx_, SMOOTH, ref, world).surrogates, term)))
        )

    from maisac_ros.model.bs_receiver import reference_gain_vjp

    grad = backward(
        m, forward(m, w, p_tx, p_rx, SMOOTH, reference_gain(p_tx, sc) if aware else None, world), {term: weight}
    )
    g_tx = grad.p_tx + (reference_gain_vjp(grad.reference, p_tx, sc) if aware else 0.0)
    analytic = (grad.w, g_tx, grad.p_rx)
    for direction in _random_directions((w, p_tx, p_rx), rng):
        fd = _directional_fd(value, (w, p_tx, p_rx), direction)
        an = _inner(analytic, direction)
        size = sum(float(np.sum(np.abs(np.conj(g) * d))) for g, d in zip(analytic, direction, strict=True))
        assert an == pytest.approx(fd, rel=1e-6, abs=1e-6 * size + 1e-12), (term, an, fd)


# ----------------------------------------------------------------------------- the robust objective
def _separate_evaluations(config, w, p_tx, p_rx, code):
    """Each world's surrogates by its own evaluation: `surrogates` of that world's synthesis-expected
    maps (the worlds drawn as trials of the world they sample)."""
    sc = config.scenario
    count = design_worlds(config).count
    real = realise(p_tx, p_rx, _world_config(config), sc.eve_grid_m, _streams(config), count)
    bs, eve, sinr = _synthesis_expected(real.links, w, code, p_tx, config, count)
    return [surrogates(bs[s], eve[s], sinr[s], config) for s in range(count)]


def _plain_aggregate(values: list, name: str, config) -> np.ndarray:
    """The mean, or the mean of the ceil(alpha S) worst, by sorting: a straightforward computation."""
    robust = config.optimizer.robust
    stacked = np.stack([np.asarray(v, dtype=float) for v in values])
    if robust.aggregate == 'mean':
        return stacked.mean(axis=0)
    k = math.ceil(robust.cvar_alpha * stacked.shape[0])
    ordered = np.sort(stacked, axis=0)
    return (ordered[:k] if HIGHER_IS_BETTER[name] else ordered[-k:]).mean(axis=0)


@pytest.mark.parametrize(
    'aggregate',
    [
        {'optimizer.robust.aggregate': 'mean', 'optimizer.robust.constraints': 'both'},
        {
            'optimizer.robust.aggregate': 'cvar',
            'optimizer.robust.cvar_alpha': 0.5,
            'optimizer.robust.constraints': 'both',
        },
        {'optimizer.robust.aggregate': 'mean'},  # constraints: model (the default)
    ],
)
def test_robust_objective_is_the_aggregate_of_separate_evaluations(aggregate):
    config = load_config(overrides={**ROBUST, **aggregate, 'optimizer.robust.samples': 4})
    w, p_tx, p_rx = moving(config)
    code = probing_code(config.scenario)
    separate = _separate_evaluations(config, w, p_tx, p_rx, code)
    ev = RobustEvaluator(config, code, 0.5, design_worlds(config))
    got = ev.surrogates(ev.channels(p_tx, p_rx), w)
    design_model = analyse(w, p_tx, p_rx, config, DDKernel.build(code, config.scenario)).surrogates
    for name in HIGHER_IS_BETTER:
        want = _plain_aggregate([getattr(s, name) for s in separate], name, config)
        if name in ('sinr_bs_true', 'sinr_dl'):  # what the constraints read: the design model's too, or alone
            own = np.asarray(getattr(design_model, name))
            want = np.minimum(want, own) if config.optimizer.robust.constraints == 'both' else own
        np.testing.assert_allclose(np.asarray(getattr(got, name)), want, rtol=1e-9, atol=1e-12, err_msg=name)
    sen = config.sensing
    assert float(got.v_bs) == pytest.approx(max(sen.sinr_bs_min - float(got.sinr_bs_true), 0.0))
    assert float(got.v_dl) == pytest.approx(float(np.sum(np.maximum(sen.sinr_dl_min - got.sinr_dl, 0.0))))
    # the gradient method's aggregate is the same
    problem = DesignProblem(config, code, 0.5, worlds=design_worlds(config))
    _fields_close(problem.evaluate(w, p_tx, p_rx).surrogates, got)


def test_robust_sweep_is_the_robust_surrogates_of_each_moved_design():
    config = load_config(overrides=ROBUST)
    w, p_tx, p_rx = moving(config)
    code = probing_code(config.scenario)
    ev = RobustEvaluator(config, code, 0.5, design_worlds(config))
    rng = np.random.default_rng(4)
    count = 6
    moves = Moves(
        np.array([0, 1, 0, 1, 0, 1]),
        rng.integers(0, config.scenario.n_tx, count),
        rng.integers(0, config.scenario.n_pulses, count),
        np.zeros((count, 3)),
    )
    moves = Moves(
        moves.array,
        moves.antenna,
        moves.pulse,
        np.array(
            [
                (p_tx if a == 0 else p_rx)[p, n] + [1e-3, -2e-3, 0]
                for a, n, p in zip(moves.array, moves.antenna, moves.pulse, strict=True)
            ]
        ),
    )
    got = ev.sweep(ev.channels(p_tx, p_rx), w, p_tx, p_rx, moves)
    for i in range(count):
        m_tx, m_rx = moves.apply(i, p_tx, p_rx)
        _fields_close(got.take(i), ev.surrogates(ev.channels(m_tx, m_rx), w))


@pytest.mark.parametrize('aggregate,constraints', [('mean', 'both'), ('cvar', 'both'), ('mean', 'model')])
def test_robust_gradient_matches_finite_differences(aggregate, constraints):
    """The gradient of a stage-like objective of the aggregated smoothed surrogates (every
    differentiable term, random weights) through `DesignProblem.evaluate` / `gradient`."""
    config = load_config(
        overrides={
            **ROBUST,
            'optimizer.robust.aggregate': aggregate,
            'optimizer.robust.constraints': constraints,
            'optimizer.robust.samples': 5,
        }
    )
    w, p_tx, p_rx = moving(config)
    code = probing_code(config.scenario)
    problem = DesignProblem(config, code, 0.5, worlds=design_worlds(config))
    rng = np.random.default_rng(8)
    adjoint = {name: float(rng.standard_normal()) for name in DIFFERENTIABLE if name != 'sinr_dl'}
    adjoint['sinr_dl'] = rng.standard_normal((config.scenario.n_pulses, config.scenario.k_dl))

    def value(w_, p_tx_, p_rx_):
        s = problem.evaluate(w_, p_tx_, p_rx_, SMOOTH).surrogates
        return float(sum(np.sum(c * np.asarray(getattr(s, k))) for k, c in adjoint.items()))

    tape = problem.evaluate(w, p_tx, p_rx, SMOOTH)
    read = tape.nominal_weights['sinr_dl']  # where the design model's SINR_DL is the one read
    assert np.any(read > 0) and (np.any(read == 0) if constraints == 'both' else np.all(read == 1))
    grad = problem.gradient(tape, adjoint)
    analytic = (grad.w, grad.p_tx, grad.p_rx)
    for direction in _random_directions((w, p_tx, p_rx), rng):
        fd = _directional_fd(value, (w, p_tx, p_rx), direction, h=1e-5)
        an = _inner(analytic, direction)
        size = sum(float(np.sum(np.abs(np.conj(g) * d))) for g, d in zip(analytic, direction, strict=True))
        assert an == pytest.approx(fd, rel=1e-6, abs=1e-6 * size + 1e-12), (an, fd)


# ----------------------------------------------------------------------------- robust designs
@pytest.mark.parametrize('method', ['paper', 'gradient'])
def test_a_robust_design_reports_its_worlds_and_means_the_same_problem(method):
    config = load_config(overrides={**QUICK, **ROBUST, 'optimizer.method': method})
    nominal_config = load_config(overrides={**QUICK, 'optimizer.method': method})
    design = optimize(config, 'proposed', 0.5)
    nominal = optimize(nominal_config, 'proposed', 0.5)
    assert not np.array_equal(design.p_tx, nominal.p_tx)  # the worlds changed the design
    assert design.config_sha256 == config.sha256 != nominal.config_sha256
    assert design_matches(design, load_config())  # a design of the paper's problem
    report = design.metrics['robust']
    assert report['settings']['position_jitter_m'] == JITTER and report['settings']['samples'] == 3
    ev = RobustEvaluator(config, design.code, 0.5, design_worlds(config))
    s = ev.surrogates(ev.channels(design.p_tx, design.p_rx), design.w)
    assert report['psi_eve'] == pytest.approx(float(s.psi_eve), rel=1e-12)
    assert report['constraints_met'] == (float(s.v_bs) <= 0 and float(s.v_dl) <= 0)
    assert not design.metrics['violations']['1a'] and not design.metrics['violations']['1b']
    assert 'robust' not in nominal.metrics


def test_robust_strengths_of_zero_give_the_nominal_design_to_the_bit():
    written = load_config(
        overrides={**QUICK, 'optimizer.robust': {'samples': 2, 'aggregate': 'cvar', 'position_jitter_m': 0.0}}
    )
    a, b = optimize(written, 'proposed', 0.5), optimize(load_config(overrides=QUICK), 'proposed', 0.5)
    for name in ('w', 'p_tx', 'p_rx'):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert a.config_sha256 == b.config_sha256

"""Analytic gradients of the surrogates (optim.smooth_surrogates) against finite differences,
and the exact forward pass against the batched evaluator (an independent implementation)."""

from dataclasses import fields

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.model.bs_receiver import reference_gain, reference_gain_vjp
from maisac_ros.model.design import initial_design
from maisac_ros.optim.evaluator import Evaluator
from maisac_ros.optim.smooth_surrogates import DIFFERENTIABLE, EXACT, Smoothing, SurrogateModel, backward, forward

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
SMOOTH = Smoothing(psi_temperature=0.3, peak_order=12.0, hinge_temperature=0.2)


def moving_design(overrides, seed=3):
    """A random W on a gently moving trajectory, so every pulse differs."""
    cfg = load_config(overrides=overrides)
    d = initial_design(cfg, 0.5, seed)
    rng = np.random.default_rng(seed)
    p_tx = d.p_tx + np.cumsum(rng.uniform(-1e-3, 1e-3, d.p_tx.shape) * [1, 1, 0], axis=0)
    p_rx = d.p_rx + np.cumsum(rng.uniform(-1e-3, 1e-3, d.p_rx.shape) * [1, 1, 0], axis=0)
    w = d.w * np.exp(1j * rng.uniform(0, 2 * np.pi, d.w.shape))
    return cfg, d.code, w, p_tx, p_rx


@pytest.mark.parametrize('overrides', MODES)
def test_exact_forward_equals_the_batched_evaluator(overrides):
    cfg, code, w, p_tx, p_rx = moving_design(overrides)
    ev = Evaluator(cfg, code, 0.5)
    want = ev.surrogates(ev.channels(p_tx, p_rx), w)
    got = forward(SurrogateModel.build(cfg, code), w, p_tx, p_rx, EXACT).surrogates
    for f in fields(want):
        np.testing.assert_allclose(
            np.asarray(getattr(got, f.name)), np.asarray(getattr(want, f.name)), rtol=1e-9, atol=1e-12, err_msg=f.name
        )


def test_smoothing_bounds_each_exact_term_from_the_safe_side():
    cfg, code, w, p_tx, p_rx = moving_design({})
    m = SurrogateModel.build(cfg, code)
    exact = forward(m, w, p_tx, p_rx, EXACT).surrogates
    tape = forward(m, w, p_tx, p_rx, SMOOTH)
    smooth = tape.surrogates
    assert smooth.psi_eve <= exact.psi_eve  # soft-min <= min
    assert smooth.s_bs_off >= exact.s_bs_off  # p-norm >= max
    assert np.all(smooth.s_eve_off >= exact.s_eve_off)
    assert smooth.true_crossing >= exact.true_crossing  # softplus >= hinge
    assert smooth.delta_pk <= exact.delta_pk and smooth.xi_bs <= exact.xi_bs
    # the tape's exact values are the exact pass's
    for key, value in tape.exact.items():
        np.testing.assert_allclose(value, np.asarray(getattr(exact, key)), rtol=1e-12, err_msg=key)
    # sharper smoothing comes closer
    sharp = forward(m, w, p_tx, p_rx, Smoothing(0.003, 400.0, 0.002)).surrogates
    for key in ('psi_eve', 's_bs_off', 'true_crossing'):
        assert abs(float(getattr(sharp, key)) - float(getattr(exact, key))) < abs(
            float(getattr(smooth, key)) - float(getattr(exact, key))
        ), key


def _directional_fd(fun, arrays, direction, h):
    """Central difference of fun along one direction in the tuple of arrays."""
    plus = tuple(a + h * d for a, d in zip(arrays, direction, strict=True))
    minus = tuple(a - h * d for a, d in zip(arrays, direction, strict=True))
    return (fun(*plus) - fun(*minus)) / (2 * h)


def _inner(grad, direction):
    """<G, d> with the real-gradient convention G = dJ/dRe + j dJ/dIm: Re(conj(G) d) summed."""
    return float(sum(np.sum(np.real(np.conj(g) * d)) for g, d in zip(grad, direction, strict=True)))


@pytest.mark.parametrize('overrides', MODES)
@pytest.mark.parametrize('term', DIFFERENTIABLE)
def test_each_surrogate_gradient_matches_finite_differences(overrides, term):
    cfg, code, w, p_tx, p_rx = moving_design(overrides)
    m = SurrogateModel.build(cfg, code)
    rng = np.random.default_rng(abs(hash(term)) % 2**32)
    q = m.default_reference * np.exp(1j * rng.uniform(0, 0.5, m.default_reference.size))
    weight = rng.standard_normal(p_tx.shape[0:1] + (cfg.scenario.k_dl,)) if term == 'sinr_dl' else 1.0

    def value(w_, p_tx_, p_rx_, q_):
        s = forward(m, w_, p_tx_, p_rx_, SMOOTH, q_).surrogates
        return float(np.sum(weight * np.asarray(getattr(s, term))))

    grad = backward(m, forward(m, w, p_tx, p_rx, SMOOTH, q), {term: weight})
    arrays = (w, p_tx, p_rx, q)
    analytic = (grad.w, grad.p_tx, grad.p_rx, grad.reference)
    # one random direction per variable group, and all groups at once; steps in each group's scale
    scales = (0.05, 2e-4, 2e-4, 0.05)
    for group in range(5):
        direction = []
        for i, (a, s) in enumerate(zip(arrays, scales, strict=True)):
            on = group == 4 or group == i
            d = rng.standard_normal(a.shape) + (1j * rng.standard_normal(a.shape) if np.iscomplexobj(a) else 0)
            if a.ndim == 3:
                d = d * [1, 1, 1]
            direction.append(d * s if on else np.zeros_like(a))
        fd = _directional_fd(value, arrays, direction, 1e-4)
        an = _inner(analytic, direction)
        # roundoff of the difference scales with the size of the terms, not with their sum
        size = sum(float(np.sum(np.abs(np.conj(g) * d))) for g, d in zip(analytic, direction, strict=True))
        assert an == pytest.approx(fd, rel=1e-6, abs=1e-6 * size + 1e-12), (term, group, an, fd)


@pytest.mark.parametrize('overrides', [{}, {'scenario.echo_tx_state': 'tx', 'scenario.signals_before_cpi': 'zero'}])
def test_aware_bs_reference_forward_and_its_chain_rule(overrides):
    """sensing.bs_receiver: aware in the gradient method: forward with q = reference_gain(P_t) is the
    batched evaluator's aware map; the gradient through q(P_t) (reference_gain_vjp) matches finite
    differences of the surrogates with q recomputed from the moved trajectory."""
    cfg, code, w, p_tx, p_rx = moving_design({**overrides, 'sensing.bs_receiver': 'aware'})
    sc = cfg.scenario
    m = SurrogateModel.build(cfg, code)
    ev = Evaluator(cfg, code, 0.5)
    want = ev.surrogates(ev.channels(p_tx, p_rx), w)
    got = forward(m, w, p_tx, p_rx, EXACT, reference_gain(p_tx, sc)).surrogates
    for f in fields(want):
        np.testing.assert_allclose(
            np.asarray(getattr(got, f.name)), np.asarray(getattr(want, f.name)), rtol=1e-9, atol=1e-12, err_msg=f.name
        )
    adjoint = {'sinr_bs_true': 0.7, 'xi_bs': 2.0, 'theta_bs': -0.3, 'pi_bs': 1.1}

    def value(p_tx_):
        s = forward(m, w, p_tx_, p_rx, SMOOTH, reference_gain(p_tx_, sc)).surrogates
        return float(sum(c * float(getattr(s, k)) for k, c in adjoint.items()))

    grad = backward(m, forward(m, w, p_tx, p_rx, SMOOTH, reference_gain(p_tx, sc)), adjoint)
    total = grad.p_tx + reference_gain_vjp(grad.reference, p_tx, sc)
    rng = np.random.default_rng(5)
    for _ in range(3):
        d = rng.standard_normal(p_tx.shape) * 2e-4
        fd = _directional_fd(value, (p_tx,), (d,), 1e-4)
        an = float(np.sum(total * d))
        assert an == pytest.approx(fd, rel=1e-6, abs=1e-9), (an, fd)
        # the reference's share is not negligible: without it the gradient is wrong
        assert abs(float(np.sum(grad.p_tx * d)) - fd) > 1e-3 * abs(fd)

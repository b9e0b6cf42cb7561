"""The BS's trajectory-aware receiver (docs/model.md §9, `sensing.bs_receiver: aware`).

* the sampled map against a double loop with g[l] = kappa a_t^H(P_t[l]) s_sen written out;
* the closed form against the mean of many noisy maps, and exactly against the impulse
  responses of the paper's per-pulse equations (a loop synthesis, every symbol in turn);
* the BS surrogates on the aware map against the loop surrogates of test_metrics;
* a static array: aware = matched (any layout; broadside, g = ||s_sen|| exactly);
* an array translated along u: the matched BS sees the Doppler shift, the aware BS undoes it;
* the Monte-Carlo P_D and P(BS strongest = true) against a straightforward trial loop.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.model import channels as ch
from maisac_ros.model.bs_receiver import bs_map_model, bs_sampled_reference, reference_weights
from maisac_ros.model.ddmap import DDKernel, dd_map, expected_map
from maisac_ros.model.design import Design, analyse, initial_design
from maisac_ros.model.signals import probing_code, pulse_channels, synthesize_cpi
from maisac_ros.model.surrogates import dl_sinr
from maisac_ros.simulation.monte_carlo import monte_carlo
from tests.helpers.designs import STRESSED, random_dynamic_design, translated_design
from tests.helpers.paper_loops import FIELDS_SCALAR, paper_signals, reference_surrogates
from tests.helpers.stats import z_scores


def _config(mode='cyclic', state='rx', receiver='aware', **extra):
    return load_config(
        overrides={
            'scenario.signals_before_cpi': mode,
            'scenario.echo_tx_state': state,
            'sensing.bs_receiver': receiver,
            **extra,
        }
    )


def loop_reference(p_tx, sc):
    """g[l] = kappa a_t^H(P_t[state(l)]) s_sen by scalar loops, kappa = ||s_sen|| sqrt(L / sum_l |a_t^H s_sen|^2)."""
    L, N, lam, l0 = sc.n_pulses, sc.n_tx, sc.wavelength_m, sc.true_bin[0]
    u = np.asarray(sc.target_m) / math.dist(sc.target_m, (0, 0, 0))
    s_sen = math.sqrt(sc.p_sen / N)
    af = []
    for l in range(L):
        st = l if sc.echo_tx_state == 'rx' else (l - l0) % L
        # a_t^H s_sen = sum_n conj(exp(-j 2pi/lam u.p_n)) s_sen
        af.append(sum(cmath.exp(2j * math.pi / lam * float(u @ p_tx[st, n])) * s_sen for n in range(N)))
    energy = sum(abs(a) ** 2 for a in af)
    kappa = math.sqrt(sc.p_sen) * math.sqrt(L / energy)
    return [kappa * a for a in af]


def loop_map(samples, g, code, sc):
    """A(tau, f) = sum_l ybar[l] exp(-j 2pi f l T) conj(g[l] c[l - tau]) by a double loop: (D, F) complex."""
    L = sc.n_pulses
    out = np.zeros((sc.delay_bins.size, sc.doppler_bins_hz.size), complex)
    for di, tau in enumerate(sc.delay_bins):
        for fi, f in enumerate(sc.doppler_bins_hz):
            acc = 0j
            for l in range(L):
                m = l - int(tau)
                if m < 0 and sc.signals_before_cpi == 'zero':
                    continue
                acc += samples[l] * cmath.exp(-2j * math.pi * f * l * sc.pri_s) * (g[l] * code[m % L]).conjugate()
            out[di, fi] = acc
    return out


def _combine(y, p_rx, sc):
    """ybar[l] = u_BS[l]^H y[l], u_BS = a_r / ||a_r||: y (T, L, N_rx) -> (T, L)."""
    a_r = ch.steering(p_rx, ch.unit_vector(sc.target_m), sc.wavelength_m)
    return np.einsum('li,tli->tl', np.conj(a_r) / np.linalg.norm(a_r, axis=-1, keepdims=True), y)


# ----------------------------------------------------------------------------- sampled map
@pytest.mark.parametrize('mode, state', [('cyclic', 'rx'), ('zero', 'rx'), ('cyclic', 'tx'), ('zero', 'tx')])
def test_sampled_aware_map_equals_a_double_loop(mode, state):
    cfg = _config(mode, state)
    sc = cfg.scenario
    _, p_tx, _ = random_dynamic_design(cfg, seed=5)
    code = probing_code(sc)
    rng = np.random.default_rng(8)
    samples = rng.standard_normal((3, sc.n_pulses)) + 1j * rng.standard_normal((3, sc.n_pulses))
    got = bs_sampled_reference(code, p_tx, cfg).map(samples)
    g = loop_reference(p_tx, sc)
    assert abs(sum(abs(x) ** 2 for x in g) - sc.n_pulses * sc.p_sen) < 1e-12  # the matched reference's energy
    for b in range(3):
        np.testing.assert_allclose(got[b], np.abs(loop_map(samples[b], g, code, sc)) ** 2, rtol=1e-11, atol=0)
    # the matched receiver ignores the trajectory: the paper's s_ref = ||s_sen|| c
    matched = bs_sampled_reference(code, p_tx, _config(mode, state, receiver='matched')).map(samples)
    np.testing.assert_allclose(matched, dd_map(samples, code, sc), rtol=1e-12)
    assert not np.allclose(matched, got, rtol=1e-3)


# ----------------------------------------------------------------------------- closed form
N_REAL = 4000


@pytest.mark.parametrize(
    'mode, state, extra',
    [('cyclic', 'rx', {}), ('zero', 'rx', {}), ('cyclic', 'rx', STRESSED), ('zero', 'tx', STRESSED)],
    ids=['cyclic', 'zero', 'cyclic-stressed', 'zero-txstate-stressed'],
)
def test_aware_expected_map_matches_mean_of_noisy_maps(mode, state, extra):
    cfg = _config(mode, state, **extra)
    sc = cfg.scenario
    w, p_tx, p_rx = random_dynamic_design(cfg, seed=11)
    code = probing_code(sc)
    kernel = DDKernel.build(code, sc)
    model = bs_map_model(pulse_channels(p_tx, p_rx, sc), w, sc, 'aware')
    expected = expected_map(model, kernel, noise=True)
    sig = synthesize_cpi(w, p_tx, p_rx, code, sc, sc.eve_grid_m[:1], np.random.default_rng(2024), n_real=N_REAL)
    maps = bs_sampled_reference(code, p_tx, cfg).map(sig.y_bs_comb)  # (T, 7, 7)
    z = z_scores(maps, expected)
    assert np.all(np.abs(z) <= 4.0), np.abs(z).max()  # as test_ddmap's BS check: each of the 49 bins within 4 SE
    # power of the test: the noise-free map is rejected on every bin (beyond the 4 SE accepted above,
    # with a margin; the true bin, the least noisy, sits near 6 SE), the matched receiver's map by far
    assert np.abs(z_scores(maps, expected_map(model, kernel, noise=False))).min() > 5
    matched = expected_map(bs_map_model(pulse_channels(p_tx, p_rx, sc), w, sc, 'matched'), kernel, noise=True)
    assert np.abs(z_scores(maps, matched)).max() > 8


def _impulse_expected_map(w, p_tx, p_rx, code, sc, noise):
    """E{D} from the paper's per-pulse equations (the loop synthesis of test_ddmap): A is linear in
    the independent unit-power symbols, so E|A|^2 = |A(no symbols)|^2 + sum over each symbol of
    |A(that symbol = 1) - A(no symbols)|^2 (+ sigma^2 sum_l |g[l] c[l - tau]|^2 for the noise)."""
    L, K, J = sc.n_pulses, sc.k_dl, sc.k_ul
    T = 1 + L * K + L * J
    s_dl = np.zeros((T, L, K), complex)
    x_ul = np.zeros((T, L, J), complex)
    t = 1
    for l in range(L):
        for k in range(K):
            s_dl[t, l, k] = 1.0
            t += 1
        for j in range(J):
            x_ul[t, l, j] = 1.0
            t += 1
    y, _, _ = paper_signals(w, p_tx, p_rx, code, s_dl, x_ul, sc, sc.eve_grid_m[:1])
    ybar = _combine(y, p_rx, sc)
    g = loop_reference(p_tx, sc)
    a = np.stack([loop_map(ybar[i], g, code, sc) for i in range(T)])
    out = np.abs(a[0]) ** 2 + np.sum(np.abs(a[1:] - a[0]) ** 2, axis=0)
    if noise:
        for di, tau in enumerate(sc.delay_bins):
            valid = [l for l in range(L) if l >= tau or sc.signals_before_cpi == 'cyclic']
            out[di] += sc.noise_power * sum(abs(g[l]) ** 2 for l in valid)
    return out


@pytest.mark.parametrize(
    'mode, state, extra',
    [('cyclic', 'rx', {}), ('zero', 'tx', STRESSED)],
    ids=['cyclic', 'zero-txstate-stressed'],
)
def test_aware_closed_form_and_surrogates_equal_the_per_pulse_equations(mode, state, extra):
    cfg = _config(mode, state, **extra)
    sc = cfg.scenario
    w, p_tx, p_rx = random_dynamic_design(cfg, seed=12)
    code = probing_code(sc)
    kernel = DDKernel.build(code, sc)
    model = bs_map_model(pulse_channels(p_tx, p_rx, sc), w, sc, 'aware')
    for noise in (False, True):
        want = _impulse_expected_map(w, p_tx, p_rx, code, sc, noise)
        np.testing.assert_allclose(expected_map(model, kernel, noise=noise), want, rtol=1e-9, atol=0)
    # every BS surrogate (SINR_BS, Xi, Pi, Theta, ...) on the aware map, by the loops of test_metrics
    a = analyse(w, p_tx, p_rx, cfg, kernel)
    ref = reference_surrogates(
        _impulse_expected_map(w, p_tx, p_rx, code, sc, False), a.eve_maps, dl_sinr(w, p_tx, sc), cfg
    )
    for name in FIELDS_SCALAR:
        np.testing.assert_allclose(getattr(a.surrogates, name), ref[name], rtol=1e-9, atol=1e-15, err_msg=name)
    # ... and they are not the matched receiver's
    matched = analyse(w, p_tx, p_rx, _config(mode, state, receiver='matched', **extra), kernel).surrogates
    assert not np.isclose(matched.sinr_bs_true, a.surrogates.sinr_bs_true, rtol=1e-3)
    np.testing.assert_allclose(matched.psi_eve, a.surrogates.psi_eve, rtol=1e-12)  # Eve is unchanged


# ----------------------------------------------------------------------------- static arrays
@pytest.mark.parametrize('state', ['rx', 'tx'])
@pytest.mark.parametrize('seed', [42, 7])
def test_static_array_aware_equals_matched(seed, state):
    aware, matched = _config(state=state), _config(state=state, receiver='matched')
    sc = aware.scenario
    d = initial_design(aware, 0.5, seed)
    kernel = DDKernel.build(d.code, sc)
    a, m = analyse(d.w, d.p_tx, d.p_rx, aware, kernel), analyse(d.w, d.p_tx, d.p_rx, matched, kernel)
    np.testing.assert_allclose(a.bs_map, m.bs_map, rtol=1e-12)
    for name in FIELDS_SCALAR:
        np.testing.assert_allclose(getattr(a.surrogates, name), getattr(m.surrogates, name), rtol=1e-10, err_msg=name)
    v = reference_weights(pulse_channels(d.p_tx, d.p_rx, sc).a_t_h, sc)
    np.testing.assert_allclose(np.abs(v), 1.0, rtol=1e-12)  # a constant phase: |v| = 1 at every pulse
    assert np.ptp(np.angle(v)) < 1e-12
    samples = synthesize_cpi(d.w, d.p_tx, d.p_rx, d.code, sc, sc.eve_grid_m[:1], np.random.default_rng(3), 5).y_bs_comb
    np.testing.assert_allclose(
        bs_sampled_reference(d.code, d.p_tx, aware).map(samples), dd_map(samples, d.code, sc), rtol=1e-12
    )


def test_broadside_static_array_has_the_matched_reference_exactly():
    """Target straight above the arrays' plane: a_t = 1, a_t^H s_sen = sqrt(N_tx) ||s_sen||, g = ||s_sen||."""
    cfg = _config(**{'scenario.target_m': [0.0, 0.0, 8.0]})
    sc = cfg.scenario
    d = initial_design(cfg, 0.5, 42)
    v = reference_weights(pulse_channels(d.p_tx, d.p_rx, sc).a_t_h, sc)
    np.testing.assert_allclose(v, 1.0, rtol=0, atol=1e-14)


@pytest.mark.parametrize('mode', ['cyclic', 'zero'])
def test_aware_receiver_undoes_a_translation_along_u(mode):
    """The translation multiplies a_t^H by exp(j 2pi 1250 l T_r): the matched BS's peak moves to
    1250 Hz (test_ddmap), the aware BS removes the phase and, without SI, sees the static map."""
    cfg = _config(mode, **{'scenario.rho_si': 0.0})
    sc = cfg.scenario
    w, p_tx, static_tx, p_rx = translated_design(cfg)
    kernel = DDKernel.build(probing_code(sc), sc)
    matched_cfg = _config(mode, receiver='matched', **{'scenario.rho_si': 0.0})
    moving = analyse(w, p_tx, p_rx, cfg, kernel).bs_map
    matched_moving = analyse(w, p_tx, p_rx, matched_cfg, kernel).bs_map
    static = analyse(w, static_tx, p_rx, matched_cfg, kernel).bs_map
    shape = moving.shape
    assert np.unravel_index(np.argmax(matched_moving), shape) == (sc.true_index[0], sc.bin_index((5, 1250.0))[1])
    assert np.unravel_index(np.argmax(moving), shape) == sc.true_index
    np.testing.assert_allclose(moving, static, rtol=1e-9, atol=1e-12 * static.max())


# ----------------------------------------------------------------------------- Monte Carlo
def test_monte_carlo_bs_outcomes_match_a_trial_loop():
    cfg = _config()
    sc, beta = cfg.scenario, cfg.sensing.beta_th
    w, p_tx, p_rx = random_dynamic_design(cfg, seed=21)
    code = probing_code(sc)
    d = Design(w, p_tx, p_rx, code, 0.5, 'test', 0, cfg.sha256)
    trials, seed = 6, 31
    r = monte_carlo(d, cfg, trials_per_point=trials, seed=seed, batch=trials * sc.n_eve)
    sig = synthesize_cpi(w, p_tx, p_rx, code, sc, sc.eve_grid_m, np.random.default_rng(seed), n_real=trials * sc.n_eve)
    g = loop_reference(p_tx, sc)
    t_idx, d_idx = sc.true_index, sc.dummy_index

    def guard(c, centre):
        return abs(c[0] - centre[0]) <= 1 and abs(c[1] - centre[1]) <= 1

    cells = [(a, b) for a in range(7) for b in range(7)]
    off = [c for c in cells if not guard(c, t_idx) and not guard(c, d_idx)]
    detected = strongest_true = 0
    for t in range(trials * sc.n_eve):
        m = np.abs(loop_map(sig.y_bs_comb[t], g, code, sc)) ** 2
        vals = np.array([m[c] for c in off])
        thr = vals.mean() + beta * math.sqrt(np.mean((vals - vals.mean()) ** 2))
        detected += m[t_idx] > thr
        above = [c for c in cells if m[c] > thr and not guard(c, d_idx)]
        strongest_true += bool(above) and max(above, key=lambda c: m[c]) == t_idx
    assert (r.bs_detected, r.bs_strongest_true) == (detected, strongest_true)

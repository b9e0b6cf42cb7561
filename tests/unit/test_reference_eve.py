"""The reference-channel Eve (docs/model.md §9, `sensing.eve_reference: direct`): her direct-path
samples against the per-pulse equation, her statistic against a plain loop over (l_tau, f, l),
her Monte-Carlo probabilities against an independent straightforward implementation, and the
`code` Eve left exactly as it was.
"""

from __future__ import annotations

import cmath
import json
import math

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.detectors.cfar import CACFAR
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.ddmap import dd_map, dd_map_with_reference
from maisac_ros.model.design import Design, initial_design
from maisac_ros.model.signals import complex_normal, eve_reference, probing_code, qpsk, synthesize_cpi
from maisac_ros.simulation.cpi import STREAM_CHANNEL, channel_cpi, cpi_rng, simulate_cpi, transmit_cpi
from maisac_ros.simulation.monte_carlo import monte_carlo
from tests.helpers.designs import random_dynamic_design

OUTCOMES = ('true', 'dummy', 'other', 'none')


def _config(mode='cyclic', reference='direct', **extra):
    return load_config(overrides={'scenario.signals_before_cpi': mode, 'sensing.eve_reference': reference, **extra})


def _walk_design(cfg, seed, rho=0.5, step_m=1e-3) -> Design:
    """A random W at full power and a random walk of per-pulse moves from a feasible static layout."""
    w, p_tx, p_rx = random_dynamic_design(cfg, seed, rho=rho, step_m=step_m)
    return Design(w, p_tx, p_rx, probing_code(cfg.scenario), rho, 'walk', seed, cfg.sha256)


def _loop_reference(x, p_tx, eve, sc):
    """r_E[l] = g_BE sum_n exp(+j 2pi/lambda u_E . p_t,n[l]) x_n[l], element by element (noise-free)."""
    d = math.dist(eve, (0.0, 0.0, 0.0))
    u = [c / d for c in eve]
    g = math.sqrt(sc.beta0) * d ** (-sc.path_loss_exponent / 2) * cmath.exp(-2j * math.pi * d / sc.wavelength_m)
    out = np.zeros(sc.n_pulses, complex)
    for l in range(sc.n_pulses):
        acc = 0j
        for n in range(sc.n_tx):
            phase = sum(u[k] * p_tx[l, n, k] for k in range(3))
            acc += cmath.exp(2j * math.pi / sc.wavelength_m * phase) * x[l, n]
        out[l] = g * acc
    return out


def _loop_statistic(z, ref, sc):
    """D(l_tau, f) = |sum_l z[l] exp(-j2pi f l T) conj(ref[l - l_tau])|^2 over (l_tau, f, l)."""
    L = sc.n_pulses
    out = np.zeros((sc.delay_bins.size, sc.doppler_bins_hz.size))
    for di, tau in enumerate(sc.delay_bins):
        for fi, f in enumerate(sc.doppler_bins_hz):
            acc = 0j
            for l in range(L):
                m = l - int(tau)
                if m < 0 and sc.signals_before_cpi == 'zero':
                    continue  # nothing was sent before the CPI
                acc += z[l] * cmath.exp(-2j * math.pi * f * l * sc.pri_s) * np.conj(ref[m % L])
            out[di, fi] = abs(acc) ** 2
    return out


# ----------------------------------------------------------------------------- synthesis
def test_direct_reference_follows_the_per_pulse_equation():
    cfg = _config()
    sc = cfg.scenario
    d = _walk_design(cfg, seed=2)
    sig = synthesize_cpi(d.w, d.p_tx, d.p_rx, d.code, sc, sc.eve_grid_m, np.random.default_rng(0), n_real=3)
    eve = np.vstack([sc.eve_grid_m[[0, 6, 15]], [[3.0, -9.0, 1.5]]])  # grid points and one off the grid
    got = eve_reference(sig.x[:, None], d.p_tx, eve, sc)  # every point per realisation
    assert got.shape == (3, 4, sc.n_pulses)
    for t in range(3):
        for e in range(4):
            want = _loop_reference(sig.x[t], d.p_tx, eve[e], sc)
            np.testing.assert_allclose(got[t, e], want, rtol=0, atol=1e-11 * np.abs(want).max())
    # one point per realisation: the same samples
    paired = eve_reference(sig.x, d.p_tx, eve[[2, 0, 3]], sc)
    np.testing.assert_allclose(paired, got[np.arange(3), [2, 0, 3]], rtol=1e-13)


def test_direct_reference_noise_is_cn_with_the_configured_power():
    cfg = _config(**{'scenario.noise_power': 0.5})
    sc = cfg.scenario
    d = _walk_design(cfg, seed=3)
    x = synthesize_cpi(d.w, d.p_tx, d.p_rx, d.code, sc, sc.eve_grid_m, np.random.default_rng(1), n_real=3000).x
    eve = sc.eve_grid_m[[1, 9]]
    noise = eve_reference(x[:, None], d.p_tx, eve, sc, np.random.default_rng(2)) - eve_reference(
        x[:, None], d.p_tx, eve, sc
    )
    assert abs(np.mean(np.abs(noise) ** 2) - 0.5) < 0.01
    assert abs(np.mean(noise.real**2) - np.mean(noise.imag**2)) < 0.01
    assert abs(np.mean(noise)) < 0.01


# ----------------------------------------------------------------------------- statistic
@pytest.mark.parametrize('mode', ['cyclic', 'zero'])
def test_dd_map_with_reference_equals_a_loop_over_delay_doppler_and_pulses(mode):
    sc = _config(mode).scenario
    rng = np.random.default_rng(8)
    samples = rng.standard_normal((3, sc.n_pulses)) + 1j * rng.standard_normal((3, sc.n_pulses))
    reference = rng.standard_normal((3, sc.n_pulses)) + 1j * rng.standard_normal((3, sc.n_pulses))
    got = dd_map_with_reference(samples, reference, sc)
    assert got.shape == (3, 7, 7)
    for b in range(3):
        want = _loop_statistic(samples[b], reference[b], sc)
        np.testing.assert_allclose(got[b], want, rtol=1e-11, atol=1e-11 * want.max())
    # one reference for many sample rows broadcasts
    np.testing.assert_allclose(
        dd_map_with_reference(samples, reference[0], sc)[2], _loop_statistic(samples[2], reference[0], sc), rtol=1e-11
    )
    # the known code as the reference is the paper's statistic
    code = probing_code(sc)
    np.testing.assert_allclose(
        dd_map_with_reference(samples, np.sqrt(sc.p_sen) * code, sc), dd_map(samples, code, sc), rtol=1e-12
    )


@pytest.mark.parametrize('mode', ['cyclic', 'zero'])
def test_reference_eve_statistic_of_a_cpi_equals_a_double_loop(mode):
    """simulate_cpi's Eve map with the direct reference = the loop statistic of her surveillance
    samples and her direct-path samples (the per-pulse equation plus the reference stream's noise)."""
    cfg = _config(mode)
    sc = cfg.scenario
    d = _walk_design(cfg, seed=4)
    eve = sc.eve_grid_m[[3, 12]]
    seed, cpi = 11, 2
    res = simulate_cpi(d, cfg, eve, seed, cpi)
    _, x = transmit_cpi(d, cfg, seed, cpi)
    rx = channel_cpi(x, d, cfg, eve, seed, cpi)
    # the channel's stream in its documented order: UL symbols, BS / Eve / UE noise, reference noise
    rng = cpi_rng(seed, cpi, STREAM_CHANNEL)
    qpsk(rng, (sc.n_pulses, sc.k_ul))
    for shape in ((1, sc.n_pulses, sc.n_rx), (1, 2, sc.n_pulses), (1, sc.n_pulses, sc.k_dl)):
        complex_normal(rng, shape, sc.noise_power)
    noise = complex_normal(rng, (2, sc.n_pulses), sc.noise_power)
    for e in range(2):
        r_e = _loop_reference(x, d.p_tx, eve[e], sc) + noise[e]
        np.testing.assert_allclose(rx['r_eve'][e], r_e, rtol=0, atol=1e-11 * np.abs(r_e).max())
        want = _loop_statistic(rx['z_eve'][e], r_e, sc)
        np.testing.assert_allclose(res.eve_map[e], want, rtol=1e-10, atol=1e-12 * want.max())
    # the code Eve of the same CPI: the same surveillance samples, the paper's reference
    code_res = simulate_cpi(d, _config(mode, 'code'), eve, seed, cpi)
    np.testing.assert_array_equal(code_res.eve_map, dd_map(rx['z_eve'], d.code, sc))
    np.testing.assert_array_equal(code_res.bs_map, res.bs_map)  # the BS is not touched
    assert not np.allclose(code_res.eve_map, res.eve_map)


# ----------------------------------------------------------------------------- Monte Carlo
def _independent_monte_carlo(design, cfg, trials, seed):
    """A straightforward implementation: per trial, draw the CPI, synthesise x, Eve's surveillance
    and direct-path samples pulse by pulse, form the map by loops and apply the paper's rule."""
    sc, beta = cfg.scenario, cfg.sensing.beta_th
    L, N, lam = sc.n_pulses, sc.n_tx, sc.wavelength_m
    l0, f_d = sc.true_bin
    rng = np.random.default_rng(seed)
    d_bt = math.dist(sc.target_m, (0.0, 0.0, 0.0))
    u_t = [c / d_bt for c in sc.target_m]
    s_sen = math.sqrt(sc.p_sen / N)

    def pg(a, b):
        dist = math.dist(a, b)
        return math.sqrt(sc.beta0) * dist ** (-sc.path_loss_exponent / 2) * cmath.exp(-2j * math.pi * dist / lam)

    def steer_h(u, p):  # a^H(p; u)_n = exp(+j 2pi/lambda u . p_n)
        return [cmath.exp(2j * math.pi / lam * sum(u[k] * p[n, k] for k in range(3))) for n in range(N)]

    t_idx, d_idx = sc.true_index, sc.dummy_index
    cells = [(a, b) for a in range(7) for b in range(7)]

    def guard(c, centre):
        return abs(c[0] - centre[0]) <= 1 and abs(c[1] - centre[1]) <= 1

    off = [c for c in cells if not guard(c, t_idx) and not guard(c, d_idx)]
    a_tgt = [steer_h(u_t, design.p_tx[l]) for l in range(L)]
    counts = np.zeros(4, int)
    for e_pos in sc.eve_grid_m:
        d_e = math.dist(e_pos, (0.0, 0.0, 0.0))
        a_eve = [steer_h([c / d_e for c in e_pos], design.p_tx[l]) for l in range(L)]
        d_te = math.dist(e_pos, sc.target_m)
        h_te = (
            sc.target_reflection
            * sc.beta0
            * (d_bt * d_te) ** (-sc.path_loss_exponent / 2)
            * cmath.exp(-2j * math.pi * (d_bt + d_te) / lam)
        )
        g_be = pg((0.0, 0.0, 0.0), e_pos)
        h_je = [math.sqrt(sc.ul_power[j]) * pg(sc.ul_users_m[j], e_pos) for j in range(sc.k_ul)]
        for _ in range(trials):
            bits = rng.integers(0, 2, (L, sc.k_dl + sc.k_ul, 2))
            sym = ((2 * bits[..., 0] - 1) + 1j * (2 * bits[..., 1] - 1)) / math.sqrt(2)
            noise = rng.standard_normal((2, L, 2)) * math.sqrt(sc.noise_power / 2)
            x = [
                [sum(design.w[n, k] * sym[l, k] for k in range(sc.k_dl)) + s_sen * design.code[l] for n in range(N)]
                for l in range(L)
            ]
            z, r = [], []
            for l in range(L):
                m = l - l0
                echo = 0j
                if m >= 0 or sc.signals_before_cpi == 'cyclic':
                    echo = (
                        h_te
                        * cmath.exp(2j * math.pi * f_d * l * sc.pri_s)
                        * sum(a_tgt[l][n] * x[m % L][n] for n in range(N))
                    )
                ul = sum(h_je[j] * sym[l, sc.k_dl + j] for j in range(sc.k_ul))
                z.append(echo + ul + complex(noise[0, l, 0], noise[0, l, 1]))
                r.append(g_be * sum(a_eve[l][n] * x[l][n] for n in range(N)) + complex(noise[1, l, 0], noise[1, l, 1]))
            m_ = _loop_statistic(z, r, sc)
            v = [m_[c] for c in off]
            mean = sum(v) / len(v)
            eta = mean + beta * math.sqrt(sum((a - mean) ** 2 for a in v) / len(v))
            above = [c for c in cells if m_[c] > eta]
            if not above:
                counts[3] += 1
                continue
            best = max(above, key=lambda c: m_[c])
            counts[0 if best == t_idx else 1 if best == d_idx else 2] += 1
    return counts


@pytest.mark.parametrize(
    'case',
    ['b1-cyclic', 'walk-zero'],
)
def test_monte_carlo_agrees_with_an_independent_implementation_within_4_se(case):
    name, mode = case.split('-')
    cfg = _config(mode)
    design = initial_design(cfg, 0.5, 42) if name == 'b1' else _walk_design(cfg, seed=6)
    trials = 40
    p = monte_carlo(design, cfg, trials_per_point=trials, seed=123).probabilities()
    counts = _independent_monte_carlo(design, cfg, trials, seed=987)
    n = counts.sum()
    assert n == trials * cfg.scenario.n_eve == p['trials']
    spread = 0
    for o, c in zip(OUTCOMES, counts, strict=True):
        q = c / n
        se = math.sqrt(p[f'p_eve_{o}_se'] ** 2 + q * (1 - q) / n)
        assert abs(p[f'p_eve_{o}'] - q) <= 4 * se + 1e-12, (o, p[f'p_eve_{o}'], q, se)
        spread += 0.05 < q < 0.95
    assert spread >= 2  # at least two outcomes with real probability mass: the test can tell


def test_direct_eve_sees_the_same_cpis_and_leaves_every_other_number_alone():
    code_cfg, direct_cfg = _config(reference='code'), _config()
    d = initial_design(code_cfg, 0.5, 42)
    a = monte_carlo(d, code_cfg, trials_per_point=10, seed=5)
    b = monte_carlo(d, direct_cfg, trials_per_point=10, seed=5)
    assert (a.eve_reference, b.eve_reference) == ('code', 'direct')
    assert (a.bs_detected, a.bs_strongest_true) == (b.bs_detected, b.bs_strongest_true)
    assert not np.array_equal(a.eve_counts, b.eve_counts)


def test_every_detector_works_on_the_direct_reference_maps():
    cfg = _config()
    d = initial_design(cfg, 0.5, 42)
    res = simulate_cpi(d, cfg, cfg.scenario.eve_grid_m[:4], seed=1, cpi=0, eve_detector=CACFAR())
    assert res.eve.outcome.shape == (4,) and res.eve.detected.shape == (4, 7, 7)
    p = monte_carlo(d, cfg, trials_per_point=5, seed=2, eve_detector=CACFAR()).probabilities()
    assert math.isclose(sum(p[f'p_eve_{o}'] for o in OUTCOMES), 1.0)


def test_a_bad_reference_option_is_one_error_naming_the_key():
    with pytest.raises(MaisacInputError) as err:
        load_config(overrides={'sensing.eve_reference': 'codebook'})
    assert 'sensing.eve_reference' in str(err.value) and 'code|direct' in str(err.value)


def test_the_option_changes_no_design_hash():
    code_cfg, direct_cfg = _config(reference='code'), _config()
    assert code_cfg.sha256 == direct_cfg.sha256 == load_config().sha256
    assert (code_cfg.sensing.eve_reference, direct_cfg.sensing.eve_reference) == ('code', 'direct')
    assert load_config().sensing.eve_reference == 'code'  # the paper's Eve is the default
    # a setting that does change designs still changes the hash
    assert _config(**{'sensing.beta_th': 2.5}).sha256 != direct_cfg.sha256


# ----------------------------------------------------------------------------- CLI and reproduce
def test_evaluate_keeps_its_keys_and_the_same_keys_describe_the_reference_channel_eve(tmp_path, capsys):
    from maisac_ros.commands.main import main
    from maisac_ros.storage.design_file import load_design

    design = tmp_path / 'b1.npz'
    assert main(['init-design', '--rho', '0.5', '-o', str(design)]) == 0
    reports = {}
    for reference in ('code', 'direct'):
        out = tmp_path / f'{reference}.json'
        argv = ['--set', f'sensing.eve_reference={reference}', 'evaluate', str(design), '--trials', '5']
        assert main([*argv, '--seed', '3', '--json', str(out)]) == 0
        reports[reference] = json.loads(out.read_text())
    text = capsys.readouterr().out
    assert 'Monte Carlo (80 trials = 5 x 16 Eve grid points): Eve' in text
    assert 'Monte Carlo (80 trials = 5 x 16 Eve grid points, reference-channel Eve): Eve' in text
    code, direct = reports['code'], reports['direct']
    assert set(code) == set(direct) and (code['eve_reference'], direct['eve_reference']) == ('code', 'direct')
    cfg = _config()
    want = monte_carlo(load_design(design, cfg), cfg, trials_per_point=5, seed=3).probabilities()
    for key, value in want.items():
        assert direct[key] == value, key
    assert direct['p_bs_detect'] == code['p_bs_detect']  # the same CPIs: only Eve's reference differs
    assert direct['expected_map_eve'] == code['expected_map_eve']  # the surrogates stay the paper's


def test_bad_reference_option_on_the_command_line_is_one_line_exit_2(tmp_path, capsys):
    from maisac_ros.commands.main import main

    out = tmp_path / 'd.npz'  # (a missing input file would be the error: arguments are checked first)
    assert main(['--set', 'sensing.eve_reference=both', 'init-design', '--rho', '0.5', '-o', str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'Traceback' not in err and not out.exists()
    assert err.startswith('maisac init-design: error: sensing.eve_reference') and 'code|direct' in err


def test_reproduce_with_the_reference_channel_eve_reuses_the_designs(tmp_path):
    from maisac_ros.storage.design_file import load_design
    from maisac_ros.studies.reproduce import reproduce

    small = {
        'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
        'optimizer.random_starts': 1,
        'optimizer.beam.powell_maxiter': 2,
    }
    code_cfg = load_config(overrides=small)
    direct_cfg = load_config(overrides={**small, 'sensing.eve_reference': 'direct'})
    code = reproduce(code_cfg, 'fig2', tmp_path, jobs=1, trials=4, quiet=True)
    direct = reproduce(direct_cfg, 'fig2', tmp_path, jobs=1, trials=4, quiet=True)
    assert all(r['reused'] for r in direct) and not any(r['reused'] for r in code)
    assert {r['eve_reference'] for r in code} == {'code'} and {r['eve_reference'] for r in direct} == {'direct'}
    assert json.loads((tmp_path / 'results.json').read_text()) == code  # the paper Eve's results stay
    assert json.loads((tmp_path / 'results_direct.json').read_text()) == direct
    assert json.loads((tmp_path / 'run_direct.json').read_text())['eve_reference'] == 'direct'
    assert (tmp_path / 'fig2_direct.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    for c, d in zip(code, direct, strict=True):
        assert (c['scheme'], c['rho'], c['design']) == (d['scheme'], d['rho'], d['design'])
        assert c['p_bs_detect'] == d['p_bs_detect']
        p = monte_carlo(load_design(tmp_path / d['design'], direct_cfg), direct_cfg, trials_per_point=4)
        assert d['p_eve_dummy'] == p.probabilities()['p_eve_dummy']


def test_mean_maps_of_the_code_eve_tend_to_the_closed_form():
    from maisac_ros.model.ddmap import DDKernel, expected_map
    from maisac_ros.model.signals import eve_observation
    from maisac_ros.simulation.monte_carlo import mean_eve_maps

    cfg = _config(reference='code')
    sc = cfg.scenario
    d = _walk_design(cfg, seed=9)
    got = mean_eve_maps(d, cfg, np.array([2, 11]), n_real=4000, seed=4)
    want = expected_map(eve_observation(d.w, d.p_tx, sc.eve_grid_m[[2, 11]], sc), DDKernel.build(d.code, sc), True)
    np.testing.assert_allclose(got, want, rtol=0.12)
    direct = mean_eve_maps(d, _config(), np.array([2, 11]), n_real=50, seed=4)
    assert direct.shape == want.shape and not np.allclose(direct / direct.max(), want / want.max(), rtol=0.12)

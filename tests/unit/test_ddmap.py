"""DD maps (paper §III, docs/model.md §4-§5): closed form vs Monte Carlo over the per-pulse synthesis,
the matched filter vs a plain double loop, Doppler from motion, and the guard/ring/remainder regions.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import replace

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.model import channels as ch
from maisac_ros.model.ddmap import DDKernel, SampledMapReference, dd_map, expected_map, region_masks
from maisac_ros.model.design import initial_design
from maisac_ros.model.geometry import random_static_layout, regions_for
from maisac_ros.model.signals import bs_observation, eve_observation, probing_code, propagate, synthesize_cpi
from tests.helpers.designs import STRESSED, random_dynamic_design, translated_design
from tests.helpers.paper_loops import paper_signals
from tests.helpers.stats import z_scores


def _config(mode='cyclic', state='rx', **extra):
    return load_config(overrides={'scenario.signals_before_cpi': mode, 'scenario.echo_tx_state': state, **extra})


# ----------------------------------------------------------------------------- (a) closed form vs Monte Carlo


def _agrees(z):
    """Mean within 3 SE of the closed form, judged over many bins at once.

    With ~800 bins per map set, about 0.3 % of them exceed 3 SE by chance even when the closed
    form is exact (the bin means are only asymptotically normal), so "every bin within 3 SE"
    cannot hold as a statistical statement. We require almost every bin within 3 SE (<= 1.5 %
    outside, expected ~0.3 %) and none beyond 5.5 SE; a wrong closed form fails both by far (see
    the power checks below).
    """
    z = np.abs(np.concatenate([np.ravel(a) for a in z]))
    return float(np.mean(z > 3)) <= 0.015 and float(z.max()) <= 5.5


N_REAL = 4000


@pytest.mark.parametrize(
    'mode, state, extra',
    [
        ('cyclic', 'rx', {}),
        ('zero', 'rx', {}),
        ('cyclic', 'rx', STRESSED),
        ('zero', 'tx', STRESSED),
    ],
    ids=['cyclic', 'zero', 'cyclic-stressed', 'zero-txstate-stressed'],
)
def test_expected_map_matches_mean_of_noisy_maps(mode, state, extra):
    cfg = _config(mode, state, **extra)
    sc = cfg.scenario
    w, p_tx, p_rx = random_dynamic_design(cfg, seed=11)
    code = probing_code(sc)
    kernel = DDKernel.build(code, sc)
    eve = sc.eve_grid_m
    bs_model = bs_observation(w, p_tx, p_rx, sc)
    eve_model = eve_observation(w, p_tx, eve, sc)
    exp_bs = expected_map(bs_model, kernel, noise=True)
    exp_eve = expected_map(eve_model, kernel, noise=True)
    assert exp_bs.shape == (7, 7) and exp_eve.shape == (16, 7, 7)

    sig = synthesize_cpi(w, p_tx, p_rx, code, sc, eve, np.random.default_rng(2024), n_real=N_REAL)
    maps_bs = dd_map(sig.y_bs_comb, code, sc)  # (T, 7, 7)
    maps_eve = dd_map(sig.z_eve, code, sc)  # (T, 16, 7, 7)
    z_bs, z_eve = z_scores(maps_bs, exp_bs), z_scores(maps_eve, exp_eve)
    assert _agrees([z_bs, z_eve]), (np.abs(z_bs).max(), np.abs(z_eve).max(), np.mean(np.abs(z_eve) > 3))
    assert np.all(np.abs(z_bs) <= 4.0), np.abs(z_bs).max()  # the BS's 49 bins: every one within 4 SE

    # power of the test: dropping the sigma^2 term is rejected on every bin of every map
    assert np.abs(z_scores(maps_eve, expected_map(eve_model, kernel, noise=False))).min() > 6
    assert np.abs(z_scores(maps_bs, expected_map(bs_model, kernel, noise=False))).min() > 6
    if extra:
        # ... and so is treating the echo and SI copies of a DL symbol as independent (no coherent cross term)
        no_cross = expected_map(replace(bs_model, sym_direct=None), kernel, noise=True)
        no_cross = no_cross + sc.p_sen * (np.sum(np.abs(bs_model.sym_direct) ** 2, axis=-2) @ kernel.ref_power)[:, None]
        assert np.abs(z_scores(maps_bs, no_cross)).max() > 8


# ----------------------------------------------------------------------------- synthesis vs the paper's equations


@pytest.mark.parametrize('mode, state', [('cyclic', 'rx'), ('zero', 'rx'), ('cyclic', 'tx'), ('zero', 'tx')])
def test_synthesis_follows_the_papers_per_pulse_equations(mode, state):
    cfg = _config(mode, state, **{'scenario.rho_si': 0.05})
    sc = cfg.scenario
    w, p_tx, p_rx = random_dynamic_design(cfg, seed=3)
    code = probing_code(sc)
    eve = sc.eve_grid_m[[0, 7, 15]]
    sig = synthesize_cpi(w, p_tx, p_rx, code, sc, eve, np.random.default_rng(1), n_real=2, noise=False)
    y, z, y_ue = paper_signals(w, p_tx, p_rx, code, sig.s_dl, sig.x_ul, sc, eve)
    np.testing.assert_allclose(sig.y_bs, y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sig.z_eve, z, rtol=0, atol=1e-13)
    np.testing.assert_allclose(sig.y_ue, y_ue, rtol=0, atol=1e-12)
    # target-matched combiner u_BS = a_r / ||a_r||
    a_r = ch.steering(p_rx, ch.unit_vector(sc.target_m), sc.wavelength_m)
    comb = np.einsum('li,tli->tl', np.conj(a_r) / np.linalg.norm(a_r, axis=-1, keepdims=True), y)
    np.testing.assert_allclose(sig.y_bs_comb, comb, rtol=0, atol=1e-12)
    # x[l] = W s[l] + s_sen c[l], E||x||^2 = ||W||_F^2 + P_sen
    np.testing.assert_allclose(sig.x, sig.s_dl @ w.T + np.sqrt(sc.p_sen / sc.n_tx) * code[:, None], atol=1e-15)

    # the linear-combination model the closed form is built on reproduces the same samples
    L, l0 = sc.n_pulses, sc.true_bin[0]
    lag = (np.arange(L) - l0) % L
    for model, samples in (
        (bs_observation(w, p_tx, p_rx, sc), sig.y_bs_comb),
        (eve_observation(w, p_tx, eve, sc), sig.z_eve),
    ):
        r = model.code_echo * code[lag] + np.einsum('...kl,tlk->t...l', model.sym_echo, sig.s_dl[:, lag])
        if getattr(model, 'observer_gain', None) is not None:  # common echo seen through h_tar,E per observer
            r = model.observer_gain[:, None] * r[..., None, :]
        r = r + np.einsum('...jl,tlj->t...l', model.ul, sig.x_ul)
        if model.code_direct is not None:
            r = r + model.code_direct * code + np.einsum('...kl,tlk->t...l', model.sym_direct, sig.s_dl)
        np.testing.assert_allclose(r, samples, rtol=0, atol=1e-12)


def test_noise_is_cn_with_the_configured_power():
    cfg = _config(**{'scenario.noise_power': 0.5})
    sc = cfg.scenario
    w, p_tx, p_rx = random_dynamic_design(cfg, seed=4)
    code = probing_code(sc)
    clean = synthesize_cpi(w, p_tx, p_rx, code, sc, sc.eve_grid_m, np.random.default_rng(9), n_real=3000, noise=False)
    y_bs, _, z_eve, y_ue = propagate(clean.x, clean.x_ul, p_tx, p_rx, sc, sc.eve_grid_m, np.random.default_rng(10))
    for noise in (y_bs - clean.y_bs, z_eve - clean.z_eve, y_ue - clean.y_ue):
        assert abs(np.mean(np.abs(noise) ** 2) - 0.5) < 0.01
        assert abs(np.mean(noise.real**2) - np.mean(noise.imag**2)) < 0.01
        assert abs(np.mean(noise)) < 0.01


# ----------------------------------------------------------------------------- (b) dd_map vs a double loop
@pytest.mark.parametrize('mode', ['cyclic', 'zero'])
def test_dd_map_equals_a_double_loop(mode):
    sc = _config(mode).scenario
    rng = np.random.default_rng(8)
    samples = rng.standard_normal((3, sc.n_pulses)) + 1j * rng.standard_normal((3, sc.n_pulses))
    code = probing_code(sc)
    L = sc.n_pulses

    def s_ref(m):
        if m < 0 and mode == 'zero':
            return 0.0
        return math.sqrt(sc.p_sen) * code[m % L]

    got = dd_map(samples, code, sc)
    assert got.shape == (3, 7, 7)
    for b in range(3):
        for di, tau in enumerate(sc.delay_bins):
            for fi, f in enumerate(sc.doppler_bins_hz):
                acc = 0j
                for l in range(L):
                    acc += samples[b, l] * cmath.exp(-2j * math.pi * f * l * sc.pri_s) * np.conj(s_ref(l - int(tau)))
                assert abs(got[b, di, fi] - abs(acc) ** 2) < 1e-11 * max(1.0, abs(acc) ** 2)
    # one CPI (L,) and a reference built once (what the nodes keep per design) give the same maps
    ref = SampledMapReference.build(code, sc)
    np.testing.assert_allclose(dd_map(samples[1], code, sc), got[1], rtol=1e-12)
    np.testing.assert_allclose(ref.map(samples[2]), got[2], rtol=1e-12)


def test_probing_code_is_seeded_unit_modulus():
    sc = load_config().scenario
    c = probing_code(sc)
    np.testing.assert_allclose(np.abs(c), 1.0, atol=1e-15)
    expected = np.exp(2j * np.pi * np.random.default_rng(42).uniform(0.0, 1.0, 16))
    np.testing.assert_allclose(c, expected, atol=1e-15)


# ----------------------------------------------------------------------------- (c) static -> true bin
@pytest.mark.parametrize('rho', [0.1, 0.5, 1.0])
@pytest.mark.parametrize('seed', [42, 7])
def test_static_design_peaks_on_the_true_bin_at_every_eve_point(rho, seed):
    cfg = load_config()
    sc = cfg.scenario
    d = initial_design(cfg, rho, seed)
    kernel = DDKernel.build(d.code, sc)
    for noise in (False, True):
        eve = expected_map(eve_observation(d.w, d.p_tx, sc.eve_grid_m, sc), kernel, noise=noise)
        flat = eve.reshape(16, -1).argmax(axis=-1)
        assert np.all(flat == sc.true_index[0] * 7 + sc.true_index[1])
        assert sc.delay_bins[sc.true_index[0]] == 5 and sc.doppler_bins_hz[sc.true_index[1]] == 0.0


@pytest.mark.parametrize('seed', range(5))
def test_static_sensing_only_peaks_on_the_true_bin(seed):
    cfg = load_config()
    sc = cfg.scenario
    p_tx, _ = random_static_layout(cfg, regions_for(0.5, cfg.geometry), np.random.default_rng(seed))
    kernel = DDKernel.build(probing_code(sc), sc)
    eve = expected_map(eve_observation(np.zeros((6, 2)), p_tx, sc.eve_grid_m, sc), kernel, noise=True)
    assert np.all(eve.reshape(16, -1).argmax(axis=-1) == 5 * 7 + 3)


# ----------------------------------------------------------------------------- (d) motion along u -> Doppler


@pytest.mark.parametrize('mode', ['cyclic', 'zero'])
def test_translation_along_u_moves_the_peak_to_1250_hz(mode):
    cfg = _config(mode)
    sc = cfg.scenario
    w, p_tx, _, p_rx = translated_design(cfg)
    kernel = DDKernel.build(probing_code(sc), sc)
    target = (list(sc.delay_bins).index(5), list(sc.doppler_bins_hz).index(1250.0))
    eve = expected_map(eve_observation(w, p_tx, sc.eve_grid_m, sc), kernel)
    bs = expected_map(bs_observation(w, p_tx, p_rx, sc), kernel)
    for m in list(eve) + [bs]:
        assert np.unravel_index(np.argmax(m), m.shape) == target


@pytest.mark.parametrize('mode', ['cyclic', 'zero'])
def test_translation_is_an_exact_doppler_shift_of_the_static_map(mode):
    """The motion multiplies a_t^H by exp(j 2pi 1250 l T_r): A(tau, f) -> A(tau, f - 1250). Without SI
    (which the motion changes too) the BS map is shifted exactly as well."""
    cfg = _config(mode, **{'scenario.rho_si': 0.0})
    sc = cfg.scenario
    w, p_tx, static_tx, p_rx = translated_design(cfg)
    kernel = DDKernel.build(probing_code(sc), sc)
    for f_map in (
        lambda p: expected_map(eve_observation(w, p, sc.eve_grid_m, sc), kernel, noise=True),
        lambda p: expected_map(bs_observation(w, p, p_rx, sc), kernel, noise=True),
    ):
        moving, static = f_map(p_tx), f_map(static_tx)
        # Doppler columns f in {-625 .. 1875} equal the static columns f - 1250 in {-1875 .. 625}
        np.testing.assert_allclose(moving[..., 2:], static[..., :5], rtol=1e-9, atol=1e-12 * static.max())


# ----------------------------------------------------------------------------- (e) region masks
TRUE_REGIONS = """
.......
.......
RRRRRRR
RRRRRRR
RRGGGRR
RRGGGRR
RRGGGRR
"""
DUMMY_REGIONS = """
..RRGGG
..RRGGG
..RRGGG
..RRRRR
..RRRRR
.......
.......
"""


def _hand(picture):
    rows = np.array([list(r) for r in picture.split()])
    return rows == 'G', rows == 'R', rows == '.'


@pytest.mark.parametrize(
    'center, picture, counts',
    [
        ((5, 3), TRUE_REGIONS, (9, 26, 14)),  # true bin (5, 0 Hz)
        ((1, 5), DUMMY_REGIONS, (9, 16, 24)),  # dummy bin (1, 1250 Hz)
    ],
    ids=['true', 'dummy'],
)
def test_region_masks_match_a_hand_count(center, picture, counts):
    sc = load_config().scenario
    assert center in (sc.true_index, sc.dummy_index)
    m = region_masks(center, (7, 7), (1, 1), (2, 2))
    guard, ring, rem = _hand(picture)
    np.testing.assert_array_equal(m.guard, guard)
    np.testing.assert_array_equal(m.ring, ring)
    np.testing.assert_array_equal(m.remainder, rem)
    assert (m.guard.sum(), m.ring.sum(), m.remainder.sum()) == counts
    # a partition of the grid
    total = m.guard.astype(int) + m.ring.astype(int) + m.remainder.astype(int)
    assert np.all(total == 1)


def test_region_masks_do_not_wrap():
    m = region_masks((5, 3), (7, 7), (1, 1), (2, 2))
    assert m.remainder[0, 3]  # 5 delay bins away (2 if the grid wrapped)
    m = region_masks((1, 5), (7, 7), (1, 1), (2, 2))
    assert m.remainder[1, 0]  # 5 Doppler bins away (2 if the grid wrapped)


@pytest.mark.parametrize('guard, ring', [((0, 1), (1, 2)), ((1, 0), (2, 1)), ((2, 2), (1, 1))])
def test_region_masks_other_sizes_against_a_loop(guard, ring):
    for center in ((0, 0), (3, 3), (6, 2), (5, 3)):
        m = region_masks(center, (7, 7), guard, ring)
        for a in range(7):
            for b in range(7):
                da, db = abs(a - center[0]), abs(b - center[1])
                g = da <= guard[0] and db <= guard[1]
                r = not g and da <= guard[0] + ring[0] and db <= guard[1] + ring[1]
                assert (m.guard[a, b], m.ring[a, b], m.remainder[a, b]) == (g, r, not g and not r)


def test_every_bin_within_3_se_on_the_shipped_scenario():
    """The issue's literal check on the shipped scenario: benchmark 1 at rho = 0.5 with the
    config's own seeds, 2000 realisations, every bin of the BS map and of Eve's map (grid point 0)
    within 3 SE of the closed form. (Per seed a correct model passes this ~77 % of the time over
    98 bins; the seed is the configured evaluation seed, not a chosen one. The test above judges
    all grid points, modes and stressed scenarios with a criterion that holds for every seed.)"""
    from maisac_ros.config import load_config
    from maisac_ros.model.design import initial_design

    cfg = load_config()
    sc = cfg.scenario
    d = initial_design(cfg, 0.5, cfg.optimizer.seed)
    kernel = DDKernel.build(d.code, sc)
    eve = sc.eve_grid_m[:1]
    sig = synthesize_cpi(d.w, d.p_tx, d.p_rx, d.code, sc, eve, np.random.default_rng(cfg.evaluation.seed), n_real=2000)
    z_bs = z_scores(
        dd_map(sig.y_bs_comb, d.code, sc), expected_map(bs_observation(d.w, d.p_tx, d.p_rx, sc), kernel, noise=True)
    )
    z_eve = z_scores(
        dd_map(sig.z_eve, d.code, sc), expected_map(eve_observation(d.w, d.p_tx, eve, sc), kernel, noise=True)
    )
    assert np.all(np.abs(z_bs) < 3) and np.all(np.abs(z_eve) < 3), (np.abs(z_bs).max(), np.abs(z_eve).max())

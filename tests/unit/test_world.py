"""The world (docs/model.md §11): each impairment at strength 0 is exactly the ideal world, and its
statistics against an independent computation.

* defaults: the ideal world, out of the design hash; every key validated (test_cli_inputs: exit 2);
* strength 0 of every key (written out) gives the ideal world's Monte Carlo and CPI to the bit, and
  an impairment that touches one receiver moves no draw of the others;
* position jitter: the world's signals are the ideal model's at the jittered positions (fed
  explicitly); the offsets are N(0, sigma^2) per antenna, pulse and trial on x and y; bias held per
  trial; the port grid snaps before them;
* CSI error: the empirical covariance of the error over trials is eps^2 |h|^2 per element, held over
  the pulses; the BS echo is the full round-trip matrix (alpha a_r a_t^H + E) x, written out;
* Rician user links: mean sqrt(K/(K+1)) h, scattered power |h|^2 / (K+1);
* Swerling 1 / 2: the amplitude is CN(0, 1) (|a|^2 exponential), per trial or per pulse, the
  same for BS and Eve;
* Eve's CFO shifts her map by f_cfo / (1 / L T_r) Doppler bins; her phase noise is a random walk of
  the given step;
* clutter: a direct double loop over scatterers, pulses and antennas with docs/model.md §11's gains
  and lags; the target offset and the world's rho_SI written out from their formulas;
* Eve's points (uniform, dense, distance), per-point Monte Carlo, and the constraint counts of the
  world's positions against `geometry.check_constraints`.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.errors import MaisacInputError
from maisac_ros.model import channels as ch
from maisac_ros.model.ddmap import dd_map
from maisac_ros.model.design import initial_design
from maisac_ros.model.geometry import check_constraints, regions_for
from maisac_ros.model.signals import (
    design_links,
    doppler_phase,
    echo_indices,
    propagate_links,
    qpsk,
    transmit,
)
from maisac_ros.model.world import IMPAIRMENT_STREAMS, clutter_lag, eve_points, realise, snap_to_ports
from maisac_ros.simulation.cpi import channel_cpi, simulate_cpi, transmit_cpi
from maisac_ros.simulation.monte_carlo import monte_carlo

BASE = load_config()
SC = BASE.scenario
L = SC.n_pulses


@pytest.fixture(scope='module')
def design():
    from tests.helpers.designs import random_dynamic_design

    w, p_tx, p_rx = random_dynamic_design(BASE, seed=3)
    b1 = initial_design(BASE, 0.5, 42)
    from dataclasses import replace

    return replace(b1, w=w, p_tx=p_tx, p_rx=p_rx)


def _streams(seed=0):
    return lambda impairment: np.random.default_rng([seed, 99, impairment])


def _world(overrides, design, n, rho=None):
    """The world of `overrides` for n trials of a design's trajectories (the grid's Eve points)."""
    cfg = load_config(overrides=overrides)
    return realise(design.p_tx, design.p_rx, cfg, SC.eve_grid_m, _streams(), n, rho=rho)


def _signals(config, design, n, eve=None, seed=1):
    """Noise-free transmitted / UL signals of n realisations and the world of config (T = n)."""
    sc = config.scenario
    rng = np.random.default_rng(seed)
    s_dl = qpsk(rng, (n, L, sc.k_dl))
    x_ul = qpsk(rng, (n, L, sc.k_ul))
    x = transmit(design.w, design.code, s_dl, sc)
    eve = sc.eve_grid_m if eve is None else eve
    world = realise(design.p_tx, design.p_rx, config, eve, _streams(seed), n, rho=design.rho)
    return x, x_ul, world


# ----------------------------------------------------------------------------- config
def test_the_default_world_is_ideal_and_changes_no_design_hash():
    assert BASE.world.ideal and BASE.world.eve_positions.kind == 'grid'
    moved = load_config(overrides={'world.position_jitter_m': 0.002, 'world.csi_error': 0.1})
    assert not moved.world.ideal
    assert set(moved.world.impairments) == {'position_jitter_m', 'csi_error'}
    assert moved.sha256 == BASE.sha256  # a world changes no design
    assert moved.world_sha256 != BASE.world_sha256


@pytest.mark.parametrize(
    ('key', 'value', 'needle'),
    [
        ('world.position_jitter_m', -0.001, '[0, 1]'),
        ('world.position_bias_m', -1, '[0, 1]'),
        ('world.csi_error', -0.1, '[0, 10]'),
        ('world.port_pitch_m', -0.002, '[0, 1]'),
        ('world.swerling', 3, '0|1|2'),
        ('world.rician_k_db', 'high', 'inf'),
        ('world.rician_k_db', float('nan'), 'inf'),
        ('world.eve_phase_noise_rad', -1, '[0, 10]'),
        ('world.eve_positions', 'everywhere', 'uniform:N'),
        ('world.eve_positions', 'distance:-3', 'D > 0'),
        ('world.rho_si', 1.5, '[0, 1]'),
        ('world.clutter', [{'position_m': [1, 2]}], 'shape (3)'),
        ('world.clutter', [{'position_m': [1, 2, 0], 'reflectivity': 'big'}], '[re, im]'),
        ('world.clutter', [{'position_m': [1, 2, 0], 'reflectivity': 1, 'rcs': 2}], 'known key'),
        ('world.target_offset_m', [1, 2], 'shape (3)'),
        ('world.no_such_impairment', 1, 'known key of world'),
    ],
)
def test_bad_world_keys_name_the_key_and_the_range(key, value, needle):
    with pytest.raises(MaisacInputError) as err:
        load_config(overrides={key: value})
    text = str(err.value)
    assert key.split('.')[1] in text and needle in text, text
    assert '\n' not in text


def test_rician_k_accepts_inf_spellings():
    for value in ('inf', '.inf', float('inf')):
        assert math.isinf(load_config(overrides={'world.rician_k_db': value}).world.rician_k_db)
    assert load_config(overrides={'world.rician_k_db': -3}).world.rician_k_db == -3.0


# ----------------------------------------------------------------------------- strength 0
ZEROS = [
    {'world.csi_error': 0.0},
    {'world.target_offset_m': [0.0, 0.0, 0.0]},
    {'world.position_jitter_m': 0.0},
    {'world.position_bias_m': 0.0},
    {'world.port_pitch_m': 0.0},
    {'world.clutter': []},
    {'world.rician_k_db': 'inf'},
    {'world.swerling': 0},
    {'world.eve_cfo_hz': 0.0},
    {'world.eve_phase_noise_rad': 0.0},
    {'world.rho_si': None},
]


@pytest.fixture(scope='module')
def ideal_runs(design):
    out = {}
    for name, overrides in (('code', {}), ('direct', {'sensing.eve_reference': 'direct'})):
        cfg = load_config(overrides=overrides)
        out[name] = (
            monte_carlo(design, cfg, trials_per_point=12, seed=5),
            simulate_cpi(design, cfg, SC.eve_grid_m[6], 4, 2),
        )
    return out


@pytest.mark.parametrize('overrides', ZEROS, ids=lambda o: next(iter(o)))
@pytest.mark.parametrize('eve', ['code', 'direct'])
def test_every_impairment_at_strength_zero_is_the_ideal_world(design, ideal_runs, overrides, eve):
    extra = {'sensing.eve_reference': 'direct'} if eve == 'direct' else {}
    cfg = load_config(overrides={**overrides, **extra})
    assert cfg.world.ideal
    mc, cpi = monte_carlo(design, cfg, trials_per_point=12, seed=5), simulate_cpi(design, cfg, SC.eve_grid_m[6], 4, 2)
    ref_mc, ref_cpi = ideal_runs[eve]
    assert np.array_equal(mc.eve_counts, ref_mc.eve_counts)
    assert (mc.bs_detected, mc.bs_strongest_true) == (ref_mc.bs_detected, ref_mc.bs_strongest_true)
    assert np.array_equal(cpi.eve_map, ref_cpi.eve_map) and np.array_equal(cpi.bs_map, ref_cpi.bs_map)


def test_an_impairment_of_one_receiver_moves_no_draw_of_the_others(design, ideal_runs):
    """Eve's oscillator touches Eve only: the BS sees the very same trials (same counts, same maps)."""
    ref_mc, ref_cpi = ideal_runs['code']
    cfg = load_config(overrides={'world.eve_cfo_hz': 300.0, 'world.eve_phase_noise_rad': 0.2})
    mc, cpi = monte_carlo(design, cfg, trials_per_point=12, seed=5), simulate_cpi(design, cfg, SC.eve_grid_m[6], 4, 2)
    assert (mc.bs_detected, mc.bs_strongest_true) == (ref_mc.bs_detected, ref_mc.bs_strongest_true)
    assert np.array_equal(cpi.bs_map, ref_cpi.bs_map)
    assert not np.array_equal(cpi.eve_map, ref_cpi.eve_map)
    # and every impairment leaves the channel's own draws (UL symbols) and bs_tx's alone
    jitter = load_config(overrides={'world.position_jitter_m': 0.001, 'world.csi_error': 0.2})
    x_a = transmit_cpi(design, BASE, 4, 2)[1]
    x_b = transmit_cpi(design, jitter, 4, 2)[1]
    assert np.array_equal(x_a, x_b)
    assert np.array_equal(
        channel_cpi(x_a, design, BASE, SC.eve_grid_m[6], 4, 2)['x_ul'],
        channel_cpi(x_b, design, jitter, SC.eve_grid_m[6], 4, 2)['x_ul'],
    )


# ----------------------------------------------------------------------------- positions
def test_jittered_world_is_the_ideal_model_at_the_jittered_positions(design):
    cfg = load_config(overrides={'world.position_jitter_m': 0.002})
    x, x_ul, world = _signals(cfg, design, 6)
    y_bs, y_comb, z_eve, y_ue = propagate_links(x, x_ul, world.links, SC, None)
    assert world.p_tx.shape == (6, L, SC.n_tx, 3)
    believed = design_links(design.p_tx, design.p_rx, SC, SC.eve_grid_m)
    for t in range(6):
        links = design_links(world.p_tx[t], world.p_rx[t], SC, SC.eve_grid_m)
        ref = propagate_links(x[t : t + 1], x_ul[t : t + 1], links, SC, None)
        np.testing.assert_allclose(y_bs[t], ref[0][0], rtol=0, atol=1e-13)
        np.testing.assert_allclose(z_eve[t], ref[2][0], rtol=0, atol=1e-13)
        np.testing.assert_allclose(y_ue[t], ref[3][0], rtol=0, atol=1e-13)
        # the BS combines with its designed positions, not the world's
        np.testing.assert_allclose(y_comb[t], np.einsum('li,li->l', believed.combiner_h, y_bs[t]), atol=1e-13)


def test_jitter_and_bias_statistics_and_the_port_grid():
    pitch, sigma = 0.004, 0.0015
    cfg = load_config(overrides={'world.position_jitter_m': sigma})
    b1 = initial_design(BASE, 0.5, 42)
    T = 3000
    w = realise(b1.p_tx, b1.p_rx, cfg, SC.eve_grid_m, _streams(), T)
    off = w.p_tx - b1.p_tx
    assert np.all(off[..., 2] == 0)
    xy = off[..., :2]
    assert abs(xy.mean()) < 4 * sigma / math.sqrt(xy.size)
    assert abs(xy.std() / sigma - 1) < 0.01
    # independent from pulse to pulse and between x and y
    assert abs(np.corrcoef(xy[:, 0, 0, 0], xy[:, 1, 0, 0])[0, 1]) < 0.06
    assert abs(np.corrcoef(xy[:, 0, 0, 0], xy[:, 0, 0, 1])[0, 1]) < 0.06
    bias = realise(
        b1.p_tx, b1.p_rx, load_config(overrides={'world.position_bias_m': sigma}), SC.eve_grid_m, _streams(), T
    )
    b_off = (bias.p_rx - b1.p_rx)[..., :2]
    assert np.all(b_off == b_off[:, :1])  # held over the CPI's pulses
    assert abs(b_off[:, 0].std() / sigma - 1) < 0.02
    # the port grid first: every world position a multiple of the pitch, at most pitch/2 away
    snapped = realise(
        b1.p_tx, b1.p_rx, load_config(overrides={'world.port_pitch_m': pitch}), SC.eve_grid_m, _streams(), 2
    )
    assert snapped.p_tx.shape == b1.p_tx.shape  # nothing drawn: shared by every trial
    ratio = snapped.p_tx[..., :2] / pitch
    np.testing.assert_allclose(ratio, np.round(ratio), atol=1e-9)
    assert np.all(np.abs(snapped.p_tx - b1.p_tx)[..., :2] <= pitch / 2 + 1e-15)
    both = realise(
        b1.p_tx,
        b1.p_rx,
        load_config(overrides={'world.port_pitch_m': pitch, 'world.position_jitter_m': sigma}),
        SC.eve_grid_m,
        _streams(),
        4,
    )
    jitter_only = realise(b1.p_tx, b1.p_rx, cfg, SC.eve_grid_m, _streams(), 4)
    np.testing.assert_allclose(both.p_tx - snap_to_ports(b1.p_tx, pitch), jitter_only.p_tx - b1.p_tx, atol=1e-15)


def test_world_position_counts_match_the_constraint_check():
    cfg = load_config(overrides={'world.position_jitter_m': 0.004})
    b1 = initial_design(BASE, 0.5, 42)
    w = realise(b1.p_tx, b1.p_rx, cfg, SC.eve_grid_m, _streams(), 5, rho=0.5)
    regions = regions_for(0.5, BASE.geometry)
    found: dict[str, int] = {}
    for t in range(5):
        for v in check_constraints(w.p_tx[t], w.p_rx[t], regions, BASE.geometry):
            key = f'1a_{v.array}' if v.constraint == '1a' else v.constraint
            found[key] = found.get(key, 0) + 1
    counted = {k: v for k, v in w.violations.items() if k != 'checked' and v}
    assert counted == found and sum(found.values()) > 0
    n_tx = SC.n_tx
    assert w.violations['checked']['1d'] == 5 * L * n_tx * (n_tx - 1) // 2
    assert w.violations['checked']['1b'] == 5 * (L - 1) * n_tx


# ----------------------------------------------------------------------------- channels
def test_csi_error_covariance_is_eps2_h2_per_element_held_over_the_cpi(design):
    eps, T = 0.3, 4000
    cfg = load_config(overrides={'world.csi_error': eps})
    w = realise(design.p_tx, design.p_rx, cfg, SC.eve_grid_m, _streams(), T)
    believed = design_links(design.p_tx, design.p_rx, SC, SC.eve_grid_m)
    target = believed.echoes[0]
    for name, world_h, h in (
        ('dl', w.links.h_dl, believed.h_dl),
        ('ul', w.links.h_ul, believed.h_ul),
        ('si', w.links.h_si, believed.h_si),
    ):
        err = world_h - h  # (T, L, ...)
        assert np.allclose(err / np.abs(h), err[:, :1] / np.abs(h[:1])), name  # the same n at every pulse
        n = (err / (eps * np.abs(h)))[:, 0].reshape(T, -1)
        cov = n.T @ np.conj(n) / T  # E[n n^H]: identity
        pseudo = n.T @ n / T  # E[n n^T]: zero (circular)
        assert np.max(np.abs(cov - np.eye(n.shape[1]))) < 0.12, name
        assert np.max(np.abs(pseudo)) < 0.12, name
    echo = w.links.echoes[0]
    for err, scale in ((echo.bs_error, abs(target.bs_gain)), (echo.eve_error, np.abs(target.eve_gain)[:, None])):
        n = (err / (eps * scale)).reshape(T, -1)
        assert abs(np.mean(np.abs(n) ** 2) - 1) < 0.02 and abs(np.mean(n**2)) < 0.02


def test_csi_error_bs_echo_is_the_full_round_trip_matrix(design):
    """Noise-free BS samples against (alpha a_r a_t^H + E) x[l - l0] dop[l] + H_si x + h_ul x_ul, written out."""
    cfg = load_config(overrides={'world.csi_error': 0.4})
    x, x_ul, w = _signals(cfg, design, 3)
    y_bs, _, z_eve, _ = propagate_links(x, x_ul, w.links, SC, None)
    tx_pulse, valid, state = echo_indices(SC)
    dop = doppler_phase(SC)
    u = ch.unit_vector(SC.target_m)
    k0 = 2 * math.pi / SC.wavelength_m
    alpha = ch.bs_round_trip_gain(SC)
    h_te = ch.target_to_eve_gain(SC.eve_grid_m, SC)
    echo = w.links.echoes[0]
    for t in range(3):
        for l in range(L):
            a_t = np.exp(-1j * k0 * (design.p_tx[state[l]] @ u))
            a_r = np.exp(-1j * k0 * (design.p_rx[l] @ u))
            xe = x[t, tx_pulse[l]] * valid[l]
            g = alpha * np.outer(a_r, np.conj(a_t)) + echo.bs_error[t]
            want = (
                dop[l] * g @ xe
                + w.links.h_si[t, l] @ x[t, l]
                + (w.links.h_ul[t, l].T * np.sqrt(SC.ul_power)) @ x_ul[t, l]
            )
            np.testing.assert_allclose(y_bs[t, l], want, rtol=0, atol=1e-13)
            row = h_te[:, None] * np.conj(a_t)[None, :] + echo.eve_error[t]
            ul = (w.links.h_je * np.sqrt(SC.ul_power)) @ x_ul[t, l]
            np.testing.assert_allclose(z_eve[t, :, l], dop[l] * row @ xe + ul, rtol=0, atol=1e-13)


def test_rician_user_links_mean_and_scattered_power(design):
    k_db, T = 3.0, 6000
    k = 10 ** (k_db / 10)
    w = realise(
        design.p_tx, design.p_rx, load_config(overrides={'world.rician_k_db': k_db}), SC.eve_grid_m, _streams(), T
    )
    believed = design_links(design.p_tx, design.p_rx, SC, SC.eve_grid_m)
    for name, world_h, h in (
        ('dl', w.links.h_dl[:, 0], believed.h_dl[0]),
        ('ul', w.links.h_ul[:, 0], believed.h_ul[0]),
        ('jk', w.links.h_jk, believed.h_jk),
        ('je', w.links.h_je, believed.h_je),
    ):
        mean = world_h.mean(axis=0)
        np.testing.assert_allclose(mean / h, math.sqrt(k / (k + 1)), atol=0.05, err_msg=name)
        scattered = np.mean(np.abs(world_h - math.sqrt(k / (k + 1)) * h) ** 2, axis=0) / np.abs(h) ** 2
        np.testing.assert_allclose(scattered, 1 / (k + 1), rtol=0.1, err_msg=name)
    assert np.array_equal(w.links.h_si, believed.h_si)  # not a user link


@pytest.mark.parametrize('model', [1, 2])
def test_swerling_amplitude_is_cn01_shared_by_bs_and_eve(design, model):
    quiet = {'scenario.ul_power': [0.0, 0.0], 'scenario.rho_si': 0.0}  # the echo alone at the receivers
    ideal = load_config(overrides=quiet)
    cfg = load_config(overrides={**quiet, 'world.swerling': model})
    T = 4000
    x, x_ul, w = _signals(cfg, design, T)
    _, _, ref = _signals(ideal, design, T)
    y, _, z, _ = propagate_links(x, x_ul, w.links, cfg.scenario, None)
    y0, _, z0, _ = propagate_links(x, x_ul, ref.links, ideal.scenario, None)
    a_bs = y[..., 0] / y0[..., 0]  # (T, L): the amplitude each receive pulse carried
    a_eve = z[:, 3] / z0[:, 3]
    np.testing.assert_allclose(a_bs, a_eve, rtol=1e-9)  # the same physical reflection
    if model == 1:
        np.testing.assert_allclose(a_bs, np.broadcast_to(a_bs[:, :1], a_bs.shape), rtol=1e-9)  # held over the CPI
    else:
        assert np.std(np.abs(a_bs), axis=1).min() > 0  # redrawn every pulse
        assert abs(np.corrcoef(a_bs[:, 0].real, a_bs[:, 1].real)[0, 1]) < 0.06
    power = np.abs(a_bs[:, 0]) ** 2
    assert abs(power.mean() - 1) < 0.06 and abs(np.mean(power > 1) - math.exp(-1)) < 0.025  # exponential(1)
    assert abs(np.mean(a_bs[:, 0])) < 0.05


def test_eve_cfo_shifts_her_map_by_its_doppler_bins(design):
    """Noise-free: with f_cfo = 2 Doppler bins her map is the ideal map moved by two bins."""
    df = 1 / (L * SC.pri_s)
    cfg = load_config(overrides={'world.eve_cfo_hz': 2 * df})
    x, x_ul, w = _signals(cfg, design, 2)
    _, _, ideal = _signals(BASE, design, 2)
    z = w.eve.apply(propagate_links(x, x_ul, w.links, SC, None)[2])
    z0 = propagate_links(x, x_ul, ideal.links, SC, None)[2]
    maps, maps0 = dd_map(z, design.code, SC), dd_map(z0, design.code, SC)
    np.testing.assert_allclose(maps[..., 2:], maps0[..., :-2], rtol=1e-9)
    assert not np.allclose(maps[..., 2:], maps0[..., 2:])


def test_eve_phase_noise_is_a_random_walk_of_the_given_step():
    sigma, T = 0.25, 5000
    cfg = load_config(overrides={'world.eve_phase_noise_rad': sigma})
    b1 = initial_design(BASE, 0.5, 42)
    w = realise(b1.p_tx, b1.p_rx, cfg, SC.eve_grid_m, _streams(), T)
    f = w.eve.factor
    assert f.shape == (T, L) and np.allclose(np.abs(f), 1)
    steps = np.angle(f[:, 1:] / f[:, :-1])
    assert abs(steps.std() / sigma - 1) < 0.02 and abs(steps.mean()) < 0.01
    assert abs(np.corrcoef(steps[:, 0], steps[:, 1])[0, 1]) < 0.05
    assert abs(np.mean(f[:, 0])) < 0.05  # a uniform starting phase
    assert w.p_tx is b1.p_tx  # nothing else of the world moved


def test_clutter_against_a_direct_double_loop_over_paths(design):
    scatterers = [((10.0, -3.0, 0.0), 0.5 + 0.2j), ((3.0, 1.0, 0.5), -0.3)]
    clutter = [
        {'position_m': list(p), 'reflectivity': [a.real, a.imag] if isinstance(a, complex) else a}
        for p, a in scatterers
    ]
    cfg = load_config(overrides={'world.clutter': clutter})
    x, x_ul, w = _signals(cfg, design, 2)
    y, _, z, _ = propagate_links(x, x_ul, w.links, SC, None)
    y0, _, z0, _ = propagate_links(x, x_ul, design_links(design.p_tx, design.p_rx, SC, SC.eve_grid_m), SC, None)
    lam, beta0, l0 = SC.wavelength_m, SC.beta0, SC.true_bin[0]
    d_bt = math.dist(SC.target_m, (0, 0, 0))
    want_bs = np.zeros_like(y)
    want_eve = np.zeros_like(z)
    for pos, a in scatterers:
        d = math.dist(pos, (0, 0, 0))
        u = [c / d for c in pos]
        gain = a * beta0 * d**-2 * cmath.exp(-4j * math.pi * d / lam)
        lag = min(max(round(l0 * d / d_bt), 0), 6)
        for t in range(2):
            for l in range(L):
                state = l  # 'rx': the state of the receive pulse
                s = sum(
                    cmath.exp(2j * math.pi / lam * sum(u[c] * design.p_tx[state, n, c] for c in range(3)))
                    * x[t, (l - lag) % L, n]
                    for n in range(SC.n_tx)
                )
                for i in range(SC.n_rx):
                    a_r = cmath.exp(-2j * math.pi / lam * sum(u[c] * design.p_rx[l, i, c] for c in range(3)))
                    want_bs[t, l, i] += gain * a_r * s
                for e, eve in enumerate(SC.eve_grid_m):
                    d_ce = math.dist(pos, eve)
                    lag_e = min(max(round(l0 * (d + d_ce) / (d_bt + math.dist(SC.target_m, eve))), 0), 6)
                    s_e = sum(
                        cmath.exp(2j * math.pi / lam * sum(u[c] * design.p_tx[state, n, c] for c in range(3)))
                        * x[t, (l - lag_e) % L, n]
                        for n in range(SC.n_tx)
                    )
                    h = a * beta0 * d**-1 * d_ce**-1 * cmath.exp(-2j * math.pi * (d + d_ce) / lam)  # nu = 2
                    want_eve[t, e, l] += h * s_e
    np.testing.assert_allclose(y - y0, want_bs, rtol=0, atol=1e-13)
    np.testing.assert_allclose(z - z0, want_eve, rtol=0, atol=1e-13)
    assert np.max(np.abs(want_eve)) > 1e-4  # the scatterers are seen


def test_clutter_lag_rule():
    l0 = SC.true_bin[0]
    assert clutter_lag(np.asarray(10.0), np.asarray(10.0), SC) == l0
    assert clutter_lag(np.asarray(4.0), np.asarray(10.0), SC) == round(l0 * 0.4)
    assert clutter_lag(np.asarray(100.0), np.asarray(10.0), SC) == SC.delay_bins.max()  # clipped to the grid


def test_target_offset_and_world_rho_si_written_out(design):
    offset = np.array([0.6, -0.4, 0.2])
    cfg = load_config(overrides={'world.target_offset_m': offset.tolist(), 'world.rho_si': 0.01})
    x, x_ul, w = _signals(cfg, design, 2)
    y, _, z, _ = propagate_links(x, x_ul, w.links, SC, None)
    tgt = SC.target_m + offset
    d_bt = float(np.sqrt(np.sum(tgt**2)))
    u = tgt / d_bt
    k0 = 2 * math.pi / SC.wavelength_m
    alpha = SC.target_reflection * SC.beta0 * d_bt**-2 * np.exp(-2j * k0 * d_bt)
    d_te = np.sqrt(np.sum((SC.eve_grid_m - tgt) ** 2, axis=1))
    h_te = SC.target_reflection * SC.beta0 * d_bt**-1 * d_te**-1 * np.exp(-1j * k0 * (d_bt + d_te))  # nu = 2
    tx_pulse, _, state = echo_indices(SC)
    dop = doppler_phase(SC)
    ul = np.sqrt(SC.ul_power)
    for t in range(2):
        for l in range(L):
            a_t = np.exp(-1j * k0 * design.p_tx[state[l]] @ u)
            a_r = np.exp(-1j * k0 * design.p_rx[l] @ u)
            d_si = np.linalg.norm(design.p_rx[l][:, None] - design.p_tx[l][None], axis=-1)
            h_si = 0.01 * np.exp(-1j * k0 * d_si)
            echo = dop[l] * alpha * a_r * (np.conj(a_t) @ x[t, tx_pulse[l]])
            want = echo + h_si @ x[t, l] + (ch.ul_channels(design.p_rx[l], SC).T * ul) @ x_ul[t, l]
            np.testing.assert_allclose(y[t, l], want, rtol=0, atol=1e-13)
            eve = dop[l] * h_te * (np.conj(a_t) @ x[t, tx_pulse[l]]) + (w.links.h_je * ul) @ x_ul[t, l]
            np.testing.assert_allclose(z[t, :, l], eve, rtol=1e-10, atol=1e-13)


# ----------------------------------------------------------------------------- Eve's points
def test_eve_points_forms():
    grid = SC.eve_grid_m
    lo, hi = grid.min(axis=0), grid.max(axis=0)
    u = eve_points(load_config(overrides={'world.eve_positions': 'uniform:500'}), seed=3)
    assert u.shape == (500, 3) and np.all(u[:, :2] >= lo[:2]) and np.all(u[:, :2] <= hi[:2]) and np.all(u[:, 2] == 0)
    assert np.array_equal(u, eve_points(load_config(overrides={'world.eve_positions': 'uniform:500'}), seed=3))
    assert abs(u[:, 0].mean() - 14) < 0.2 and abs(u[:, 1].std() - 8 / math.sqrt(12)) < 0.2  # uniform over the box
    np.testing.assert_allclose(eve_points(load_config(overrides={'world.eve_positions': 'dense:4x4'})), grid)
    d = eve_points(load_config(overrides={'world.eve_positions': 'dense:5x3'}))
    assert d.shape == (15, 3) and np.allclose(d[0], [12, -4, 0]) and np.allclose(d[-1], [16, 4, 0])
    far = eve_points(load_config(overrides={'world.eve_positions': 'distance:3,10'}))
    np.testing.assert_allclose(far, [[17, 0, 0], [24, 0, 0]])  # the region's centre (14, 0, 0) + D along x


def test_monte_carlo_per_point_off_the_grid():
    b1 = initial_design(BASE, 0.5, 42)
    cfg = load_config(overrides={'world.eve_positions': 'distance:2,30'})
    mc = monte_carlo(b1, cfg, trials_per_point=40, seed=2)
    assert mc.n_points == 2 and mc.eve_counts.sum(axis=1).tolist() == [40, 40]
    rows = mc.per_point()
    assert [r['eve_m'] for r in rows] == [[16.0, 0.0, 0.0], [44.0, 0.0, 0.0]]
    for r in rows:
        assert math.isclose(sum(v for k, v in r.items() if k.startswith('p_eve_')), 1.0)
    assert mc.world_violations is None
    # the points are evaluated where they are: the same trials at a grid point and at 'distance'
    # points that coincide with it give the grid's statistics, not its numbers (each trial its own point)
    assert mc.probabilities()['trials'] == 80


def test_monte_carlo_counts_world_constraint_breaks():
    b1 = initial_design(BASE, 0.5, 42)
    mc = monte_carlo(b1, load_config(overrides={'world.position_jitter_m': 0.003}), trials_per_point=5, seed=2)
    v = mc.world_violations
    assert v['checked']['1a_tx'] == 80 * L * SC.n_tx and v['1a_tx'] + v['1a_rx'] > 0


def test_streams_are_per_impairment():
    assert len(set(IMPAIRMENT_STREAMS.values())) == len(IMPAIRMENT_STREAMS)
    # jitter draws do not depend on whether another impairment is on
    b1 = initial_design(BASE, 0.5, 42)
    a = realise(
        b1.p_tx, b1.p_rx, load_config(overrides={'world.position_jitter_m': 1e-3}), SC.eve_grid_m, _streams(), 3
    )
    b = realise(
        b1.p_tx,
        b1.p_rx,
        load_config(overrides={'world.position_jitter_m': 1e-3, 'world.csi_error': 0.1}),
        SC.eve_grid_m,
        _streams(),
        3,
    )
    assert np.array_equal(a.p_tx, b.p_tx)


def test_direct_reference_eve_uses_the_world_tx_positions(design):
    """The reference-channel Eve's direct path goes through the world's (jittered) Tx positions."""
    cfg = load_config(overrides={'world.position_jitter_m': 0.002})
    _, x = transmit_cpi(design, cfg, 3, 0)
    rx = channel_cpi(x, design, cfg, SC.eve_grid_m[2], 3, 0)
    from maisac_ros.model.signals import eve_reference

    want = eve_reference(x, rx['world_p_tx'], SC.eve_grid_m[2:3], SC)
    ideal = eve_reference(x, design.p_tx, SC.eve_grid_m[2:3], SC)
    noise = rx['r_eve'] - want
    assert np.mean(np.abs(noise) ** 2) < 5 * SC.noise_power  # what is left is the reference noise
    assert np.mean(np.abs(rx['r_eve'] - ideal) ** 2) > np.mean(np.abs(noise) ** 2)
    assert '1a_tx' in rx['world_violations']  # the design's area ratio is known here
    # the channel node knows the trajectories only (rho 0): (1b)-(1e) counted, (1a) not
    from dataclasses import replace

    counts = channel_cpi(x, replace(design, rho=0.0), cfg, SC.eve_grid_m[2], 3, 0)['world_violations']
    assert '1a_tx' not in counts and counts['checked']['1b'] == (L - 1) * SC.n_tx


def test_eve_points_on_a_scatterer_or_the_target_are_refused_at_load():
    """Checked with the config (before any design or Monte Carlo starts), not at the Monte Carlo."""
    pole = [{'position_m': [16.0, 0.0, 0.0], 'reflectivity': 1.0}]
    with pytest.raises(MaisacInputError, match=r'world.eve_positions: must be points distinct from clutter\[0\]'):
        load_config(overrides={'world.eve_positions': 'distance:2', 'world.clutter': pole})
    # the world's target on a point of the dense grid
    with pytest.raises(MaisacInputError, match='distinct from the \\(world\\) target'):
        load_config(overrides={'world.eve_positions': 'dense:5x5', 'world.target_offset_m': [4.0, -2.0, 0.0]})

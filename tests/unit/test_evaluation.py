"""Monte-Carlo evaluation (docs/model.md §6): seeding, probabilities, standard errors, and a known outcome."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.model.ddmap import DDKernel, dd_map, expected_map
from maisac_ros.model.design import initial_design
from maisac_ros.model.signals import eve_observation, synthesize_cpi
from maisac_ros.simulation.monte_carlo import monte_carlo

OUTCOMES = ('true', 'dummy', 'other', 'none')


@pytest.fixture(scope='module')
def cfg():
    return load_config()


@pytest.fixture(scope='module')
def design(cfg):
    return initial_design(cfg, 0.5, 42)


def test_reproducible_for_a_seed_and_changes_with_it(cfg, design):
    a = monte_carlo(design, cfg, trials_per_point=20, seed=5)
    b = monte_carlo(design, cfg, trials_per_point=20, seed=5)
    c = monte_carlo(design, cfg, trials_per_point=20, seed=6)
    np.testing.assert_array_equal(a.eve_counts, b.eve_counts)
    assert (a.bs_detected, a.bs_strongest_true) == (b.bs_detected, b.bs_strongest_true)
    assert a.probabilities() == b.probabilities()
    assert not np.array_equal(a.eve_counts, c.eve_counts)
    # the default seed is the config's evaluation.seed
    d = monte_carlo(design, cfg, trials_per_point=20)
    e = monte_carlo(design, cfg, trials_per_point=20, seed=cfg.evaluation.seed)
    np.testing.assert_array_equal(d.eve_counts, e.eve_counts)


def test_probabilities_and_standard_errors(cfg, design):
    r = monte_carlo(design, cfg, trials_per_point=30, seed=1)
    n = 30 * 16
    assert r.n_trials == n and r.eve_counts.shape == (16, 4)
    assert np.all(r.eve_counts.sum(axis=1) == 30)  # every grid point gets its trials
    p = r.probabilities()
    assert p['trials'] == n
    assert math.isclose(sum(p[f'p_eve_{o}'] for o in OUTCOMES), 1.0, rel_tol=0, abs_tol=1e-12)
    for o, count in zip(OUTCOMES, r.eve_counts.sum(axis=0), strict=True):
        assert p[f'p_eve_{o}'] == count / n
        assert math.isclose(p[f'p_eve_{o}_se'], math.sqrt(count / n * (1 - count / n) / n), rel_tol=1e-12)
    for key, count in (('p_bs_detect', r.bs_detected), ('p_bs_strongest_true', r.bs_strongest_true)):
        assert p[key] == count / n
        assert math.isclose(p[key + '_se'], math.sqrt(count / n * (1 - count / n) / n), rel_tol=1e-12, abs_tol=0)
    # with the default 50 trials per point: 800 trials per design
    assert monte_carlo(design, cfg).n_trials == 800
    for row in r.per_point():
        assert math.isclose(sum(row[f'p_eve_{o}'] for o in OUTCOMES), 1.0)


def _loop_monte_carlo(design, cfg, trials, seed):
    """Straightforward re-implementation for one batch: trial t at grid point t // trials."""
    sc, beta = cfg.scenario, cfg.sensing.beta_th
    n_e = sc.n_eve
    rng = np.random.default_rng(seed)
    sig = synthesize_cpi(design.w, design.p_tx, design.p_rx, design.code, sc, sc.eve_grid_m, rng, n_real=trials * n_e)
    t_idx, d_idx = sc.true_index, sc.dummy_index

    def guard(c, centre):
        return abs(c[0] - centre[0]) <= 1 and abs(c[1] - centre[1]) <= 1

    cells = [(a, b) for a in range(7) for b in range(7)]
    eve_off = [c for c in cells if not guard(c, t_idx) and not guard(c, d_idx)]

    def eta(m, off):
        v = np.array([m[c] for c in off])
        return v.mean() + beta * math.sqrt(np.mean((v - v.mean()) ** 2))

    def strongest(m, thr, ignore=None):
        above = [c for c in cells if m[c] > thr and not (ignore and guard(c, ignore))]
        if not above:
            return 'none'
        best = max(above, key=lambda c: m[c])
        return 'true' if best == t_idx else 'dummy' if best == d_idx else 'other'

    counts = np.zeros((n_e, 4), int)
    bs_det = bs_true = 0
    for t in range(trials * n_e):
        r = t // trials
        m = dd_map(sig.z_eve[t, r], design.code, sc)
        counts[r, OUTCOMES.index(strongest(m, eta(m, eve_off)))] += 1
        b = dd_map(sig.y_bs_comb[t], design.code, sc)
        thr = eta(b, eve_off)  # the BS leaves both guards out of its background
        bs_det += b[t_idx] > thr
        bs_true += strongest(b, thr, ignore=d_idx) == 'true'  # ... and ignores the dummy it planted
    return counts, bs_det, bs_true


def test_matches_a_straightforward_trial_loop(cfg, design):
    trials, seed = 10, 77
    r = monte_carlo(design, cfg, trials_per_point=trials, seed=seed, batch=trials * 16)
    counts, bs_det, bs_true = _loop_monte_carlo(design, cfg, trials, seed)
    np.testing.assert_array_equal(r.eve_counts, counts)
    assert (r.bs_detected, r.bs_strongest_true) == (bs_det, bs_true)


def test_true_bin_dominated_design_gives_p_true_near_1():
    """Static initial layout, quiet receivers and a weak DL beam: Eve's map is the probing-code echo."""
    cfg = load_config(overrides={'scenario.noise_power': 1e-12})
    sc = cfg.scenario
    d = initial_design(cfg, 0.5, 42)
    d = replace(d, w=0.3 * d.w)
    eve = expected_map(eve_observation(d.w, d.p_tx, sc.eve_grid_m, sc), DDKernel.build(d.code, sc), noise=True)
    flat = eve.reshape(16, -1)
    t_cell = sc.true_index[0] * 7 + sc.true_index[1]
    others = np.delete(flat, t_cell, axis=1)
    assert np.all(flat[:, t_cell] > 3 * others.max(axis=1))  # dominated in expectation
    p = monte_carlo(d, cfg, trials_per_point=50, seed=3).probabilities()
    assert p['p_eve_true'] >= 0.99
    assert p['p_eve_dummy'] == 0.0
    assert p['p_bs_detect'] >= 0.99 and p['p_bs_strongest_true'] >= 0.99

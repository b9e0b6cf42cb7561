"""Surrogates of §III-§IV and the DL SINR of eq. (5) against straightforward per-point loops."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.model.surrogates import dl_sinr, map_regions, surrogates, threshold

FIELDS_SCALAR = (
    's_bs_true',
    'i_bs_true',
    'sinr_bs_true',
    'eta_bs',
    's_bs_off',
    'xi_bs',
    'pi_bs',
    'theta_bs',
    'psi_eve',
    'delta_dom',
    'delta_thr',
    'delta_pk',
    'true_crossing',
    'v_bs',
    'v_dl',
)
FIELDS_EVE = ('s_eve_true', 's_eve_dummy', 'sinr_eve_true', 'sinr_eve_dummy', 'eta_eve', 's_eve_off')


def _cells(center, guard, ring, n_d=7, n_f=7):
    """Guard / ring / remainder cell lists around a centre, by the docs/model.md §5 rule (no wrap)."""
    g, r, q = [], [], []
    for a in range(n_d):
        for b in range(n_f):
            da, db = abs(a - center[0]), abs(b - center[1])
            if da <= guard[0] and db <= guard[1]:
                g.append((a, b))
            elif da <= guard[0] + ring[0] and db <= guard[1] + ring[1]:
                r.append((a, b))
            else:
                q.append((a, b))
    return g, r, q


def _mean(values):
    return sum(values) / len(values)


def _pop_std(values):
    m = _mean(values)
    return math.sqrt(sum((v - m) ** 2 for v in values) / len(values))


def reference_surrogates(bs, eve, sinr_dl, cfg):
    """Loop implementation of every surrogate from the paper's definitions (one design)."""
    sc, sen = cfg.scenario, cfg.sensing
    eps, omega, sigma2, beta = sen.epsilon, sen.omega, sc.noise_power, sen.beta_th
    t = (list(sc.delay_bins).index(sc.true_bin[0]), list(sc.doppler_bins_hz).index(sc.true_bin[1]))
    d = (list(sc.delay_bins).index(sc.dummy_bin[0]), list(sc.doppler_bins_hz).index(sc.dummy_bin[1]))
    gt, lt, qt = _cells(t, sen.guard, sen.ring)
    gd, ld, qd = _cells(d, sen.guard, sen.ring)
    every = [(a, b) for a in range(7) for b in range(7)]
    bs_off = [c for c in every if c not in gt]
    eve_off = [c for c in every if c not in gt and c not in gd]

    out = {}
    s_bs = bs[t]
    i_bs = omega * _mean([bs[c] for c in lt]) + (1 - omega) * _mean([bs[c] for c in qt])
    out['s_bs_true'], out['i_bs_true'] = s_bs, i_bs
    out['sinr_bs_true'] = s_bs / (i_bs + sigma2)
    vals = [bs[c] for c in bs_off]
    out['eta_bs'] = eta_bs = _mean(vals) + beta * _pop_std(vals)
    out['s_bs_off'] = s_off = max(vals)
    out['xi_bs'] = (s_bs - s_off) / (s_bs + s_off + eps)
    out['pi_bs'] = s_off / (s_bs + eps)
    out['theta_bs'] = (s_bs - eta_bs) / (eta_bs + eps)

    per = {k: [] for k in FIELDS_EVE}
    for r in range(eve.shape[0]):
        m = eve[r]
        st, sd = m[t], m[d]
        it = omega * _mean([m[c] for c in lt]) + (1 - omega) * _mean([m[c] for c in qt])
        idum = omega * _mean([m[c] for c in ld]) + (1 - omega) * _mean([m[c] for c in qd])
        vals = [m[c] for c in eve_off]
        per['s_eve_true'].append(st)
        per['s_eve_dummy'].append(sd)
        per['sinr_eve_true'].append(st / (it + sigma2))
        per['sinr_eve_dummy'].append(sd / (idum + sigma2))
        per['eta_eve'].append(_mean(vals) + beta * _pop_std(vals))
        per['s_eve_off'].append(max(vals))
    out.update({k: np.array(v) for k, v in per.items()})
    n_e = eve.shape[0]
    out['psi_eve'] = min(per['sinr_eve_dummy'][r] - per['sinr_eve_true'][r] for r in range(n_e))
    out['delta_dom'] = (
        sum(
            (per['s_eve_dummy'][r] - per['s_eve_true'][r]) / (per['s_eve_dummy'][r] + per['s_eve_true'][r] + eps)
            for r in range(n_e)
        )
        / n_e
    )
    out['delta_thr'] = (
        sum((per['s_eve_dummy'][r] - per['eta_eve'][r]) / (per['eta_eve'][r] + eps) for r in range(n_e)) / n_e
    )
    out['delta_pk'] = (
        sum(
            (per['s_eve_dummy'][r] - per['s_eve_off'][r]) / (per['s_eve_dummy'][r] + per['s_eve_off'][r] + eps)
            for r in range(n_e)
        )
        / n_e
    )
    out['true_crossing'] = (
        sum(max((per['s_eve_true'][r] - per['eta_eve'][r]) / (per['eta_eve'][r] + eps), 0.0) for r in range(n_e)) / n_e
    )
    out['v_bs'] = max(sen.sinr_bs_min - out['sinr_bs_true'], 0.0)
    out['v_dl'] = sum(
        max(sen.sinr_dl_min[k] - sinr_dl[l, k], 0.0) for l in range(sinr_dl.shape[0]) for k in range(sinr_dl.shape[1])
    )
    return out


def _random_inputs(rng, batch=()):
    bs = rng.exponential(1e-2, batch + (7, 7))
    eve = rng.exponential(1e-3, batch + (16, 7, 7))
    # make the true / dummy bins stand out on some maps so thresholds are crossed both ways
    bs[..., 5, 3] *= rng.uniform(0.5, 30, batch)
    eve[..., 1, 5] *= rng.uniform(0.5, 20, batch + (16,))
    eve[..., 5, 3] *= rng.uniform(0.5, 20, batch + (16,))
    sinr_dl = rng.uniform(0.0, 0.3, batch + (16, 2))  # some below gamma = 0.1
    return bs, eve, sinr_dl


CONFIGS = [
    {},
    {'sensing.omega': 0.2, 'sensing.beta_th': 1.0, 'scenario.noise_power': 1e-2},
    {'sensing.omega': 1.0, 'sensing.sinr_bs_min': 50.0},
]


@pytest.mark.parametrize('overrides', CONFIGS, ids=['paper', 'omega0.2-beta1-sigma1e-2', 'omega1'])
@pytest.mark.parametrize('seed', [0, 1, 2])
def test_surrogates_against_a_loop(overrides, seed):
    cfg = load_config(overrides=overrides)
    bs, eve, sinr_dl = _random_inputs(np.random.default_rng(seed))
    got = surrogates(bs, eve, sinr_dl, cfg)
    ref = reference_surrogates(bs, eve, sinr_dl, cfg)
    for name in FIELDS_SCALAR + FIELDS_EVE:
        np.testing.assert_allclose(getattr(got, name), ref[name], rtol=1e-10, atol=1e-15, err_msg=name)
    np.testing.assert_array_equal(got.sinr_dl, sinr_dl)


def test_omega_weights_ring_against_remainder():
    """I = omega I_loc + (1 - omega) I_glob on maps that are 1 on one region (and on the bin itself)."""
    for omega in (0.0, 0.3, 0.7, 1.0):
        cfg = load_config(overrides={'sensing.omega': omega})
        sigma2 = cfg.scenario.noise_power
        reg = map_regions(cfg.scenario, cfg.sensing)
        bs = reg.true_ring.astype(float)
        bs[5, 3] = 1.0
        eve = np.stack([reg.dum_ring.astype(float), reg.dum_rem.astype(float)])
        eve[:, 1, 5] = 1.0
        s = surrogates(bs, eve, np.ones((16, 2)), cfg)
        np.testing.assert_allclose(s.i_bs_true, omega)
        np.testing.assert_allclose(s.sinr_bs_true, 1.0 / (omega + sigma2))
        np.testing.assert_allclose(s.sinr_eve_dummy, [1.0 / (omega + sigma2), 1.0 / (1 - omega + sigma2)])


def test_sinr_has_sigma2_in_the_denominator():
    cfg = load_config(overrides={'scenario.noise_power': 0.25})
    bs = np.zeros((7, 7))
    bs[5, 3] = 1.0
    s = surrogates(bs, np.zeros((16, 7, 7)), np.ones((16, 2)), cfg)
    np.testing.assert_allclose(s.sinr_bs_true, 4.0)  # 1 / (0 + 0.25)


def test_threshold_uses_the_population_std():
    rng = np.random.default_rng(3)
    maps = rng.exponential(1.0, (4, 7, 7))
    mask = rng.random((7, 7)) < 0.6
    for b in range(4):
        vals = list(maps[b][mask])
        np.testing.assert_allclose(threshold(maps, mask, 2.0)[b], _mean(vals) + 2.0 * _pop_std(vals), rtol=1e-12)
        assert not np.isclose(threshold(maps, mask, 2.0)[b], np.mean(vals) + 2.0 * np.std(vals, ddof=1))


@pytest.mark.parametrize('batch', [(3,), (2, 3)])
def test_batch_equals_per_item(batch):
    cfg = load_config()
    bs, eve, sinr_dl = _random_inputs(np.random.default_rng(9), batch)
    got = surrogates(bs, eve, sinr_dl, cfg)
    assert got.psi_eve.shape == batch and got.sinr_eve_true.shape == batch + (16,)
    for idx in np.ndindex(*batch):
        one = surrogates(bs[idx], eve[idx], sinr_dl[idx], cfg)
        taken = got.take(idx)
        for name in FIELDS_SCALAR + FIELDS_EVE + ('sinr_dl',):
            np.testing.assert_allclose(getattr(taken, name), getattr(one, name), rtol=1e-12, atol=0, err_msg=name)


# ----------------------------------------------------------------------------- DL SINR
def reference_dl_sinr(w, p_tx, sc):
    """Eq. (5) per pulse and user with the paper's interference terms."""
    L, N = p_tx.shape[:2]
    lam = sc.wavelength_m
    s_sen = math.sqrt(sc.p_sen / N)
    out = np.zeros((L, sc.k_dl))
    for l in range(L):
        for k in range(sc.k_dl):
            h = [
                sc.alpha_dl[k] * cmath.exp(2j * math.pi / lam * math.dist(p_tx[l, n], sc.dl_users_m[k]))
                for n in range(N)
            ]

            def hw(vec):
                return sum(h[n].conjugate() * vec[n] for n in range(N))

            wanted = abs(hw(w[:, k])) ** 2
            multi_user = sum(abs(hw(w[:, m])) ** 2 for m in range(sc.k_dl) if m != k)
            ul = 0.0
            for j in range(sc.k_ul):
                d = math.dist(sc.ul_users_m[j], sc.dl_users_m[k])
                h_jk = math.sqrt(sc.beta0) * d ** (-sc.path_loss_exponent / 2) * cmath.exp(-2j * math.pi * d / lam)
                ul += sc.ul_power[j] * abs(h_jk) ** 2
            sensing = abs(hw([s_sen] * N)) ** 2  # |h^H s_sen c[l]|^2, |c[l]| = 1
            out[l, k] = wanted / (multi_user + ul + sensing + sc.noise_power)
    return out


@pytest.mark.parametrize('overrides', [{}, {'scenario.ul_power': [1e-2, 3e-2], 'scenario.noise_power': 1e-4}])
def test_dl_sinr_against_a_loop(overrides):
    sc = load_config(overrides=overrides).scenario
    rng = np.random.default_rng(4)
    batch = (2,)
    w = rng.standard_normal(batch + (6, 2)) + 1j * rng.standard_normal(batch + (6, 2))
    p_tx = rng.uniform(-0.1, 0.1, batch + (16, 6, 3))
    p_tx[..., 2] = 0.0
    got = dl_sinr(w, p_tx, sc)
    assert got.shape == batch + (16, 2)
    for b in range(batch[0]):
        ref = reference_dl_sinr(w[b], p_tx[b], sc)
        np.testing.assert_allclose(got[b], ref, rtol=1e-10)
        np.testing.assert_allclose(dl_sinr(w[b], p_tx[b], sc), ref, rtol=1e-10)

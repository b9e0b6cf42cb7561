"""Surrogates of §III-§IV and the DL SINR of eq. (5) against straightforward per-point loops."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.model.surrogates import dl_sinr, map_regions, surrogates, threshold
from tests.helpers.paper_loops import FIELDS_EVE, FIELDS_SCALAR, mean_of, population_std, reference_surrogates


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
        np.testing.assert_allclose(
            threshold(maps, mask, 2.0)[b], mean_of(vals) + 2.0 * population_std(vals), rtol=1e-12
        )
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

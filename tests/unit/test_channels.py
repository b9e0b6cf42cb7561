"""Steering vectors, DL/UL/SI channels and docs/model.md §3 gains against per-element loops of the formulas."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.model import channels as ch


@pytest.fixture(scope='module')
def sc():
    # an elevated target so both angles of u(theta, phi) matter
    return load_config(overrides={'scenario.target_m': [8.0, 2.0, 1.5]}).scenario


@pytest.fixture(scope='module')
def pos():
    rng = np.random.default_rng(5)
    return rng.uniform(-0.15, 0.15, size=(3, 4, 6, 3))  # (batch, pulses, N, 3), z != 0 on purpose


def test_unit_vector_from_azimuth_and_elevation(sc):
    x, y, z = sc.target_m
    theta = math.atan2(y, x)  # azimuth
    phi = math.atan2(z, math.hypot(x, y))  # elevation
    u = [math.cos(phi) * math.cos(theta), math.cos(phi) * math.sin(theta), math.sin(phi)]
    np.testing.assert_allclose(ch.unit_vector(sc.target_m), u, rtol=0, atol=1e-15)


def test_steering_per_element(sc, pos):
    u = ch.unit_vector(sc.target_m)
    lam = sc.wavelength_m
    a = ch.steering(pos, u, lam)
    assert a.shape == pos.shape[:-1]
    for b, l, n in np.ndindex(*pos.shape[:-1]):
        p = pos[b, l, n]
        expected = cmath.exp(-1j * 2 * math.pi / lam * (u[0] * p[0] + u[1] * p[1] + u[2] * p[2]))
        assert abs(a[b, l, n] - expected) < 1e-12


def test_dl_and_ul_channels_per_element(sc, pos):
    lam = sc.wavelength_m
    h_dl = ch.dl_channels(pos, sc)
    h_ul = ch.ul_channels(pos, sc)
    assert h_dl.shape == pos.shape[:-2] + (sc.k_dl, pos.shape[-2])
    assert h_ul.shape == pos.shape[:-2] + (sc.k_ul, pos.shape[-2])
    for b, l, n in np.ndindex(*pos.shape[:-1]):
        p = pos[b, l, n]
        for k in range(sc.k_dl):
            d = math.dist(p, sc.dl_users_m[k])
            assert abs(h_dl[b, l, k, n] - sc.alpha_dl[k] * cmath.exp(1j * 2 * math.pi / lam * d)) < 1e-12
        for j in range(sc.k_ul):
            d = math.dist(p, sc.ul_users_m[j])
            assert abs(h_ul[b, l, j, n] - sc.alpha_ul[j] * cmath.exp(1j * 2 * math.pi / lam * d)) < 1e-12


def test_si_channel_per_element(sc, pos):
    rng = np.random.default_rng(6)
    p_rx = rng.uniform(-0.15, 0.15, size=pos.shape[:-2] + (5, 3))  # N_rx = 5 != N_tx to catch transposes
    h = ch.si_channel(pos, p_rx, sc)
    assert h.shape == pos.shape[:-2] + (5, pos.shape[-2])
    for b, l in np.ndindex(*pos.shape[:-2]):
        for i in range(5):
            for n in range(pos.shape[-2]):
                d = math.dist(pos[b, l, n], p_rx[b, l, i])
                expected = sc.rho_si * cmath.exp(-1j * 2 * math.pi / sc.wavelength_m * d)
                assert abs(h[b, l, i, n] - expected) < 1e-14


def test_point_gain(sc):
    rng = np.random.default_rng(7)
    a, b = rng.uniform(-20, 20, (5, 3)), rng.uniform(-20, 20, (5, 3))
    g = ch.point_gain(a, b, sc)
    assert g.shape == (5,)
    for i in range(5):
        d = math.dist(a[i], b[i])
        expected = (
            math.sqrt(sc.beta0) * d ** (-sc.path_loss_exponent / 2) * cmath.exp(-2j * math.pi * d / sc.wavelength_m)
        )
        assert abs(g[i] - expected) < 1e-10 * abs(expected)  # phase ~ 2pi d/lambda ~ 1e4 rad
    # |g|^2 = beta0 / d^nu: with nu = 2, beta0 = 2 at d = 1 m
    assert abs(abs(ch.point_gain(np.zeros(3), np.array([1.0, 0, 0]), sc)) ** 2 - 2.0) < 1e-12


def test_bs_round_trip_gain(sc):
    d = math.dist(sc.target_m, (0, 0, 0))
    expected = (
        sc.target_reflection * sc.beta0 * d ** (-sc.path_loss_exponent) * cmath.exp(-4j * math.pi * d / sc.wavelength_m)
    )
    assert abs(ch.bs_round_trip_gain(sc) - expected) < 1e-14


def test_target_to_eve_gain(sc):
    eve = sc.eve_grid_m
    h = ch.target_to_eve_gain(eve, sc)
    assert h.shape == (16,)
    d_bt = math.dist(sc.target_m, (0, 0, 0))
    nu = sc.path_loss_exponent
    for r in range(16):
        d_te = math.dist(eve[r], sc.target_m)
        expected = (
            sc.target_reflection
            * sc.beta0
            * d_bt ** (-nu / 2)
            * d_te ** (-nu / 2)
            * cmath.exp(-2j * math.pi * (d_bt + d_te) / sc.wavelength_m)
        )
        assert abs(h[r] - expected) < 1e-10 * abs(expected)


def test_papers_path_loss_coefficients_match_beta0():
    """docs/model.md §3: alpha_k^dl, alpha_j^ul ~ sqrt(beta0 / d^nu) at the paper's user distances."""
    sc = load_config().scenario
    for users, alpha in ((sc.dl_users_m, sc.alpha_dl), (sc.ul_users_m, sc.alpha_ul)):
        implied = alpha**2 * np.linalg.norm(users, axis=1) ** sc.path_loss_exponent
        np.testing.assert_allclose(implied, sc.beta0, rtol=0.15)
    implied = np.concatenate(
        [sc.alpha_dl**2 * np.sum(sc.dl_users_m**2, 1), sc.alpha_ul**2 * np.sum(sc.ul_users_m**2, 1)]
    )
    np.testing.assert_allclose(implied, [2.106, 1.894, 2.25, 1.763], atol=2e-3)
    assert abs(implied.mean() - 2.0) < 0.01

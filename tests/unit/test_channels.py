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


# ----------------------------------------------------------------------------- the kernels' derivatives
def test_steering_phase_and_path_length_derivatives_by_finite_differences(sc, pos):
    """What the gradient method takes from the kernels: d(k0 u.p)/dp = k0 u, d|a - b|/da = delta / length."""
    u, k0 = ch.target_direction(sc), ch.wavenumber(sc.wavelength_m)
    h = 1e-7
    p = pos[0, 0]  # (N, 3)
    q = np.array([[4.0, 7.0, 0.0], [5.0, -7.0, 0.5]])
    paths = ch.array_paths(p, q)  # (P, N)
    grad = paths.length_gradient()  # (P, N, 3)
    for c in range(3):
        step = np.zeros(3)
        step[c] = h
        d_phase = (ch.steering_phase(p + step, u, k0) - ch.steering_phase(p - step, u, k0)) / (2 * h)
        np.testing.assert_allclose(d_phase, k0 * u[c], rtol=1e-6)
        d_len = (ch.array_paths(p + step, q).length - ch.array_paths(p - step, q).length) / (2 * h)
        np.testing.assert_allclose(d_len, grad[..., c], rtol=1e-5, atol=1e-9)
    # the phases the channels are made of
    np.testing.assert_allclose(ch.steering_h(p, u, k0), np.conj(ch.steering(p, u, sc.wavelength_m)), atol=1e-15)
    np.testing.assert_allclose(
        ch.spherical_wave(paths.length, k0), np.exp(-2j * math.pi * paths.length / sc.wavelength_m)
    )


def test_direct_steering_toward_several_directions(sc, pos):
    """Eve's direct path: a^H(P_t[l]; u_p) for many directions, one trajectory or one per trial."""
    rng = np.random.default_rng(9)
    k0 = ch.wavenumber(sc.wavelength_m)
    dirs = rng.normal(size=(5, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    traj = pos[0]  # (L, N, 3)
    a = ch.direct_steering_h(traj, dirs, k0)  # (5, L, N)
    for p in range(5):
        np.testing.assert_allclose(a[p], ch.steering_h(traj, dirs[p], k0), atol=1e-12)
    per_trial = ch.direct_steering_h(pos, dirs[:3], k0)  # pos (3, L, N, 3): trajectory t toward direction t
    for t in range(3):
        np.testing.assert_allclose(per_trial[t], ch.steering_h(pos[t], dirs[t], k0), atol=1e-12)


def test_point_reflector_gains_are_the_targets_formulas(sc):
    """round_trip_gain / bistatic_gain of any point reflector: the target's alpha and h_tar,E with xi -> a."""
    assert ch.round_trip_gain(sc.target_m, sc.target_reflection, sc) == ch.bs_round_trip_gain(sc)
    c, a = np.array([3.0, -1.0, 0.4]), 0.3 - 0.2j
    d = math.dist(c, (0, 0, 0))
    assert (
        abs(ch.round_trip_gain(c, a, sc) - a * sc.beta0 * d**-2 * cmath.exp(-4j * math.pi * d / sc.wavelength_m))
        < 1e-14
    )
    eve = sc.eve_grid_m[:3]
    for e, g in zip(eve, ch.bistatic_gain(c, a, eve, sc), strict=True):
        d_ce = math.dist(c, e)
        want = a * sc.beta0 / (d * d_ce) * cmath.exp(-2j * math.pi * (d + d_ce) / sc.wavelength_m)
        assert abs(g - want) < 1e-10 * abs(want)

"""The DL users' measured SINR (simulation.dl_sinr, docs/model.md §10) estimates the design's
mean per-pulse SINR of eq. (5): over 500 CPIs within 3 standard errors of the closed form, for a
static design (benchmark 1) and a moving one (the proposed scheme), with every pulse received
and with pulses lost; the per-CPI standard error is the scatter's; the one-CPI estimator equals a
straightforward loop; the summary over CPIs is the mean and the batch-means standard error."""

from __future__ import annotations

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.model import channels as ch
from maisac_ros.model.design import initial_design
from maisac_ros.model.signals import propagate, qpsk, sensing_vector, transmit
from maisac_ros.model.surrogates import dl_sinr
from maisac_ros.optim.optimizer import optimize
from maisac_ros.simulation.cpi import simulate_cpi
from maisac_ros.simulation.dl_sinr import dl_stream_gains, link_summary, measured_dl_sinr, per_pulse_sinr

N_CPIS = 500


@pytest.fixture(scope='module')
def designs():
    """Benchmark 1 (static antennas) and a proposed design (the gradient method: 0.3 s) whose
    antennas move pulse by pulse, both at rho = 0.5."""
    config = load_config(overrides={'optimizer.method': 'gradient'})
    b1 = initial_design(config, 0.5, 42)
    proposed = optimize(config, 'proposed', 0.5)
    assert np.ptp(b1.p_tx, axis=0).max() == 0 and np.ptp(proposed.p_tx, axis=0).max() > 1e-3
    return config, {'b1': b1, 'proposed': proposed}


def floor_closed_form(sc) -> np.ndarray:
    """F_k = sum_j p_j |h_jk|^2 + sigma^2 (K,)."""
    h_jk = ch.point_gain(sc.ul_users_m[None, :, :], sc.dl_users_m[:, None, :], sc)
    return np.sum(sc.ul_power * np.abs(h_jk) ** 2, axis=-1) + sc.noise_power


def cpis(design, config, n: int, seed: int):
    """n independent CPIs of the design in one vectorised draw: (y_ue, s_dl), each (n, L, K)."""
    sc = config.scenario
    rng = np.random.default_rng(seed)
    s_dl = qpsk(rng, (n, sc.n_pulses, sc.k_dl))
    x_ul = qpsk(rng, (n, sc.n_pulses, sc.k_ul))
    x = transmit(design.w, design.code, s_dl, sc)
    y_ue = propagate(x, x_ul, design.p_tx, design.p_rx, sc, sc.eve_grid_m[:1], rng)[3]
    return y_ue, s_dl


@pytest.mark.parametrize('scheme', ['b1', 'proposed'])
def test_the_floor_gives_the_closed_form_per_pulse_sinr(designs, scheme):
    config, ds = designs
    d, sc = ds[scheme], config.scenario
    closed = dl_sinr(d.w, d.p_tx, sc)  # (L, K), eq. (5)
    gains = dl_stream_gains(d.w, d.p_tx, sc)
    np.testing.assert_allclose(per_pulse_sinr(gains, floor_closed_form(sc)), closed, rtol=1e-12)
    if scheme == 'proposed':  # the per-pulse SINR moves with the antennas: its mean is not its min
        assert np.all(closed.mean(axis=0) > 1.5 * closed.min(axis=0))


@pytest.mark.parametrize('scheme', ['b1', 'proposed'])
@pytest.mark.parametrize('lost', [False, True], ids=['all_pulses', 'half_lost'])
def test_measured_sinr_over_500_cpis_agrees_with_the_design_within_3_se(designs, scheme, lost):
    config, ds = designs
    d, sc = ds[scheme], config.scenario
    y_ue, s_dl = cpis(d, config, N_CPIS, seed=7)
    present = np.arange(sc.n_pulses) % 2 == 0 if lost else None
    est = measured_dl_sinr(y_ue, s_dl, d.code, dl_stream_gains(d.w, d.p_tx, sc), present)
    assert est.sinr.shape == (N_CPIS, sc.k_dl) and est.pulses == (sc.n_pulses // 2 if lost else sc.n_pulses)
    design_mean = dl_sinr(d.w, d.p_tx, sc).mean(axis=0)
    se = est.sinr.std(axis=0, ddof=1) / np.sqrt(N_CPIS)
    assert np.all(np.abs(est.sinr.mean(axis=0) - design_mean) < 3 * se), (est.sinr.mean(axis=0), design_mean, se)
    # the measured floor is unbiased for sum_j p_j |h_jk|^2 + sigma^2
    floor_se = est.floor_w.std(axis=0, ddof=1) / np.sqrt(N_CPIS)
    assert np.all(np.abs(est.floor_w.mean(axis=0) - floor_closed_form(sc)) < 3 * floor_se)
    # the per-CPI (delta-method) standard error is the scatter of the per-CPI estimates
    np.testing.assert_allclose(est.sinr_se.mean(axis=0), est.sinr.std(axis=0), rtol=0.2)
    # the smallest per-pulse estimate estimates the design's minimum (the DL constraint's figure)
    design_min = dl_sinr(d.w, d.p_tx, sc).min(axis=0)
    min_se = est.sinr_min_pulse.std(axis=0, ddof=1) / np.sqrt(N_CPIS)
    assert np.all(np.abs(est.sinr_min_pulse.mean(axis=0) - design_min) < 3 * min_se + 1e-3 * design_min)


def test_one_cpi_equals_a_loop_over_pulses_and_users(designs):
    config, ds = designs
    d, sc = ds['proposed'], config.scenario
    y_ue, s_dl = cpis(d, config, 1, seed=3)
    y, s = y_ue[0], s_dl[0]
    present = np.ones(sc.n_pulses, bool)
    present[[2, 9]] = False
    est = measured_dl_sinr(y, s, d.code, dl_stream_gains(d.w, d.p_tx, sc), present)
    s_sen = sensing_vector(sc)
    h = np.conj(ch.dl_channels(d.p_tx, sc))  # (L, K, N_tx): h_dl,k^H(P_t[l])
    for k in range(sc.k_dl):
        residual = [
            y[l, k] - sum(h[l, k] @ d.w[:, m] * s[l, m] for m in range(sc.k_dl)) - h[l, k] @ s_sen * d.code[l]
            for l in range(sc.n_pulses)
            if present[l]
        ]
        power = np.abs(np.array(residual)) ** 2
        f, v = power.mean(), power.var(ddof=1) / power.size
        per_pulse = []
        for l in range(sc.n_pulses):
            wanted = abs(h[l, k] @ d.w[:, k]) ** 2
            other = sum(abs(h[l, k] @ d.w[:, m]) ** 2 for m in range(sc.k_dl) if m != k) + abs(h[l, k] @ s_sen) ** 2
            per_pulse.append(wanted / (other + f) - wanted * v / (other + f) ** 3)
        assert est.floor_w[k] == pytest.approx(f, rel=1e-12)
        assert est.sinr[k] == pytest.approx(np.mean(per_pulse), rel=1e-12)
        assert est.sinr_min_pulse[k] == pytest.approx(min(per_pulse), rel=1e-12)
    with pytest.raises(ValueError, match='at least 2'):
        measured_dl_sinr(y, s, d.code, dl_stream_gains(d.w, d.p_tx, sc), np.arange(sc.n_pulses) == 4)


def test_simulate_cpi_reports_the_estimator_on_its_own_samples(designs):
    config, ds = designs
    d = ds['proposed']
    r = simulate_cpi(d, config, config.scenario.eve_grid_m[:1], seed=11, cpi=4)
    from maisac_ros.simulation.cpi import channel_cpi, transmit_cpi

    s_dl, x = transmit_cpi(d, config, 11, 4)
    rx = channel_cpi(x, d, config, config.scenario.eve_grid_m[:1], 11, 4)
    est = measured_dl_sinr(rx['y_ue'], s_dl, d.code, dl_stream_gains(d.w, d.p_tx, config.scenario))
    np.testing.assert_array_equal(r.sinr_dl_measured, est.sinr)
    np.testing.assert_array_equal(r.sinr_dl_measured_se, est.sinr_se)
    np.testing.assert_array_equal(r.sinr_dl_min_pulse, est.sinr_min_pulse)
    np.testing.assert_array_equal(r.dl_floor_w, est.floor_w)


def test_link_summary_is_the_mean_and_the_batch_means_standard_error():
    measured = np.array([[1.0, 0.30], [1.2, 0.34], [0.8, 0.29], [1.1, 0.31]])
    design = np.array([[1.0, 0.30], [1.0, 0.32], [1.0, 0.30], [1.0, 0.30]])
    s = link_summary(measured, np.full_like(measured, 0.05), design)
    gap = measured - design
    se = np.sqrt(np.sum((gap - gap.mean(axis=0)) ** 2, axis=0) / 3) / 2
    np.testing.assert_allclose(s['measured'], [1.025, 0.31])
    np.testing.assert_allclose(s['design'], [1.0, 0.305])
    np.testing.assert_allclose(s['se'], se)
    np.testing.assert_allclose(s['z'], gap.mean(axis=0) / se)
    # without the design: the scatter of the estimates themselves; one CPI: its own se
    alone = link_summary(measured, np.full_like(measured, 0.05), None)
    np.testing.assert_allclose(alone['se'], measured.std(axis=0, ddof=1) / 2)
    assert alone['design'] == [] and alone['z'] == []
    one = link_summary(measured[:1], np.array([[0.05, 0.01]]), design[:1])
    assert one['se'] == [0.05, 0.01] and one['z'] == [0.0, 0.0]

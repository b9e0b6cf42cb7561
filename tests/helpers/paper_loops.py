"""Straightforward implementations of the paper's equations, element by element: the independent
references the vectorised core is tested against (tests/unit/test_ddmap.py, test_metrics.py,
test_bs_receiver.py)."""

from __future__ import annotations

import cmath
import math

import numpy as np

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


def region_cells(center, guard, ring, n_d=7, n_f=7):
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


def mean_of(values):
    return sum(values) / len(values)


def population_std(values):
    m = mean_of(values)
    return math.sqrt(sum((v - m) ** 2 for v in values) / len(values))


def reference_surrogates(bs, eve, sinr_dl, cfg):
    """Loop implementation of every surrogate from the paper's definitions (one design)."""
    sc, sen = cfg.scenario, cfg.sensing
    eps, omega, sigma2, beta = sen.epsilon, sen.omega, sc.noise_power, sen.beta_th
    t = (list(sc.delay_bins).index(sc.true_bin[0]), list(sc.doppler_bins_hz).index(sc.true_bin[1]))
    d = (list(sc.delay_bins).index(sc.dummy_bin[0]), list(sc.doppler_bins_hz).index(sc.dummy_bin[1]))
    gt, lt, qt = region_cells(t, sen.guard, sen.ring)
    gd, ld, qd = region_cells(d, sen.guard, sen.ring)
    every = [(a, b) for a in range(7) for b in range(7)]
    bs_off = [c for c in every if c not in gt]
    eve_off = [c for c in every if c not in gt and c not in gd]

    out = {}
    s_bs = bs[t]
    i_bs = omega * mean_of([bs[c] for c in lt]) + (1 - omega) * mean_of([bs[c] for c in qt])
    out['s_bs_true'], out['i_bs_true'] = s_bs, i_bs
    out['sinr_bs_true'] = s_bs / (i_bs + sigma2)
    vals = [bs[c] for c in bs_off]
    out['eta_bs'] = eta_bs = mean_of(vals) + beta * population_std(vals)
    out['s_bs_off'] = s_off = max(vals)
    out['xi_bs'] = (s_bs - s_off) / (s_bs + s_off + eps)
    out['pi_bs'] = s_off / (s_bs + eps)
    out['theta_bs'] = (s_bs - eta_bs) / (eta_bs + eps)

    per = {k: [] for k in FIELDS_EVE}
    for r in range(eve.shape[0]):
        m = eve[r]
        st, sd = m[t], m[d]
        it = omega * mean_of([m[c] for c in lt]) + (1 - omega) * mean_of([m[c] for c in qt])
        idum = omega * mean_of([m[c] for c in ld]) + (1 - omega) * mean_of([m[c] for c in qd])
        vals = [m[c] for c in eve_off]
        per['s_eve_true'].append(st)
        per['s_eve_dummy'].append(sd)
        per['sinr_eve_true'].append(st / (it + sigma2))
        per['sinr_eve_dummy'].append(sd / (idum + sigma2))
        per['eta_eve'].append(mean_of(vals) + beta * population_std(vals))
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


def paper_signals(w, p_tx, p_rx, code, s_dl, x_ul, sc, eve):
    """Noise-free y[l] (BS), z_E[l] and y_k[l] by scalar loops over eqs. (1), (4), the BS and Eve models."""
    L, N, M = sc.n_pulses, sc.n_tx, sc.n_rx
    lam, l0, f_d = sc.wavelength_m, sc.true_bin[0], sc.true_bin[1]
    u = np.asarray(sc.target_m) / math.dist(sc.target_m, (0, 0, 0))
    s_sen = [math.sqrt(sc.p_sen / N)] * N

    def x_at(t, m):
        if m < 0:
            if sc.signals_before_cpi == 'zero':
                return [0j] * N
            m %= L
        return [sum(w[n, k] * s_dl[t, m, k] for k in range(sc.k_dl)) + s_sen[n] * code[m] for n in range(N)]

    def a(p):
        return [cmath.exp(-2j * math.pi / lam * float(u @ p[n])) for n in range(p.shape[0])]

    def pg(a_, b_):
        d = math.dist(a_, b_)
        return math.sqrt(sc.beta0) * d ** (-sc.path_loss_exponent / 2) * cmath.exp(-2j * math.pi * d / lam)

    d_bt = math.dist(sc.target_m, (0, 0, 0))
    alpha = sc.target_reflection * sc.beta0 * d_bt**-sc.path_loss_exponent * cmath.exp(-4j * math.pi * d_bt / lam)
    T = s_dl.shape[0]
    y = np.zeros((T, L, M), complex)
    z = np.zeros((T, eve.shape[0], L), complex)
    y_ue = np.zeros((T, L, sc.k_dl), complex)
    for t in range(T):
        for l in range(L):
            x_now, x_del = x_at(t, l), x_at(t, l - l0)
            st = l if sc.echo_tx_state == 'rx' else (l - l0) % L
            a_t, a_r = a(p_tx[st]), a(p_rx[l])
            at_h_x = sum(a_t[n].conjugate() * x_del[n] for n in range(N))
            dop = cmath.exp(2j * math.pi * f_d * l * sc.pri_s)
            for i in range(M):
                ul = sum(
                    math.sqrt(sc.ul_power[j])
                    * sc.alpha_ul[j]
                    * cmath.exp(2j * math.pi / lam * math.dist(p_rx[l, i], sc.ul_users_m[j]))
                    * x_ul[t, l, j]
                    for j in range(sc.k_ul)
                )
                si = sum(
                    sc.rho_si * cmath.exp(-2j * math.pi / lam * math.dist(p_tx[l, n], p_rx[l, i])) * x_now[n]
                    for n in range(N)
                )
                y[t, l, i] = ul + alpha * dop * a_r[i] * at_h_x + si
            for r in range(eve.shape[0]):
                d_te = math.dist(eve[r], sc.target_m)
                h_te = (
                    sc.target_reflection
                    * sc.beta0
                    * (d_bt * d_te) ** (-sc.path_loss_exponent / 2)
                    * cmath.exp(-2j * math.pi * (d_bt + d_te) / lam)
                )
                z[t, r, l] = dop * h_te * at_h_x + sum(
                    math.sqrt(sc.ul_power[j]) * pg(sc.ul_users_m[j], eve[r]) * x_ul[t, l, j] for j in range(sc.k_ul)
                )
            for k in range(sc.k_dl):
                h = [
                    sc.alpha_dl[k] * cmath.exp(2j * math.pi / lam * math.dist(p_tx[l, n], sc.dl_users_m[k]))
                    for n in range(N)
                ]
                y_ue[t, l, k] = sum(h[n].conjugate() * x_now[n] for n in range(N)) + sum(
                    math.sqrt(sc.ul_power[j]) * pg(sc.ul_users_m[j], sc.dl_users_m[k]) * x_ul[t, l, j]
                    for j in range(sc.k_ul)
                )
    return y, z, y_ue

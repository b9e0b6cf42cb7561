"""The surrogates of one design and their analytic gradients (reverse mode, Wirtinger calculus).

`forward` computes, for one design (W, P_t, P_r), the same expected maps and surrogates as
`optim.evaluator.Evaluator.surrogates` / `model.design.analyse` - with the worst-case terms optionally
smoothed (`Smoothing`): Psi_E's minimum over Eve's grid by a soft-min, the strongest off-peak
cells of the BS and Eve maps by a p-norm soft-max, the EDD crossing hinge by a softplus. Every
smoothing bounds its exact term from the safe side (soft-min <= min, p-norm >= max, softplus >=
hinge), so a smoothed objective never promises more than the exact one delivers. `backward`
takes the adjoints dJ/d(surrogate) of a scalar J and returns dJ/dW, dJ/dP_t, dJ/dP_r (and
dJ/dq of the BS's per-pulse reference).

Conventions. A complex quantity z carries the real gradient G_z = dJ/dRe z + j dJ/dIm z
(= 2 dJ/dz*, Wirtinger). Then z = c x gives G_x = conj(c) G_z, z = c conj(x) gives
G_x = conj(G_z) c, |z|^2 gives G_z = 2 z dJ/d|z|^2, and z = exp(j theta) gives
dJ/dtheta = -Im(conj(G_z) z). Positions get dJ/dp [1/m] on all three axes.

The BS map is written in the per-pulse reference q[l] of its matched filter,
A(tau, f) = sum_l r[l] conj(q[l]) phi0[l, (tau, f)], phi0 = exp(-j2pi f l T) conj(c[l - tau]):
the paper's receiver has q = sqrt(P_sen) at every pulse; a receiver that knows its trajectory
(q[l] = a_t^H(P_t[l]) s_sen) passes its own q and chains the returned dJ/dq into dJ/dP_t.

A sampled world (`model.sampled_worlds.WorldSamples.take(s)`, a robust design's: docs/model.md §12)
puts the antennas at the design's positions plus its offsets and adds its CSI errors to the
channels; the BS's combiner stays at the design's Rx positions (it combines with what it believes),
its echo has its own row (the combiner's gain on the world's echo, its round-trip error) and each
Eve point its own echo row. The derivatives are with respect to the design's positions (the
offsets are fixed): the same numbers as with respect to the world's.

Shapes: L pulses, N_tx = N, N_rx = M, K DL and J UL users, C = D F map cells, R Eve points.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from maisac_ros.config import Config
from maisac_ros.model import channels as ch
from maisac_ros.model.arrays import abs2
from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.sampled_worlds import WorldSamples
from maisac_ros.model.signals import bs_echo_scale, echo_indices, eve_channels, eve_echo_scale, sensing_vector
from maisac_ros.model.surrogates import Surrogates, map_regions

__all__ = [
    'DIFFERENTIABLE',
    'EXACT',
    'Gradient',
    'Smoothing',
    'SurrogateModel',
    'Tape',
    'backward',
    'forward',
    'resmooth',
]

#: Surrogates `backward` takes adjoints for (scalars, and sinr_dl (L, K)).
DIFFERENTIABLE = (
    'psi_eve',
    'delta_dom',
    'delta_thr',
    'delta_pk',
    'true_crossing',
    'sinr_bs_true',
    'xi_bs',
    'pi_bs',
    'theta_bs',
    'sinr_dl',
)


@dataclass(frozen=True)
class Smoothing:
    """How the worst-case terms are smoothed; the defaults are the exact (non-smooth) terms.

    psi_temperature : float >= 0   soft-min of Psi_E over Eve's grid, -T log sum exp(-x / T)
                                   (<= min; T in the units of SINR); 0 = the exact minimum
    peak_order : float >= 1        p of the p-norm soft-max of the off-peak cells (>= max,
                                   scale-free; within a factor n^(1/p) of it); inf = the exact max
    hinge_temperature : float >= 0 softplus T log(1 + exp(z / T)) of the EDD true-bin crossing
                                   (>= the hinge); 0 = the exact hinge
    """

    psi_temperature: float = 0.0
    peak_order: float = math.inf
    hinge_temperature: float = 0.0


EXACT = Smoothing()


@dataclass(frozen=True)
class SurrogateModel:
    """Everything `forward` needs that does not change with the design (one scenario and code)."""

    k0: float  # 2 pi / lambda [rad/m]
    u: np.ndarray  # (3,) unit vector to the target
    amp: float  # sqrt(P_sen / N_tx): every entry of s_sen
    p_sen: float
    noise: float  # sigma^2
    state: np.ndarray  # (L,) int, steering state of each receive pulse's echo (a permutation)
    shift: np.ndarray  # (L,) int, (n + l0) mod L: the receive pulse of symbol n's echo
    bs_scale: np.ndarray  # (L,) complex, alpha e^{j2pi f_D l T} sqrt(N_rx) (0 if no echo)
    eve_scale: np.ndarray  # (L,) complex, e^{j2pi f_D l T} (0 if no echo)
    code: np.ndarray  # (L,) c[l]
    echo_code: np.ndarray  # (L,) c[(l - l0) mod L]
    phi: np.ndarray  # (L, C) exp(-j2pi f l T) conj(c[l - tau])
    phi_h: np.ndarray  # (C, L) conj(phi).T, for the backward products
    cross: np.ndarray  # (L, C) phi[(n + l0) mod L] conj(phi[n])
    cross_h: np.ndarray  # (C, L) conj(cross).T
    ref_power: np.ndarray  # (L, D) |phi|^2
    n_doppler: int  # F
    dl_users: np.ndarray  # (K, 3) [m]
    alpha_dl: np.ndarray  # (K,)
    ul_users: np.ndarray  # (J, 3) [m]
    alpha_ul: np.ndarray  # (J,)
    ul_amp: np.ndarray  # (J,) sqrt(p_j)
    dl_ul_interference: np.ndarray  # (K,) sum_j p_j |h_jk|^2
    rho_si: float
    eve_gain: np.ndarray  # (R,) |h_tar,E(p_r)|^2
    eve_floor: np.ndarray  # (R, D) P_sen sum_j |sqrt(p_j) h_jE|^2 |phi|^2 (UL power at Eve)
    uniform_floor: bool  # eve_floor the same at every delay ('cyclic' mode)
    t_cell: int  # flat index of the true bin
    d_cell: int  # flat index of the dummy bin
    int_true: np.ndarray  # (C,) omega ring-mean + (1 - omega) remainder-mean weights, true bin
    int_dum: np.ndarray  # (C,) the same around the dummy bin
    off_true: np.ndarray  # (n_t,) int, cells of Omega \ G_true
    off_both: np.ndarray  # (n_b,) int, cells of Omega \ (G_true u G_dum)
    beta_th: float
    epsilon: float
    sinr_bs_min: float
    sinr_dl_min: np.ndarray  # (K,)
    # products of the constants above that `forward` / `backward` would otherwise form every call
    reference: np.ndarray  # (L,) complex, the paper's BS reference sqrt(P_sen) (`default_reference`)
    bs_power: np.ndarray  # (L,) |bs_scale|^2
    eve_power: np.ndarray  # (L,) |eve_scale|^2
    bs_shifted: np.ndarray  # (L, 1) bs_scale[shift]
    bs_shifted_h: np.ndarray  # (L, 1) conj(bs_scale[shift])
    reference_h: np.ndarray  # (L,) conj(reference)
    reference_power: np.ndarray  # (L,) |reference|^2
    reference_pair: np.ndarray  # (L,) conj(reference[shift]) reference
    reference_pair_h: np.ndarray  # (L,) conj(reference_pair)
    eve_echo_h: np.ndarray  # (L,) conj(eve_scale echo_code)
    bs_echo_h: np.ndarray  # (L,) conj(bs_scale echo_code)
    code_h: np.ndarray  # (L,) conj(code)
    regions_key: tuple  # what the map regions (t_cell ... off_both) were made from

    @classmethod
    def build(
        cls, config: Config, code: np.ndarray, kernel: DDKernel | None = None, previous: SurrogateModel | None = None
    ) -> SurrogateModel:
        """Constants for `config`'s scenario and the probing `code` (kernel: the code's, if built).

        previous : a model built from the same `kernel` object (a replan loop's last CPI): its
        kernel-derived arrays and, when the map regions' inputs are the same, its region arrays are
        reused instead of made again (the same numbers; the scene's motion changes neither).
        """
        sc, sen = config.scenario, config.sensing
        kernel = DDKernel.build(code, sc) if kernel is None else kernel
        n_f = sc.doppler_bins_hz.size
        key = (
            tuple(sc.true_index),
            tuple(sc.dummy_index),
            sc.delay_bins.size,
            n_f,
            tuple(sen.guard),
            tuple(sen.ring),
            sen.omega,
        )
        same_kernel = previous is not None and previous.phi is kernel.phi and previous.cross is kernel.cross
        if same_kernel and previous is not None and previous.regions_key == key:
            t_cell, d_cell = previous.t_cell, previous.d_cell
            int_true, int_dum = previous.int_true, previous.int_dum
            off_true, off_both = previous.off_true, previous.off_both
        else:
            reg = map_regions(sc, sen)
            t_cell = sc.true_index[0] * n_f + sc.true_index[1]
            d_cell = sc.dummy_index[0] * n_f + sc.dummy_index[1]
            int_true, int_dum = reg.interference_true, reg.interference_dum
            off_true, off_both = np.flatnonzero(reg.off_true.ravel()), np.flatnonzero(reg.off_both.ravel())
        if same_kernel and previous is not None:
            phi_h, cross_h = previous.phi_h, previous.cross_h
        else:
            phi_h = np.ascontiguousarray(np.conj(kernel.phi).T)
            cross_h = np.ascontiguousarray(np.conj(kernel.cross).T)
        _, _, state = echo_indices(sc)
        eve = eve_channels(sc.eve_grid_m, sc)  # h_tar,E and sqrt(p_j) h_jE at the grid points
        bs_scale, eve_scale = bs_echo_scale(sc), eve_echo_scale(sc)
        reference = np.full(kernel.phi.shape[0], np.sqrt(sc.p_sen), dtype=complex)
        reference_pair = np.conj(reference[kernel.shift]) * reference
        return cls(
            k0=ch.wavenumber(sc.wavelength_m),
            u=ch.target_direction(sc),
            amp=float(sensing_vector(sc)[0].real),
            p_sen=sc.p_sen,
            noise=sc.noise_power,
            state=np.asarray(state),
            shift=kernel.shift,
            bs_scale=bs_scale,
            eve_scale=eve_scale,
            code=np.asarray(code),
            echo_code=kernel.echo_code,
            phi=kernel.phi,
            phi_h=phi_h,
            cross=kernel.cross,
            cross_h=cross_h,
            ref_power=kernel.ref_power,
            n_doppler=n_f,
            dl_users=sc.dl_users_m,
            alpha_dl=sc.alpha_dl,
            ul_users=sc.ul_users_m,
            alpha_ul=sc.alpha_ul,
            ul_amp=np.sqrt(sc.ul_power),
            dl_ul_interference=ch.ul_interference_at_dl_users(sc),
            rho_si=sc.rho_si,
            eve_gain=abs2(eve.target),
            eve_floor=sc.p_sen * np.sum(abs2(eve.ul), axis=-1)[:, None] * kernel.ref_power.sum(axis=0)[None, :],
            uniform_floor=kernel.uniform_reference,
            t_cell=t_cell,
            d_cell=d_cell,
            int_true=int_true,
            int_dum=int_dum,
            off_true=off_true,
            off_both=off_both,
            beta_th=sen.beta_th,
            epsilon=sen.epsilon,
            sinr_bs_min=sen.sinr_bs_min,
            sinr_dl_min=sen.sinr_dl_min,
            reference=reference,
            reference_h=np.conj(reference),
            reference_power=abs2(reference),
            reference_pair=reference_pair,
            reference_pair_h=np.conj(reference_pair),
            bs_shifted_h=np.conj(bs_scale[kernel.shift])[:, None],
            bs_power=abs2(bs_scale),
            eve_power=abs2(eve_scale),
            bs_shifted=bs_scale[kernel.shift, None],
            eve_echo_h=np.conj(eve_scale * kernel.echo_code),
            bs_echo_h=np.conj(bs_scale * kernel.echo_code),
            code_h=np.conj(np.asarray(code)),
            regions_key=key,
        )

    @property
    def default_reference(self) -> np.ndarray:
        """(L,) the paper's BS reference gain sqrt(P_sen) at every pulse (a copy)."""
        return self.reference.copy()


@dataclass(frozen=True)
class Gradient:
    """dJ/d(design) of a scalar J.

    w : (N, K) complex          dJ/dRe W + j dJ/dIm W
    p_tx : (L, N, 3), p_rx : (L, M, 3)   dJ/dp [1/m]
    reference : (L,) complex    dJ/dRe q + j dJ/dIm q of the BS's per-pulse reference
    """

    w: np.ndarray
    p_tx: np.ndarray
    p_rx: np.ndarray
    reference: np.ndarray


class Tape:
    """The intermediate values of one `forward` pass that `backward` needs (plain attributes).

    surrogates : Surrogates   as smoothed; exact : dict   the exact values of the smoothed terms
    (psi_eve, s_bs_off, s_eve_off, xi_bs, pi_bs, delta_pk, true_crossing; empty when EXACT).
    """

    surrogates: Surrogates
    exact: dict
    # the intermediates (forward's names; set by forward in one update)
    w: np.ndarray
    q: np.ndarray
    a: np.ndarray
    a_st: np.ndarray
    dv_tx: np.ndarray
    d_tx: np.ndarray
    n_dl: int
    dlh: np.ndarray
    dlh_los: np.ndarray  # the position-dependent part of dlh (dlh without a world's CSI error)
    cb: np.ndarray
    h_si: np.ndarray
    h_si_los: np.ndarray
    si: np.ndarray
    dv_ul: np.ndarray
    d_ul: np.ndarray
    h_ul: np.ndarray
    h_ul_los: np.ndarray
    world: WorldSamples | None  # the sampled world of the pass (None: the design model)
    bs_row: np.ndarray  # (L, N) a world's BS echo row per receive pulse (bs_aw = bs_row @ W)
    bs_aw: np.ndarray  # the BS's echo symbols: aw in the design model
    amp_eve_r: np.ndarray  # (R, C) a world's per-point Eve echo amplitudes
    aw_r: np.ndarray  # (R, L, K) a world's per-point Eve echo symbol rows
    ulb: np.ndarray
    aw: np.ndarray
    sw: np.ndarray
    det: np.ndarray
    var: np.ndarray
    e_sh: np.ndarray
    pair: np.ndarray
    q_pair: np.ndarray
    amp_bs: np.ndarray
    amp_eve: np.ndarray
    s_bs: float
    i_bs: float
    eta_bs: float
    w_eta_bs: np.ndarray
    s_off: float
    w_off: np.ndarray
    s_et: np.ndarray
    s_ed: np.ndarray
    i_et: np.ndarray
    i_ed: np.ndarray
    eta_e: np.ndarray
    w_eta_e: np.ndarray
    s_eoff: np.ndarray
    w_eoff: np.ndarray
    w_psi: np.ndarray
    w_cross: np.ndarray
    hw: np.ndarray
    wanted: np.ndarray
    s_dl: np.ndarray
    den_dl: np.ndarray
    # the maps and the terms the smoothing does not touch (`resmooth` reuses them)
    bs: np.ndarray  # (C,) the BS map
    maps: np.ndarray  # (R, C) Eve's maps
    echo: np.ndarray  # (C,) | (R, C) Eve's echo map(s)
    floor: np.ndarray  # (R, 1 | C) Eve's UL floor
    per_point: bool
    sinr_bs: float
    theta: float
    sinr_et: np.ndarray
    sinr_ed: np.ndarray
    dom: float
    thr: float
    cross_z: np.ndarray
    sinr_dl: np.ndarray
    v_bs: float
    v_dl: float


def _soft_min(x: np.ndarray, temperature: float) -> tuple[float, np.ndarray]:
    """-T log sum exp(-x / T) (<= min x) and its weights d/dx (sum 1); T = 0: min and a one-hot."""
    if temperature <= 0:
        weights = np.zeros_like(x)
        weights[np.argmin(x)] = 1.0
        return float(x.min()), weights
    z = -x / temperature
    top = z.max()
    e = np.exp(z - top)
    total = e.sum()
    return float(-temperature * (top + np.log(total))), e / total


def _soft_max_rows(x: np.ndarray, order: float) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise p-norm (>= max, for x >= 0) of (..., n) and its weights d/dx; p = inf: max, one-hot."""
    if math.isinf(order):
        idx = np.argmax(x, axis=-1)
        weights = np.zeros_like(x)
        np.put_along_axis(weights, idx[..., None], 1.0, axis=-1)
        return np.take_along_axis(x, idx[..., None], axis=-1)[..., 0], weights
    top = np.maximum(x.max(axis=-1, keepdims=True), np.finfo(float).tiny)
    ratio = x / top
    total = np.sum(ratio**order, axis=-1, keepdims=True)
    return (top * total ** (1 / order))[..., 0], ratio ** (order - 1) * total ** (1 / order - 1)


def _soft_max(x: np.ndarray, order: float) -> tuple[float, np.ndarray]:
    """`_soft_max_rows` of one (n,) vector (the hot path: fewer, cheaper numpy calls)."""
    i = int(np.argmax(x))
    top = float(x[i])
    if math.isinf(order):
        weights = np.zeros_like(x)
        weights[i] = 1.0
        return top, weights
    ratio = x / max(top, np.finfo(float).tiny)
    powered = ratio ** (order - 1)
    total = float(powered @ ratio)
    return top * total ** (1 / order), powered * total ** (1 / order - 1)


def _threshold(x: np.ndarray, beta: float) -> tuple[float, np.ndarray]:
    """`_threshold_rows` of one (n,) vector."""
    n = x.size
    mean = float(x.sum()) / n
    dev = x - mean
    std = math.sqrt(float(dev @ dev) / n)
    weights = (1.0 / n + (beta / (n * std)) * dev) if std > 0 else np.full(n, 1.0 / n)
    return mean + beta * std, weights


def _soft_plus(z: np.ndarray, temperature: float) -> tuple[np.ndarray, np.ndarray]:
    """T log(1 + exp(z / T)) (>= max(z, 0)) and its derivative; T = 0: the hinge."""
    if temperature <= 0:
        return np.maximum(z, 0.0), (z > 0).astype(float)
    s = z / temperature
    return temperature * np.logaddexp(0.0, s), 0.5 * (1 + np.tanh(s / 2))


def _threshold_rows(x: np.ndarray, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise mean + beta std (population) of (..., n) and its weights d/dx."""
    n = x.shape[-1]
    mean = x.mean(axis=-1, keepdims=True)
    dev = x - mean
    std = np.sqrt(np.mean(dev * dev, axis=-1, keepdims=True))
    safe = np.where(std > 0, std, 1.0)
    weights = 1.0 / n + np.where(std > 0, beta * dev / (n * safe), 0.0)
    return (mean + beta * std)[..., 0], weights


def forward(
    m: SurrogateModel,
    w: np.ndarray,
    p_tx: np.ndarray,
    p_rx: np.ndarray,
    smoothing: Smoothing = EXACT,
    reference: np.ndarray | None = None,
    world: WorldSamples | None = None,
) -> Tape:
    """Expected maps and surrogates of one design, remembered for `backward`.

    Parameters
    ----------
    w : (N, K) complex            beamformer W
    p_tx : (L, N, 3), p_rx : (L, M, 3)   trajectories [m]
    smoothing : Smoothing         EXACT gives the numbers of `Evaluator.surrogates`
    reference : (L,) complex      the BS's per-pulse reference gain q[l]; None = sqrt(P_sen)
    world : WorldSamples          one sampled world (no leading axis): the design in that world
                                  (the numbers of `optim.robust.RobustEvaluator`'s world); None =
                                  the design model

    Returns
    -------
    Tape with `.surrogates` (a `Surrogates` of one design; Psi_E, the off-peak maxima and the
    crossing smoothed as asked, everything derived from them accordingly).
    """
    t = Tape()
    q = m.reference if reference is None else np.asarray(reference, dtype=complex)
    n_rx = p_rx.shape[-2]
    k0, n_f = m.k0, m.n_doppler
    # where the antennas are: the design's, or a sampled world's (the design's plus its offsets)
    wp_tx, wp_rx = (p_tx, p_rx) if world is None else (p_tx + world.tx_offset, p_rx + world.rx_offset)
    # channels: the kernels of model/channels.py (with the paths kept for the position derivatives)
    a = ch.steering_h(wp_tx, m.u, k0)  # (L, N)    a_t^H
    # the DL users and the Rx antennas seen from each Tx antenna: one distance array, one phase
    n_dl = m.dl_users.shape[0]
    points = np.concatenate([np.broadcast_to(m.dl_users, (p_tx.shape[0],) + m.dl_users.shape), wp_rx], axis=1)
    tx_paths = ch.array_paths(wp_tx, points)  # (L, K + M, N): p_t,n - q
    dv_tx, d_tx = tx_paths.delta, tx_paths.length
    phase_tx = ch.spherical_wave(d_tx, k0)
    dlh = dlh_los = m.alpha_dl[:, None] * phase_tx[:, :n_dl]  # (L, K, N)  h_dl,k^H
    cb = ch.steering_h(p_rx, m.u, k0) / np.sqrt(n_rx)  # (L, M)    u_BS^H (at the design's positions)
    h_si = h_si_los = m.rho_si * phase_tx[:, n_dl:]  # (L, M, N)  H_SI
    if world is not None and world.has_csi_error:  # a world's CSI errors, the same at every pulse
        assert world.dl_error is not None and world.si_error is not None
        dlh = dlh_los + np.conj(world.dl_error)
        h_si = h_si_los + world.si_error
    si = (cb[:, None, :] @ h_si)[:, 0, :]  # (L, N)
    ul_paths = ch.array_paths(wp_rx, m.ul_users)  # (L, J, M): p_r,i - q_j
    dv_ul, d_ul = ul_paths.delta, ul_paths.length
    h_ul = h_ul_los = ch.array_channels_of(ul_paths, m.alpha_ul, k0)  # (L, J, M)
    if world is not None and world.ul_error is not None:
        h_ul = h_ul_los + world.ul_error
    ulb = m.ul_amp * (h_ul @ cb[:, :, None])[..., 0]  # (L, J)
    # BS observation (signals.bs_model) and its map in the reference q
    a_st = a[m.state]
    a_s = m.amp * a_st.sum(axis=-1)  # a_t^H s_sen
    aw = a_st @ w  # (L, K)
    bs_row, bs_a_s, bs_aw = a_st, a_s, aw
    if world is not None:  # the world's echo row at the BS: its combiner's gain, its round-trip error
        bs_row = (world.echo_gain / np.sqrt(n_rx))[:, None] * a_st
        if world.bs_echo_error is not None:
            bs_row = bs_row + cb @ world.bs_echo_error
        bs_a_s, bs_aw = m.amp * bs_row.sum(axis=-1), bs_row @ w
    si_s = m.amp * si.sum(axis=-1)
    sw = si @ w
    det = m.bs_scale * bs_a_s * m.echo_code + si_s * m.code
    var = m.bs_power * abs2(bs_aw).sum(axis=-1) + abs2(sw).sum(axis=-1) + abs2(ulb).sum(axis=-1)
    e_sh = m.bs_shifted * bs_aw[m.shift]  # echo of symbol n (at n + l0)
    pair = (e_sh * np.conj(sw)).sum(axis=-1)
    if reference is None:  # the paper's reference: its products are the model's constants
        q_pair, q_h, q_power = m.reference_pair, m.reference_h, m.reference_power
    else:
        q_pair, q_h, q_power = np.conj(q[m.shift]) * q, np.conj(q), abs2(q)
    det_q, var_q, pair_q = det * q_h, var * q_power, pair * q_pair
    amp_bs = det_q @ m.phi  # (C,)
    bs = abs2(amp_bs) + np.repeat(var_q @ m.ref_power, n_f) + 2 * np.real(pair_q @ m.cross)
    # Eve: one echo map E, the grid's maps g_r E + f_r (ddmap.SharedEchoMaps)
    e_code = m.eve_scale * a_s * m.echo_code
    amp_eve = e_code @ m.phi
    floor = m.eve_floor[:, :1] if m.uniform_floor else np.repeat(m.eve_floor, n_f, axis=1)  # (R, 1|C)
    err = None if world is None else world.eve_echo_error
    per_point = err is not None
    if err is not None:
        # a world's CSI error gives every Eve point a row of its own, a_t^H + e_r (constant over pulses):
        # amplitudes amp_eve + (e_r s_sen) kappa, kappa the code part of a unit static echo; symbols aw + e_r W
        kappa = (m.eve_scale * m.echo_code) @ m.phi  # (C,)
        amp_eve_r = amp_eve[None, :] + (m.amp * err.sum(axis=-1))[:, None] * kappa[None, :]  # (R, C)
        aw_r = aw[None, :, :] + (err @ w)[:, None, :]  # (R, L, K)
        e_var_r = m.eve_power * abs2(aw_r).sum(axis=-1)  # (R, L)
        echo = m.p_sen * (abs2(amp_eve_r) + np.repeat(e_var_r @ m.ref_power, n_f, axis=-1))  # (R, C)
        maps = m.eve_gain[:, None] * echo + floor  # (R, C)
        t.amp_eve_r, t.aw_r = amp_eve_r, aw_r
    else:
        e_var = m.eve_power * abs2(aw).sum(axis=-1)
        echo = m.p_sen * (abs2(amp_eve) + np.repeat(e_var @ m.ref_power, n_f))
        maps = m.eve_gain[:, None] * echo[None, :] + floor  # (R, C)
    # BS surrogates
    sig2, eps = m.noise, m.epsilon
    s_bs, i_bs = bs[m.t_cell], bs @ m.int_true
    sinr_bs = s_bs / (i_bs + sig2)
    eta_bs, w_eta_bs = _threshold(bs[m.off_true], m.beta_th)
    theta = (s_bs - eta_bs) / (eta_bs + eps)
    # Eve surrogates
    s_et, s_ed = maps[:, m.t_cell], maps[:, m.d_cell]
    i_et, i_ed = maps @ m.int_true, maps @ m.int_dum
    if m.uniform_floor and not per_point:
        # map_r = g_r E + f_r: the threshold and the soft-max follow from E's (metrics._eve_stats)
        eta_echo, w_eta_e = _threshold(echo[m.off_both], m.beta_th)
        eta_e = m.eve_gain * eta_echo + floor[:, 0]
    else:
        eta_e, w_eta_e = _threshold_rows(maps[:, m.off_both], m.beta_th)
    sinr_et, sinr_ed = s_et / (i_et + sig2), s_ed / (i_ed + sig2)
    inv_r = 1.0 / s_et.size  # grid means as sum * 1/R (np.mean costs more here)
    dom = float(((s_ed - s_et) / (s_ed + s_et + eps)).sum()) * inv_r
    thr = float(((s_ed - eta_e) / (eta_e + eps)).sum()) * inv_r
    cross_z = (s_et - eta_e) / (eta_e + eps)
    # DL SINR, eq. (5)
    hw = dlh @ w  # (L, K, K) h_k^H w_m
    gain = abs2(hw)
    wanted = np.diagonal(gain, axis1=-2, axis2=-1)
    s_dl = m.amp * dlh.sum(axis=-1)  # h_k^H s_sen
    den_dl = gain.sum(axis=-1) - wanted + m.dl_ul_interference + abs2(s_dl) + sig2
    sinr_dl = wanted / den_dl
    v_bs = max(m.sinr_bs_min - sinr_bs, 0.0)
    v_dl = float(np.maximum(m.sinr_dl_min - sinr_dl, 0.0).sum())
    t.__dict__.update(
        w=w,
        q=q,
        a=a,
        a_st=a_st,
        dv_tx=dv_tx,
        d_tx=d_tx,
        n_dl=n_dl,
        dlh=dlh,
        dlh_los=dlh_los,
        cb=cb,
        h_si=h_si,
        h_si_los=h_si_los,
        si=si,
        dv_ul=dv_ul,
        d_ul=d_ul,
        h_ul=h_ul,
        h_ul_los=h_ul_los,
        world=world,
        bs_row=bs_row,
        bs_aw=bs_aw,
        ulb=ulb,
        aw=aw,
        sw=sw,
        det=det,
        var=var,
        e_sh=e_sh,
        pair=pair,
        q_pair=q_pair,
        amp_bs=amp_bs,
        amp_eve=amp_eve,
        s_bs=s_bs,
        i_bs=i_bs,
        eta_bs=eta_bs,
        w_eta_bs=w_eta_bs,
        s_et=s_et,
        s_ed=s_ed,
        i_et=i_et,
        i_ed=i_ed,
        eta_e=eta_e,
        w_eta_e=w_eta_e,
        hw=hw,
        wanted=wanted,
        s_dl=s_dl,
        den_dl=den_dl,
        # what `_smooth` needs besides
        bs=bs,
        maps=maps,
        echo=echo,
        floor=floor,
        per_point=per_point,
        sinr_bs=sinr_bs,
        theta=theta,
        sinr_et=sinr_et,
        sinr_ed=sinr_ed,
        dom=dom,
        thr=thr,
        cross_z=cross_z,
        sinr_dl=sinr_dl,
        v_bs=v_bs,
        v_dl=v_dl,
    )
    return _smooth(m, t, smoothing)


def resmooth(m: SurrogateModel, t: Tape, smoothing: Smoothing) -> Tape:
    """`forward`'s pass `t` with other smoothing: the maps and every term the smoothing does not
    touch are `t`'s (shared, not recomputed); the same numbers as `forward` with `smoothing`."""
    out = Tape()
    out.__dict__.update(t.__dict__)
    return _smooth(m, out, smoothing)


def _smooth(m: SurrogateModel, t: Tape, smoothing: Smoothing) -> Tape:
    """The worst-case terms of `forward`'s maps as `smoothing` asks, and the surrogates from them."""
    eps = m.epsilon
    bs, maps, echo, floor, per_point = t.bs, t.maps, t.echo, t.floor, t.per_point
    s_bs, s_ed, s_et, sinr_ed, sinr_et = t.s_bs, t.s_ed, t.s_et, t.sinr_ed, t.sinr_et
    s_off, w_off = _soft_max(bs[m.off_true], smoothing.peak_order)
    xi = (s_bs - s_off) / (s_bs + s_off + eps)
    pi = s_off / (s_bs + eps)
    if m.uniform_floor and not per_point:
        off_echo, w_eoff = _soft_max(echo[m.off_both], smoothing.peak_order)
        s_eoff = m.eve_gain * off_echo + floor[:, 0]
    else:
        s_eoff, w_eoff = _soft_max_rows(maps[:, m.off_both], smoothing.peak_order)
    psi, w_psi = _soft_min(sinr_ed - sinr_et, smoothing.psi_temperature)
    inv_r = 1.0 / s_et.size
    pk = float(((s_ed - s_eoff) / (s_ed + s_eoff + eps)).sum()) * inv_r
    crossing_r, w_cross = _soft_plus(t.cross_z, smoothing.hinge_temperature)
    # one design's scalars as np.float64 where Surrogates holds a batch's arrays (a batch of none)
    f = cast(Callable[[Any], np.ndarray], np.float64)
    if smoothing != EXACT:
        # the exact worst-case terms beside the smoothed ones (what the accept rule scores)
        x_min = float(np.min(sinr_ed - sinr_et))
        off_max = float(bs[m.off_true].max())
        eoff_max = (
            m.eve_gain * float(echo[m.off_both].max()) + floor[:, 0]
            if m.uniform_floor and not per_point
            else maps[:, m.off_both].max(axis=-1)
        )
        t.exact = {
            'psi_eve': x_min,
            's_bs_off': off_max,
            's_eve_off': eoff_max,
            'xi_bs': (s_bs - off_max) / (s_bs + off_max + eps),
            'pi_bs': off_max / (s_bs + eps),
            'delta_pk': float(((s_ed - eoff_max) / (s_ed + eoff_max + eps)).sum()) * inv_r,
            'true_crossing': float(np.maximum(t.cross_z, 0.0).sum()) * inv_r,
        }
    else:
        t.exact = {}
    t.surrogates = Surrogates(
        f(s_bs),
        f(t.i_bs),
        f(t.sinr_bs),
        f(t.eta_bs),
        f(s_off),
        f(xi),
        f(pi),
        f(t.theta),
        s_et,
        s_ed,
        sinr_et,
        sinr_ed,
        t.eta_e,
        s_eoff,
        f(psi),
        f(t.dom),
        f(t.thr),
        f(pk),
        f(float(crossing_r.sum()) * inv_r),
        t.sinr_dl,
        f(t.v_bs),
        f(t.v_dl),
    )
    t.__dict__.update(s_off=s_off, w_off=w_off, s_eoff=s_eoff, w_eoff=w_eoff, w_psi=w_psi, w_cross=w_cross)
    return t


def backward(m: SurrogateModel, t: Tape, adjoint: dict) -> Gradient:
    """Gradient of J = sum_s adjoint[s] * s (s in DIFFERENTIABLE; sinr_dl takes an (L, K) array).

    The surrogates are those of the `forward` pass that made `t` (smoothed as it was asked);
    with EXACT smoothing the max/min terms take the subgradient of their first extreme entry.
    """
    unknown = set(adjoint) - set(DIFFERENTIABLE)
    if unknown:
        raise ValueError(f'no gradient for {sorted(unknown)}; differentiable: {DIFFERENTIABLE}')

    def adj(name: str) -> float:
        return float(adjoint.get(name, 0.0))

    sig2, eps, n_f = m.noise, m.epsilon, m.n_doppler
    n_delay = m.ref_power.shape[1]
    n_eve = m.eve_gain.size
    # --- Eve surrogates -> Eve maps (R, C) -> echo map E (C,)
    g_x = adj('psi_eve') * t.w_psi  # d/d(SINR_dum - SINR_true) per point
    den_t, den_d = t.i_et + sig2, t.i_ed + sig2
    g_s_ed = g_x / den_d
    g_i_ed = -g_x * t.s_ed / den_d**2
    g_s_et = -g_x / den_t
    g_i_et = g_x * t.s_et / den_t**2
    g_eta = np.zeros(n_eve)
    g_s_eoff = np.zeros(n_eve)
    c = adj('delta_dom') / n_eve
    if c:
        den = t.s_ed + t.s_et + eps
        g_s_ed = g_s_ed + c * (2 * t.s_et + eps) / den**2
        g_s_et = g_s_et - c * (2 * t.s_ed + eps) / den**2
    c = adj('delta_thr') / n_eve
    if c:
        g_s_ed = g_s_ed + c / (t.eta_e + eps)
        g_eta = g_eta - c * (t.s_ed + eps) / (t.eta_e + eps) ** 2
    c = adj('delta_pk') / n_eve
    if c:
        den = t.s_ed + t.s_eoff + eps
        g_s_ed = g_s_ed + c * (2 * t.s_eoff + eps) / den**2
        g_s_eoff = g_s_eoff - c * (2 * t.s_ed + eps) / den**2
    c = adj('true_crossing') / n_eve
    if c:
        g_z = c * t.w_cross
        g_s_et = g_s_et + g_z / (t.eta_e + eps)
        g_eta = g_eta - g_z * (t.s_et + eps) / (t.eta_e + eps) ** 2
    g_maps = g_i_et[:, None] * m.int_true + g_i_ed[:, None] * m.int_dum
    g_maps[:, m.t_cell] += g_s_et
    g_maps[:, m.d_cell] += g_s_ed
    world = t.world
    per_point = world is not None and world.eve_echo_error is not None
    g_w_eve = None
    if m.uniform_floor and not per_point:
        g_echo = m.eve_gain @ g_maps  # (C,)
        g_echo[m.off_both] += (m.eve_gain @ g_eta) * t.w_eta_e + (m.eve_gain @ g_s_eoff) * t.w_eoff
    else:
        g_maps[:, m.off_both] += g_eta[:, None] * t.w_eta_e + g_s_eoff[:, None] * t.w_eoff
        g_echo = m.eve_gain @ g_maps
    if per_point:  # every point's own echo map (forward's per-point rows)
        assert world is not None and world.eve_echo_error is not None
        g_echo_r = m.eve_gain[:, None] * g_maps  # (R, C)
        g_amp_eve = (2 * m.p_sen * t.amp_eve_r * g_echo_r).sum(axis=0)  # amp_eve_r = amp_eve + a constant
        g_e_var_r = (m.p_sen * g_echo_r.reshape(n_eve, n_delay, n_f).sum(axis=-1)) @ m.ref_power.T  # (R, L)
        g_aw_r = 2 * t.aw_r * (m.eve_power * g_e_var_r)[..., None]  # (R, L, K)
        g_aw = g_aw_r.sum(axis=0)
        g_w_eve = np.conj(world.eve_echo_error).T @ g_aw_r.sum(axis=1)  # aw_r = aw + e_r W
    else:
        g_amp_eve = 2 * m.p_sen * t.amp_eve * g_echo
        g_e_var = m.ref_power @ (m.p_sen * g_echo.reshape(n_delay, n_f).sum(axis=-1))  # (L,)
        g_aw = 2 * t.aw * (m.eve_power * g_e_var)[:, None]
    g_a_s = m.eve_echo_h * (g_amp_eve @ m.phi_h)
    # --- BS surrogates -> BS map (C,)
    s, den = t.s_bs, t.i_bs + sig2
    g_sinr = adj('sinr_bs_true')
    g_s = g_sinr / den
    g_i = -g_sinr * s / den**2
    g_off = 0.0
    g_eta_bs = 0.0
    c = adj('xi_bs')
    if c:
        d = s + t.s_off + eps
        g_s += c * (2 * t.s_off + eps) / d**2
        g_off -= c * (2 * s + eps) / d**2
    c = adj('pi_bs')
    if c:
        g_s -= c * t.s_off / (s + eps) ** 2
        g_off += c / (s + eps)
    c = adj('theta_bs')
    if c:
        g_s += c / (t.eta_bs + eps)
        g_eta_bs -= c * (s + eps) / (t.eta_bs + eps) ** 2
    g_bs = g_i * m.int_true
    g_bs[m.t_cell] += g_s
    g_bs[m.off_true] += g_eta_bs * t.w_eta_bs + g_off * t.w_off
    g_amp_bs = 2 * t.amp_bs * g_bs
    g_det_q = g_amp_bs @ m.phi_h  # (L,)
    g_var_q = m.ref_power @ g_bs.reshape(n_delay, n_f).sum(axis=-1)
    g_pair_q = 2 * (g_bs @ m.cross_h)
    q = t.q
    g_det = q * g_det_q
    if t.q is m.reference:
        g_var = m.reference_power * g_var_q
        g_pair = m.reference_pair_h * g_pair_q
    else:
        g_var = abs2(q) * g_var_q
        g_pair = np.conj(t.q_pair) * g_pair_q
    g_q = np.conj(g_det_q) * t.det + 2 * q * t.var * g_var_q + np.conj(t.pair * np.conj(q[m.shift])) * g_pair_q
    g_q[m.shift] += np.conj(g_pair_q) * t.pair * q
    if world is None:  # the BS's echo is Eve's row a_t^H: one gradient for both
        g_a_s = g_a_s + m.bs_echo_h * g_det
        g_aw = g_aw + 2 * t.aw * (m.bs_power * g_var)[:, None]
        g_aw[m.shift] += m.bs_shifted_h * (t.sw * g_pair[:, None])
    else:  # a world's BS echo row bs_row (bs_aw = bs_row W)
        g_bs_a_s = m.bs_echo_h * g_det
        g_bs_aw = 2 * t.bs_aw * (m.bs_power * g_var)[:, None]
        g_bs_aw[m.shift] += m.bs_shifted_h * (t.sw * g_pair[:, None])
    g_si_s = m.code_h * g_det
    g_sw = 2 * t.sw * g_var[:, None] + np.conj(g_pair)[:, None] * t.e_sh
    g_ulb = 2 * t.ulb * g_var[:, None]
    # --- W and the per-pulse channel vectors
    w_h = np.conj(t.w).T
    g_w = np.conj(t.a_st).T @ g_aw + np.conj(t.si).T @ g_sw
    g_a = np.empty_like(t.a)
    g_a[m.state] = g_aw @ w_h + m.amp * g_a_s[:, None]
    g_row = None
    if world is not None:  # bs_row = (echo gain / sqrt(M)) a_st (+ u_BS^H E: below, through the combiner)
        g_row = g_bs_aw @ w_h + m.amp * g_bs_a_s[:, None]  # (L, N)
        g_w = g_w + np.conj(t.bs_row).T @ g_bs_aw
        g_a[m.state] += np.conj(world.echo_gain / np.sqrt(t.cb.shape[-1]))[:, None] * g_row
        if g_w_eve is not None:
            g_w = g_w + g_w_eve
    g_si = g_sw @ w_h + m.amp * g_si_s[:, None]
    k0 = m.k0
    g_ptx = (k0 * -np.imag(np.conj(g_a) * t.a))[..., None] * m.u
    g_sinr_dl = adjoint.get('sinr_dl')
    if g_sinr_dl is not None:
        g_sinr_dl = np.asarray(g_sinr_dl, dtype=float)
        g_wanted = g_sinr_dl / t.den_dl
        g_den = -g_sinr_dl * t.wanted / t.den_dl**2
        g_gain = np.repeat(g_den[:, :, None], g_den.shape[1], axis=2)
        diag = np.arange(g_den.shape[1])
        g_gain[:, diag, diag] += g_wanted - g_den
        g_hw = 2 * t.hw * g_gain  # (L, K, K)
        n_tx = t.w.shape[0]
        g_w = g_w + np.conj(t.dlh.reshape(-1, n_tx)).T @ g_hw.reshape(-1, g_hw.shape[-1])
        g_dlh = g_hw @ w_h + (m.amp * 2 * t.s_dl * g_den)[:, :, None]  # (L, K, N)
    # Rx side: SI row and UL coefficients through the combiner and the distances
    g_cb = (np.conj(t.h_si) @ g_si[:, :, None])[..., 0]  # (L, M)
    if world is not None and world.bs_echo_error is not None:  # bs_row's u_BS^H E
        assert g_row is not None
        g_cb = g_cb + g_row @ np.conj(world.bs_echo_error).T
    g_h_si = np.conj(t.cb)[:, :, None] * g_si[:, None, :]
    n_dl = t.n_dl
    g_d_tx = np.empty(t.d_tx.shape)  # dJ/d|p_t,n - point| [1/m]
    g_d_tx[:, :n_dl] = k0 * np.imag(np.conj(g_dlh) * t.dlh_los) if g_sinr_dl is not None else 0.0
    g_d_tx[:, n_dl:] = k0 * np.imag(np.conj(g_h_si) * t.h_si_los)
    g_d_tx /= t.d_tx
    g_ptx = g_ptx + np.einsum('lpn,lpni->lni', g_d_tx, t.dv_tx)
    g_prx = -np.einsum('lmn,lmni->lmi', g_d_tx[:, n_dl:], t.dv_tx[:, n_dl:])
    amp_ul = m.ul_amp[None, :, None]
    g_h_ul = amp_ul * np.conj(t.cb)[:, None, :] * g_ulb[:, :, None]  # (L, J, M)
    g_cb = g_cb + (amp_ul * np.conj(t.h_ul) * g_ulb[:, :, None]).sum(axis=1)
    g_d_ul = -k0 * np.imag(np.conj(g_h_ul) * t.h_ul_los) / t.d_ul
    g_prx = g_prx + (g_d_ul[..., None] * t.dv_ul).sum(axis=1)
    g_prx = g_prx + (k0 * -np.imag(np.conj(g_cb) * t.cb))[..., None] * m.u
    return Gradient(g_w, g_ptx, g_prx, g_q)

"""Per-pulse signal model of the paper's §II-B (docs/model.md §4).

Two views of the same model:

* `synthesize_cpi` draws symbols and noise and forms x[l], the BS's y[l] (raw N_rx vector and
  after the target-matched combiner), Eve's z_E[l] at any locations and each DL user's y_k[l]
  from the full channel matrices. The ROS channel node and the Monte-Carlo evaluation call it.
* `bs_observation` / `eve_observation` write each scalar observation as a linear combination
  r[l] = a[l] c[(l-l0)] + b[l] c[l] + sum_k E_k[l] s_k[(l-l0)] + S_k[l] s_k[l] + sum_j U_j[l] x_j[l]
  + noise, the form the closed-form expected DD maps (`model.ddmap.expected_map`) are computed from.

Indexing: pulses l = 0..L-1; delay l0 and Doppler f_D are the true target's bin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maisac_ros.config import Scenario
from maisac_ros.model import channels as ch
from maisac_ros.model.arrays import matmul

__all__ = [
    'CpiSignals',
    'EveChannels',
    'ObservationModel',
    'PulseChannels',
    'bs_echo_scale',
    'bs_model',
    'bs_observation',
    'complex_normal',
    'echo_indices',
    'eve_channels',
    'eve_echo_scale',
    'eve_model',
    'eve_observation',
    'eve_reference',
    'memo',
    'probing_code',
    'propagate',
    'pulse_channels',
    'qpsk',
    'sensing_vector',
    'synthesize_cpi',
    'transmit',
]


def memo(sc: Scenario, key: str, make):
    """Per-scenario memo of derived constants (a Scenario is immutable; the optimiser evaluates
    the model hundreds of thousands of times, so these small arrays are built once)."""
    cache = sc.__dict__.setdefault('_derived', {})
    if key not in cache:
        cache[key] = make()
    return cache[key]


def probing_code(sc: Scenario) -> np.ndarray:
    """c[l] = exp(j U[0, 2pi)) from default_rng(code_seed): (L,) unit-modulus, known to BS and Eve."""
    rng = np.random.default_rng(sc.code_seed)
    return np.exp(2j * np.pi * rng.uniform(0.0, 1.0, sc.n_pulses))


def sensing_vector(sc: Scenario) -> np.ndarray:
    """s_sen = sqrt(P_sen / N_tx) 1: (N_tx,) so ||s_sen||^2 = P_sen and s_ref = sqrt(P_sen) c."""
    return memo(sc, 'sensing_vector', lambda: np.full(sc.n_tx, np.sqrt(sc.p_sen / sc.n_tx), dtype=complex))


def echo_indices(sc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per receive pulse l: transmit pulse (l - l0) mod L, whether the echo exists, steering state.

    Returns (tx_pulse, echo_valid, state_pulse), each (L,). echo_valid is all True for
    'cyclic' (signals before the CPI are its cyclic extension) and l >= l0 for 'zero'.
    state_pulse is l ('rx', the paper) or the transmit pulse ('tx').
    """

    def make():
        L, l0 = sc.n_pulses, sc.true_bin[0]
        pulses = np.arange(L)
        tx_pulse = (pulses - l0) % L
        valid = np.ones(L, bool) if sc.signals_before_cpi == 'cyclic' else pulses >= l0
        state = pulses if sc.echo_tx_state == 'rx' else tx_pulse
        return tx_pulse, valid, state

    return memo(sc, 'echo_indices', make)


def eve_echo_scale(sc: Scenario) -> np.ndarray:
    """e^{j2pi f_D l T} per receive pulse, 0 where the echo does not exist (Eve's unit-gain echo)."""
    return memo(sc, 'eve_echo_scale', lambda: _doppler_phase(sc) * echo_indices(sc)[1])


def _doppler_phase(sc: Scenario) -> np.ndarray:
    """exp(j 2pi f_D l T_r) of the target's Doppler, (L,)."""
    return memo(sc, 'doppler_phase', lambda: np.exp(2j * np.pi * sc.true_bin[1] * np.arange(sc.n_pulses) * sc.pri_s))


def bs_echo_scale(sc: Scenario) -> np.ndarray:
    """alpha e^{j2pi f_D l T} sqrt(N_rx) per receive pulse, 0 where the echo does not exist."""
    return memo(
        sc,
        'bs_echo_scale',
        lambda: ch.bs_round_trip_gain(sc) * np.sqrt(sc.n_rx) * _doppler_phase(sc) * echo_indices(sc)[1],
    )


@dataclass(frozen=True)
class ObservationModel:
    """Coefficients of one scalar observation r[l] (leading axes batch: candidates, Eve points).

    code_echo : (..., L)     coefficient of c[(l - l0) mod L] (0 where the echo does not exist)
    code_direct : (..., L)   coefficient of c[l] (BS residual SI; 0 for Eve)
    sym_echo : (..., K, L)   coefficient of s_k[(l - l0) mod L]
    sym_direct : (..., K, L) coefficient of s_k[l] (BS residual SI)
    ul : (..., J, L)         coefficient of x_ul,j[l]
    noise_power : float or (..., L)   noise variance of r[l] (every pulse, or per pulse)
    observer_gain : (N_E,) or None
        Several observers that see the same echo up to a complex gain (Eve at each grid point:
        h_tar,E(p_E)). Then code_echo / sym_echo are for unit gain (no N_E axis) and the batch
        gains a trailing N_E axis; ul carries the N_E axis itself. Direct terms must be None.
    """

    code_echo: np.ndarray
    code_direct: np.ndarray | None
    sym_echo: np.ndarray
    sym_direct: np.ndarray | None
    ul: np.ndarray
    noise_power: float | np.ndarray
    observer_gain: np.ndarray | None = None


@dataclass(frozen=True)
class PulseChannels:
    """Position-dependent per-pulse vectors of a trajectory (leading axes batch candidates).

    a_t_h : (..., L, N_tx)     a_t^H(P_t[l]) toward the target
    si : (..., L, N_tx)        u_BS[l]^H H_SI(P_t[l], P_r[l]), the combined residual SI row
    ul_bs : (..., L, K_ul)     sqrt(p_j) u_BS[l]^H h_ul,j(P_r[l])
    dl_h : (..., L, K_dl, N_tx) h_dl,k^H(P_t[l])
    Changing one antenna at one pulse changes only that pulse's entries (the optimiser's
    incremental candidate evaluation relies on this).
    """

    a_t_h: np.ndarray
    si: np.ndarray
    ul_bs: np.ndarray
    dl_h: np.ndarray


def pulse_channels(p_tx: np.ndarray, p_rx: np.ndarray, sc: Scenario) -> PulseChannels:
    """Per-pulse channel vectors of (..., N_tx, 3) / (..., N_rx, 3) positions (any leading axes)."""
    u = ch.unit_vector(sc.target_m)
    a_t_h = np.conj(ch.steering(p_tx, u, sc.wavelength_m))
    comb_h = np.conj(ch.steering(p_rx, u, sc.wavelength_m)) / np.sqrt(sc.n_rx)  # u_BS^H, ||a_r|| = sqrt(N_rx)
    si = np.einsum('...i,...in->...n', comb_h, ch.si_channel(p_tx, p_rx, sc))
    ul_bs = np.sqrt(sc.ul_power) * np.einsum('...i,...ji->...j', comb_h, ch.ul_channels(p_rx, sc))
    return PulseChannels(a_t_h, si, ul_bs, np.conj(ch.dl_channels(p_tx, sc)))


def bs_model(pc: PulseChannels, w: np.ndarray, sc: Scenario) -> ObservationModel:
    """BS observation after the combiner u[l] = a_r / ||a_r|| from per-pulse channels.

    pc : PulseChannels with batch shape (...); w : (..., N_tx, K_dl) (broadcasts).
    """
    _, _, state = echo_indices(sc)
    a_t_h = pc.a_t_h[..., state, :]  # echo steering state per receive pulse
    # echo: alpha e^{j2pi f_D l T} (u^H a_r) a_t^H x[l - l0], u^H a_r = ||a_r|| = sqrt(N_rx)
    scale = bs_echo_scale(sc)
    s_sen = sensing_vector(sc)
    code_echo = scale * (a_t_h @ s_sen)
    sym_echo = np.swapaxes(scale[:, None] * matmul(a_t_h, w), -1, -2)
    return ObservationModel(
        code_echo,
        pc.si @ s_sen,
        sym_echo,
        np.swapaxes(matmul(pc.si, w), -1, -2),
        np.swapaxes(pc.ul_bs, -1, -2),
        sc.noise_power,
    )


@dataclass(frozen=True)
class EveChannels:
    """Eve-location-dependent scalars: h_tar,E(p_E) (N_E,) and sqrt(p_j) h_jE(p_E) (N_E, K_ul)."""

    target: np.ndarray
    ul: np.ndarray


def eve_channels(eve_m: np.ndarray, sc: Scenario) -> EveChannels:
    h_je = ch.point_gain(sc.ul_users_m[None, :, :], eve_m[:, None, :], sc)
    return EveChannels(ch.target_to_eve_gain(eve_m, sc), np.sqrt(sc.ul_power) * h_je)


def eve_model(pc: PulseChannels, w: np.ndarray, eve: EveChannels, sc: Scenario) -> ObservationModel:
    """Eve's scalar observation at each location (batch shape (..., N_E) via observer_gain).

    Eve sees the echo through h_tar,E(p_E) a_t^H(P_t) x[l - l0] plus the UL users; nothing of
    the Rx array.
    """
    _, _, state = echo_indices(sc)
    a_t_h = pc.a_t_h[..., state, :]
    base = eve_echo_scale(sc)  # (L,)
    g_code = base * (a_t_h @ sensing_vector(sc))  # (..., L)
    g_sym = np.swapaxes(base[:, None] * matmul(a_t_h, w), -1, -2)  # (..., K, L)
    ul = np.broadcast_to(eve.ul[..., None], eve.ul.shape + (sc.n_pulses,))  # (N_E, J, L)
    return ObservationModel(g_code, None, g_sym, None, ul, sc.noise_power, observer_gain=eve.target)


def bs_observation(w: np.ndarray, p_tx: np.ndarray, p_rx: np.ndarray, sc: Scenario) -> ObservationModel:
    """BS observation model of a trajectory: w (..., N_tx, K); p_tx (..., L, N_tx, 3); p_rx (..., L, N_rx, 3)."""
    return bs_model(pulse_channels(p_tx, p_rx, sc), w, sc)


def eve_observation(w: np.ndarray, p_tx: np.ndarray, eve_m: np.ndarray, sc: Scenario) -> ObservationModel:
    """Eve's observation model at eve_m (N_E, 3): batch shape (..., N_E). The Rx array plays no part."""
    u = ch.unit_vector(sc.target_m)
    a_t_h = np.conj(ch.steering(p_tx, u, sc.wavelength_m))
    pc = PulseChannels(
        a_t_h,
        np.zeros_like(a_t_h),
        np.zeros(a_t_h.shape[:-1] + (sc.k_ul,)),
        np.zeros(a_t_h.shape[:-1] + (sc.k_dl, sc.n_tx)),
    )
    return eve_model(pc, w, eve_channels(eve_m, sc), sc)


# ----------------------------------------------------------------------------- synthesis
def qpsk(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """i.i.d. unit-power QPSK symbols."""
    bits = rng.integers(0, 2, size=shape + (2,))
    return ((2 * bits[..., 0] - 1) + 1j * (2 * bits[..., 1] - 1)) / np.sqrt(2)


def complex_normal(rng: np.random.Generator, shape: tuple[int, ...], power: float) -> np.ndarray:
    """CN(0, power) samples."""
    return np.sqrt(power / 2) * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))


@dataclass(frozen=True)
class CpiSignals:
    """One CPI's synthesised signals; leading axis T = realisations.

    x : (T, L, N_tx)        transmitted x[l]
    s_dl : (T, L, K_dl)     DL symbols;   x_ul : (T, L, K_ul) UL symbols
    y_bs : (T, L, N_rx)     BS received vector y[l]
    y_bs_comb : (T, L)      after the target-matched combiner u_BS[l]^H y[l]
    z_eve : (T, N_E, L)     Eve's observations at each requested location
    y_ue : (T, L, K_dl)     each DL user's received y_k[l]
    """

    x: np.ndarray
    s_dl: np.ndarray
    x_ul: np.ndarray
    y_bs: np.ndarray
    y_bs_comb: np.ndarray
    z_eve: np.ndarray
    y_ue: np.ndarray


def transmit(w: np.ndarray, code: np.ndarray, s_dl: np.ndarray, sc: Scenario) -> np.ndarray:
    """x[l] = W s[l] + s_sen c[l]: s_dl (..., L, K_dl) -> (..., L, N_tx)."""
    return s_dl @ w.T + code[:, None] * sensing_vector(sc)


def propagate(
    x: np.ndarray,
    x_ul: np.ndarray,
    p_tx: np.ndarray,
    p_rx: np.ndarray,
    sc: Scenario,
    eve_m: np.ndarray,
    rng: np.random.Generator | None,
) -> tuple[np.ndarray, ...]:
    """Channel: transmitted x (T, L, N_tx) and UL symbols (T, L, K_ul) -> every receiver's samples.

    p_tx : (L, N_tx, 3); p_rx : (L, N_rx, 3); eve_m : (N_E, 3). rng draws the noise in the order
    BS, Eve, UE; None gives the noise-free signals. Returns (y_bs, y_bs_comb, z_eve, y_ue) as in
    `CpiSignals`.
    """
    u = ch.unit_vector(sc.target_m)
    tx_pulse, valid, state = echo_indices(sc)
    x_echo = x[:, tx_pulse, :] * valid[:, None]  # x[l - l0]
    a_t = ch.steering(p_tx, u, sc.wavelength_m)  # (L, N_tx)
    a_r = ch.steering(p_rx, u, sc.wavelength_m)  # (L, N_rx)
    delayed_tx = np.einsum('ln,tln->tl', np.conj(a_t[state]), x_echo)  # a_t^H(P_t) x[l - l0]
    dop = _doppler_phase(sc)
    ul_amp = np.sqrt(sc.ul_power)
    h_ul = ch.ul_channels(p_rx, sc)  # (L, J, N_rx)
    y_bs = (
        np.einsum('lji,tlj->tli', h_ul, ul_amp * x_ul)
        + ch.bs_round_trip_gain(sc) * (dop * delayed_tx)[..., None] * a_r
        + np.einsum('lin,tln->tli', ch.si_channel(p_tx, p_rx, sc), x)
    )
    h_te = ch.target_to_eve_gain(eve_m, sc)  # (N_E,)
    h_je = ch.point_gain(sc.ul_users_m[None, :, :], eve_m[:, None, :], sc)  # (N_E, J)
    z_eve = h_te[None, :, None] * (dop * delayed_tx)[:, None, :] + np.einsum('ej,tlj->tel', h_je * ul_amp, x_ul)
    h_dl = ch.dl_channels(p_tx, sc)  # (L, K, N_tx)
    h_jk = ch.point_gain(sc.ul_users_m[None, :, :], sc.dl_users_m[:, None, :], sc)  # (K, J)
    y_ue = np.einsum('lkn,tln->tlk', np.conj(h_dl), x) + np.einsum('kj,tlj->tlk', h_jk * ul_amp, x_ul)
    if rng is not None:
        y_bs = y_bs + complex_normal(rng, y_bs.shape, sc.noise_power)
        z_eve = z_eve + complex_normal(rng, z_eve.shape, sc.noise_power)
        y_ue = y_ue + complex_normal(rng, y_ue.shape, sc.noise_power)
    y_bs_comb = np.einsum('li,tli->tl', np.conj(a_r) / np.sqrt(sc.n_rx), y_bs)
    return y_bs, y_bs_comb, z_eve, y_ue


def synthesize_cpi(
    w: np.ndarray,
    p_tx: np.ndarray,
    p_rx: np.ndarray,
    code: np.ndarray,
    sc: Scenario,
    eve_m: np.ndarray,
    rng: np.random.Generator,
    n_real: int = 1,
    noise: bool = True,
) -> CpiSignals:
    """Draw `n_real` realisations of one CPI from the full per-pulse model (fresh symbols and noise).

    w : (N_tx, K_dl); p_tx : (L, N_tx, 3); p_rx : (L, N_rx, 3); code : (L,); eve_m : (N_E, 3).
    Draw order (for reproducibility): DL symbols, UL symbols, then the noise of `propagate`.
    """
    s_dl = qpsk(rng, (n_real, sc.n_pulses, sc.k_dl))
    x_ul = qpsk(rng, (n_real, sc.n_pulses, sc.k_ul))
    x = transmit(w, code, s_dl, sc)
    y_bs, y_bs_comb, z_eve, y_ue = propagate(x, x_ul, p_tx, p_rx, sc, eve_m, rng if noise else None)
    return CpiSignals(x, s_dl, x_ul, y_bs, y_bs_comb, z_eve, y_ue)


def eve_reference(
    x: np.ndarray, p_tx: np.ndarray, eve_m: np.ndarray, sc: Scenario, rng: np.random.Generator | None = None
) -> np.ndarray:
    """A reference-channel Eve's direct-path samples r_E[l] = g_BE a_t^H(P_t[l]; u_E) x[l] + n_ref[l]
    (docs/model.md §9).

    u_E is the unit vector from the BS origin toward Eve, a_t the far-field steering of the
    transmit array in the antenna state of pulse l (the direct path has no delay), g_BE the
    point-to-point gain over ||p_E|| and n_ref ~ CN(0, sigma^2), drawn from ``rng`` (None: the
    noise-free samples).

    Parameters
    ----------
    x : (..., L, N_tx) complex      transmitted x[l], sqrt(W)
    p_tx : (L, N_tx, 3)             transmit antenna positions per pulse [m]
    eve_m : (..., 3)                Eve's positions [m]; their leading axes broadcast against x's
                                    (x[:, None] with eve_m (N_E, 3) gives every grid point per
                                    realisation, x (T, ...) with eve_m (T, 3) one point per realisation)

    Returns
    -------
    (broadcast leading axes..., L) complex, sqrt(W)
    """
    eve_m = np.asarray(eve_m, dtype=float)
    d_be = np.sqrt(np.sum(eve_m**2, axis=-1))  # ||p_E|| (...,)
    u_e = eve_m / d_be[..., None]
    # a_t^H(P_t[l]; u_E) = exp(+j 2pi/lambda u_E^T p_t,n[l]); one GEMM for every pulse, antenna, point
    phase = p_tx.reshape(-1, 3) @ u_e.reshape(-1, 3).T  # (L N_tx, P)
    a_t_h = np.exp((2j * np.pi / sc.wavelength_m) * phase).T.reshape(u_e.shape[:-1] + p_tx.shape[:2])
    g_be = np.sqrt(sc.beta0) * d_be ** (-sc.path_loss_exponent / 2) * np.exp(-2j * np.pi * d_be / sc.wavelength_m)
    r = g_be[..., None] * np.sum(a_t_h * x, axis=-1)
    if rng is not None:
        r = r + complex_normal(rng, r.shape, sc.noise_power)
    return r

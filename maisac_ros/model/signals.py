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
from maisac_ros.model.channels import memo

__all__ = [
    'CpiSignals',
    'EchoPath',
    'EveChannels',
    'Links',
    'ObservationModel',
    'PulseChannels',
    'bs_echo_scale',
    'bs_model',
    'bs_observation',
    'complex_normal',
    'design_links',
    'doppler_phase',
    'echo_indices',
    'eve_channels',
    'eve_echo_scale',
    'eve_model',
    'eve_observation',
    'eve_reference',
    'lag_indices',
    'memo',
    'probing_code',
    'propagate',
    'propagate_links',
    'pulse_channels',
    'qpsk',
    'sensing_vector',
    'synthesize_cpi',
    'transmit',
]


def probing_code(sc: Scenario) -> np.ndarray:
    """c[l] = exp(j U[0, 2pi)) from default_rng(code_seed): (L,) unit-modulus, known to BS and Eve."""
    rng = np.random.default_rng(sc.code_seed)
    return np.exp(2j * np.pi * rng.uniform(0.0, 1.0, sc.n_pulses))


def sensing_vector(sc: Scenario) -> np.ndarray:
    """s_sen = sqrt(P_sen / N_tx) 1: (N_tx,) so ||s_sen||^2 = P_sen and s_ref = sqrt(P_sen) c."""
    return memo(sc, 'sensing_vector', lambda: np.full(sc.n_tx, np.sqrt(sc.p_sen / sc.n_tx), dtype=complex))


def lag_indices(sc: Scenario, lag: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per receive pulse l of an echo with pulse lag `lag`: transmit pulse (l - lag) mod L, whether the
    echo exists, steering state.

    Returns (tx_pulse, echo_valid, state_pulse), each (L,). echo_valid is all True for
    'cyclic' (signals before the CPI are its cyclic extension) and l >= lag for 'zero'.
    state_pulse is l ('rx', the paper) or the transmit pulse ('tx').
    """
    L = sc.n_pulses
    pulses = np.arange(L)
    tx_pulse = (pulses - lag) % L
    valid = np.ones(L, bool) if sc.signals_before_cpi == 'cyclic' else pulses >= lag
    state = pulses if sc.echo_tx_state == 'rx' else tx_pulse
    return tx_pulse, valid, state


def echo_indices(sc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`lag_indices` of the target's echo (lag l0 of the true bin)."""
    return memo(sc, 'echo_indices', lambda: lag_indices(sc, sc.true_bin[0]))


def eve_echo_scale(sc: Scenario) -> np.ndarray:
    """e^{j2pi f_D l T} per receive pulse, 0 where the echo does not exist (Eve's unit-gain echo)."""
    return memo(sc, 'eve_echo_scale', lambda: doppler_phase(sc) * echo_indices(sc)[1])


def doppler_phase(sc: Scenario) -> np.ndarray:
    """exp(j 2pi f_D l T_r) of the target's Doppler, (L,)."""
    return memo(sc, 'doppler_phase', lambda: np.exp(2j * np.pi * sc.true_bin[1] * np.arange(sc.n_pulses) * sc.pri_s))


def bs_echo_scale(sc: Scenario) -> np.ndarray:
    """alpha e^{j2pi f_D l T} sqrt(N_rx) per receive pulse, 0 where the echo does not exist."""
    return memo(
        sc,
        'bs_echo_scale',
        lambda: ch.bs_round_trip_gain(sc) * np.sqrt(sc.n_rx) * doppler_phase(sc) * echo_indices(sc)[1],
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
    u, k0 = ch.target_direction(sc), ch.wavenumber(sc.wavelength_m)
    a_t_h = ch.steering_h(p_tx, u, k0)
    comb_h = ch.steering_h(p_rx, u, k0) / np.sqrt(sc.n_rx)  # u_BS^H, ||a_r|| = sqrt(N_rx)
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
    """The design model's Eve channels at points eve_m (N_E, 3)."""
    return EveChannels(ch.target_to_eve_gain(eve_m, sc), np.sqrt(sc.ul_power) * ch.ul_to_eve_gains(eve_m, sc))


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
    a_t_h = ch.steering_h(p_tx, ch.target_direction(sc), ch.wavenumber(sc.wavelength_m))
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


@dataclass(frozen=True)
class EchoPath:
    """One reflection as the arrays and Eve see it: the target, or a static scatterer (the world's clutter).

    Arrays may carry leading trial axes ``T`` (every trial its own world); without them they are
    shared by every realisation.

    a_t : ([T,] L, N_tx)      a_t(P_t[l]) toward the reflector at every pulse of the Tx trajectory
    a_r : ([T,] L, N_rx)      a_r(P_r[l]) likewise
    bs_gain : complex         the BS round trip (alpha for the target)
    eve_gain : ([T,] N_E)     BS -> reflector -> Eve at each of her points (h_tar,E for the target)
    bs_lag : int              pulse lag of the echo at the BS (l0 for the target)
    eve_lag : ([T,] N_E) int or None   pulse lag at each Eve point, shaped as eve_gain (None: bs_lag)
    doppler : bool            the target's Doppler (True) or none (a static scatterer)
    amplitude : ([T,] L) or None   a multiplier of the whole reflection per pulse (Swerling), None = 1
    bs_error : ([T,] N_rx, N_tx) or None    added to the round-trip matrix bs_gain a_r a_t^H (CSI error)
    eve_error : ([T,] N_E, N_tx) or None    added to Eve's echo row eve_gain a_t^H (CSI error)
    """

    a_t: np.ndarray
    a_r: np.ndarray
    bs_gain: complex
    eve_gain: np.ndarray
    bs_lag: int
    eve_lag: np.ndarray | None = None
    doppler: bool = True
    amplitude: np.ndarray | None = None
    bs_error: np.ndarray | None = None
    eve_error: np.ndarray | None = None


@dataclass(frozen=True)
class Links:
    """The channels one CPI's signals go through - the design model's (`design_links`: what the BS
    believes) or the world's (`model.world`: the same kernels fed with the world's inputs).

    Leading trial axes ``T`` optional on every array, as in `EchoPath`.

    echoes : tuple[EchoPath, ...]   the target's echo first, then any clutter
    h_ul : ([T,] L, K_ul, N_rx)      UL array channels h_ul,j(P_r[l])
    h_si : ([T,] L, N_rx, N_tx)      residual SI H_SI(P_t[l], P_r[l])
    h_dl : ([T,] L, K_dl, N_tx)      DL array channels h_dl,k(P_t[l])
    h_jk : ([T,] K_dl, K_ul)         UL user j -> DL user k
    h_je : ([T,] N_E, K_ul)          UL user j -> Eve at each point
    combiner_h : (L, N_rx)           the BS's target-matched combiner u_BS[l]^H = a_r^H / sqrt(N_rx) at
                                     its designed positions toward the believed target (its processing,
                                     not a channel: the same in the world)
    """

    echoes: tuple[EchoPath, ...]
    h_ul: np.ndarray
    h_si: np.ndarray
    h_dl: np.ndarray
    h_jk: np.ndarray
    h_je: np.ndarray
    combiner_h: np.ndarray


def design_links(p_tx: np.ndarray, p_rx: np.ndarray, sc: Scenario, eve_m: np.ndarray) -> Links:
    """The design model's channels of a trajectory (the paper's ideal world): p_tx (L, N_tx, 3),
    p_rx (L, N_rx, 3), eve_m (N_E, 3) [m]."""
    u = ch.target_direction(sc)
    a_t = ch.steering(p_tx, u, sc.wavelength_m)  # (L, N_tx)
    a_r = ch.steering(p_rx, u, sc.wavelength_m)  # (L, N_rx)
    target = EchoPath(a_t, a_r, ch.bs_round_trip_gain(sc), ch.target_to_eve_gain(eve_m, sc), sc.true_bin[0])
    return Links(
        echoes=(target,),
        h_ul=ch.ul_channels(p_rx, sc),
        h_si=ch.si_channel(p_tx, p_rx, sc),
        h_dl=ch.dl_channels(p_tx, sc),
        h_jk=ch.ul_to_dl_user_gains(sc),
        h_je=ch.ul_to_eve_gains(eve_m, sc),
        combiner_h=np.conj(a_r) / np.sqrt(sc.n_rx),
    )


def _per_trial(spec: str, array: np.ndarray, shared_ndim: int) -> str:
    """einsum subscripts of an operand with a leading trial axis 't' when it has one."""
    return spec if array.ndim == shared_ndim else 't' + spec


def _delayed_tx(x: np.ndarray, a_t: np.ndarray, lag: int, sc: Scenario) -> np.ndarray:
    """a_t^H(P_t[state]) x[l - lag] per receive pulse: x (T, L, N_tx), a_t ([T,] L, N_tx) -> (T, L)
    (0 where the echo does not exist), with the state of docs/model.md §4."""
    tx_pulse, valid, state = echo_indices(sc) if lag == sc.true_bin[0] else lag_indices(sc, lag)
    x_echo = x[:, tx_pulse, :] * valid[:, None]  # x[l - lag]
    return np.einsum(_per_trial('ln,tln->tl', a_t, 2), np.conj(a_t[..., state, :]), x_echo)


def _echo_error(error: np.ndarray, x: np.ndarray, lag: int, spec: str, sc: Scenario) -> np.ndarray:
    """E x[l - lag] of an additive error matrix E ([T,] A, N_tx): -> (T, L, A) with spec 'an,tln->tla'
    (BS) or (T, A, L) with 'an,tln->tal' (Eve)."""
    tx_pulse, valid, _ = lag_indices(sc, lag)
    return np.einsum(_per_trial(spec, error, 2), error, x[:, tx_pulse, :] * valid[:, None])


def _eve_echo(path: EchoPath, x: np.ndarray, dd: np.ndarray, sc: Scenario) -> np.ndarray:
    """Eve's samples of one echo at each point, (T, N_E, L); dd (T, L) its scaled BS-lag factor."""
    if path.eve_lag is None:
        return path.eve_gain[..., None] * dd[:, None, :]
    lags, which = np.unique(path.eve_lag, return_inverse=True)
    which = which.reshape(np.shape(path.eve_lag))
    per_lag = np.stack([_delayed_tx(x, path.a_t, int(lag), sc) for lag in lags], axis=1)  # (T, n_lags, L)
    if path.amplitude is not None:
        per_lag = per_lag * path.amplitude[..., None, :]
    if path.doppler:
        per_lag = doppler_phase(sc) * per_lag
    # each point's lag: shared points (N_E,), or one set per trial (T, N_E)
    at_points = per_lag[:, which, :] if which.ndim == 1 else per_lag[np.arange(x.shape[0])[:, None], which, :]
    return path.eve_gain[..., None] * at_points


def propagate_links(
    x: np.ndarray, x_ul: np.ndarray, links: Links, sc: Scenario, rng: np.random.Generator | None
) -> tuple[np.ndarray, ...]:
    """Channel: transmitted x (T, L, N_tx) and UL symbols (T, L, K_ul) through `links` -> every
    receiver's samples.

    rng draws the noise in the order BS, Eve, UE; None gives the noise-free signals. Returns
    (y_bs, y_bs_comb, z_eve, y_ue) as in `CpiSignals`.
    """
    dop = doppler_phase(sc)
    ul_amp = np.sqrt(sc.ul_power)
    bs_echo, eve_echo = None, None
    for path in links.echoes:
        dd = _delayed_tx(x, path.a_t, path.bs_lag, sc)  # a_t^H(P_t) x[l - lag]
        if path.amplitude is not None:
            dd = path.amplitude * dd
        if path.doppler:
            dd = dop * dd
        bs = path.bs_gain * dd[..., None] * path.a_r
        eve = _eve_echo(path, x, dd, sc)
        if path.bs_error is not None or path.eve_error is not None:
            scale = np.ones(sc.n_pulses) if path.amplitude is None else path.amplitude
            scale = dop * scale if path.doppler else scale
            if path.bs_error is not None:
                bs = bs + scale[..., :, None] * _echo_error(path.bs_error, x, path.bs_lag, 'an,tln->tla', sc)
            if path.eve_error is not None:  # the target's: the same lag at every Eve point
                eve = eve + scale[..., None, :] * _echo_error(path.eve_error, x, path.bs_lag, 'an,tln->tal', sc)
        bs_echo = bs if bs_echo is None else bs_echo + bs
        eve_echo = eve if eve_echo is None else eve_echo + eve
    y_bs = (
        np.einsum(_per_trial('lji,tlj->tli', links.h_ul, 3), links.h_ul, ul_amp * x_ul)
        + bs_echo
        + np.einsum(_per_trial('lin,tln->tli', links.h_si, 3), links.h_si, x)
    )
    z_eve = eve_echo + np.einsum(_per_trial('ej,tlj->tel', links.h_je, 2), links.h_je * ul_amp, x_ul)
    y_ue = np.einsum(_per_trial('lkn,tln->tlk', links.h_dl, 3), np.conj(links.h_dl), x) + np.einsum(
        _per_trial('kj,tlj->tlk', links.h_jk, 2), links.h_jk * ul_amp, x_ul
    )
    if rng is not None:
        y_bs = y_bs + complex_normal(rng, y_bs.shape, sc.noise_power)
        z_eve = z_eve + complex_normal(rng, z_eve.shape, sc.noise_power)
        y_ue = y_ue + complex_normal(rng, y_ue.shape, sc.noise_power)
    y_bs_comb = np.einsum('li,tli->tl', links.combiner_h, y_bs)
    return y_bs, y_bs_comb, z_eve, y_ue


def propagate(
    x: np.ndarray,
    x_ul: np.ndarray,
    p_tx: np.ndarray,
    p_rx: np.ndarray,
    sc: Scenario,
    eve_m: np.ndarray,
    rng: np.random.Generator | None,
) -> tuple[np.ndarray, ...]:
    """`propagate_links` through the design model's channels (`design_links`) of a trajectory.

    x (T, L, N_tx); x_ul (T, L, K_ul); p_tx : (L, N_tx, 3); p_rx : (L, N_rx, 3); eve_m : (N_E, 3).
    """
    return propagate_links(x, x_ul, design_links(p_tx, p_rx, sc, eve_m), sc, rng)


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
    links: Links | None = None,
) -> CpiSignals:
    """Draw `n_real` realisations of one CPI from the full per-pulse model (fresh symbols and noise).

    w : (N_tx, K_dl); p_tx : (L, N_tx, 3); p_rx : (L, N_rx, 3); code : (L,); eve_m : (N_E, 3).
    links : the channels to use (the world's, `model.world`; their trial axis, if any, of length
    n_real); None = the design model's of (p_tx, p_rx, eve_m).
    Draw order (for reproducibility): DL symbols, UL symbols, then the noise of `propagate`.
    """
    s_dl = qpsk(rng, (n_real, sc.n_pulses, sc.k_dl))
    x_ul = qpsk(rng, (n_real, sc.n_pulses, sc.k_ul))
    x = transmit(w, code, s_dl, sc)
    links = design_links(p_tx, p_rx, sc, eve_m) if links is None else links
    y_bs, y_bs_comb, z_eve, y_ue = propagate_links(x, x_ul, links, sc, rng if noise else None)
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
    p_tx : ([T,] L, N_tx, 3)        transmit antenna positions per pulse [m]; with a leading trial
                                    axis (the world's per-trial positions) it broadcasts like x's
    eve_m : (..., 3)                Eve's positions [m]; their leading axes broadcast against x's
                                    (x[:, None] with eve_m (N_E, 3) gives every grid point per
                                    realisation, x (T, ...) with eve_m (T, 3) one point per realisation)

    Returns
    -------
    (broadcast leading axes..., L) complex, sqrt(W)
    """
    eve_m = np.asarray(eve_m, dtype=float)
    d_be = ch.range_from_origin(eve_m)  # ||p_E|| (...,)
    u_e = eve_m / d_be[..., None]
    a_t_h = ch.direct_steering_h(p_tx, u_e, ch.wavenumber(sc.wavelength_m))
    r = ch.gain_at_distance(d_be, sc)[..., None] * np.sum(a_t_h * x, axis=-1)
    if rng is not None:
        r = r + complex_normal(rng, r.shape, sc.noise_power)
    return r

"""Delay-Doppler matched filtering (paper §III, docs/model.md §5).

A(l_tau, f) = sum_l r[l] exp(-j 2pi f l T_r) conj(s_ref[l - l_tau]),  D = |A|^2,
with s_ref = ||s_sen|| c and s_ref before the CPI its cyclic extension (or zero). (The BS's
trajectory-aware receiver is this statistic of a per-pulse reweighted observation: `bs_receiver`.)

* `dd_map` forms D from sampled observations (BS after combining, Eve) - what nodes and the
  Monte-Carlo evaluation call.
* `dd_map_with_reference` forms D with an arbitrary per-pulse reference in place of s_ref (the
  reference-channel Eve of docs/model.md §9 correlates with her direct-path samples r_E[l]).
* `expected_map` is the closed form E{D} from an `ObservationModel`, vectorised over any
  leading axes (Eve grid points, candidate designs).
* `region_masks` gives the guard / ring / remainder partition around a bin, clipped at the edge.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from maisac_ros.config import Scenario
from maisac_ros.model.arrays import abs2
from maisac_ros.model.signals import ObservationModel

__all__ = [
    'DDKernel',
    'RegionMasks',
    'SampledMapReference',
    'SharedEchoMaps',
    'dd_map',
    'dd_map_with_reference',
    'expected_map',
    'expected_map_parts',
    'region_masks',
]


def _reference_matrix(code: np.ndarray, sc: Scenario) -> np.ndarray:
    """phi[tau, f, l] = exp(-j2pi f l T) conj(c[l - tau]) (0 before the CPI in 'zero' mode)."""
    L = sc.n_pulses
    pulses = np.arange(L)
    shifted = np.stack([np.roll(code, int(tau)) for tau in sc.delay_bins])  # c[(l - tau) mod L]
    if sc.signals_before_cpi == 'zero':
        shifted = shifted * (pulses[None, :] >= sc.delay_bins[:, None])
    doppler = np.exp(-2j * np.pi * np.outer(sc.doppler_bins_hz, pulses) * sc.pri_s)  # (F, L)
    return np.conj(shifted)[:, None, :] * doppler[None, :, :]


def _reference_power(sc: Scenario) -> np.ndarray:
    """|phi[tau, l]|^2 as (L, D): exactly 1, or 0 before the CPI in 'zero' mode (|c| = 1)."""
    pulses = np.arange(sc.n_pulses)[:, None]
    if sc.signals_before_cpi == 'zero':
        return (pulses >= sc.delay_bins[None, :]).astype(float)
    return np.ones((sc.n_pulses, sc.delay_bins.size))


def dd_map(samples: np.ndarray, code: np.ndarray, sc: Scenario) -> np.ndarray:
    """Matched-filter DD power map of sampled observations.

    Parameters
    ----------
    samples : (..., L) complex   r[l] (BS after the combiner, or Eve's z_E[l])
    code : (L,) complex          probing code c[l]; s_ref = sqrt(P_sen) c

    Returns
    -------
    (..., n_delay, n_doppler) float   D(l_tau, f), linear power
    """
    return SampledMapReference.build(code, sc).map(samples)


def dd_map_with_reference(samples: np.ndarray, reference: np.ndarray, sc: Scenario) -> np.ndarray:
    """Matched-filter DD power map with a per-pulse reference of the observer's own.

    A(l_tau, f) = sum_l r[l] exp(-j2pi f l T_r) conj(ref[l - l_tau]), ref[l - l_tau] the cyclic
    extension ref[(l - l_tau) mod L] (or 0 for l < l_tau when nothing was sent before the CPI,
    ``signals_before_cpi: zero``), as s_ref in `dd_map` (docs/model.md §4, §9).

    Parameters
    ----------
    samples : (..., L) complex     r[l], sqrt(W)
    reference : (..., L) complex   ref[l], sqrt(W); leading axes broadcast against samples'

    Returns
    -------
    (..., n_delay, n_doppler) float   D(l_tau, f), linear power [W^2]
    """
    L = sc.n_pulses
    pulses = np.arange(L)
    lagged = (pulses[None, :] - sc.delay_bins[:, None]) % L  # (D, L): (l - l_tau) mod L
    shifted = np.asarray(reference)[..., lagged]  # (..., D, L)
    if sc.signals_before_cpi == 'zero':
        shifted = shifted * (pulses[None, :] >= sc.delay_bins[:, None])
    doppler = np.exp(-2j * np.pi * np.outer(pulses, sc.doppler_bins_hz) * sc.pri_s)  # (L, F)
    stat = (np.asarray(samples)[..., None, :] * np.conj(shifted)) @ doppler  # (..., D, F)
    return abs2(stat)


@dataclass(frozen=True)
class SampledMapReference:
    """The reference of `dd_map` for one code and grid, built once: a receiver that sees many
    CPIs with the same code (one design) pays one matrix product per map."""

    phi: np.ndarray  # (L, D*F)   sqrt(P_sen) exp(-j2pi f l T) conj(c[l - tau])
    shape: tuple[int, int]  # (D, F)

    @classmethod
    def build(cls, code: np.ndarray, sc: Scenario, pulse_weights: np.ndarray | None = None) -> SampledMapReference:
        """pulse_weights : (L,) complex or None   v[l] multiplying sample l before the correlation
        (the BS's trajectory-aware receiver, `bs_receiver`); None = 1 (the paper's matched filter)."""
        phi = _reference_matrix(code, sc)  # (D, F, L)
        n_d, n_f, L = phi.shape
        flat = np.sqrt(sc.p_sen) * phi.reshape(n_d * n_f, L).T
        if pulse_weights is not None:
            flat = np.asarray(pulse_weights)[:, None] * flat
        return cls(phi=flat, shape=(n_d, n_f))

    def map(self, samples: np.ndarray) -> np.ndarray:
        """(..., L) complex samples -> (..., D, F) linear power, as `dd_map`."""
        stat = np.asarray(samples) @ self.phi
        return (np.abs(stat) ** 2).reshape(*stat.shape[:-1], *self.shape)


@dataclass(frozen=True)
class DDKernel:
    """Code- and grid-dependent matrices of the closed-form maps (built once per code)."""

    code: np.ndarray
    phi: np.ndarray  # (L, D*F)   exp(-j2pi f l T) conj(c[l - tau])
    ref_power: np.ndarray  # (L, D)     |phi|^2 (1, or 0 before the CPI in 'zero' mode)
    cross: np.ndarray  # (L, D*F)   phi[(n + l0) mod L] conj(phi[n])
    echo_code: np.ndarray  # (L,)       c[(l - l0) mod L]
    shift: np.ndarray  # (L,)       (n + l0) mod L
    shape: tuple[int, int]  # (D, F)
    p_sen: float

    @classmethod
    def build(cls, code: np.ndarray, sc: Scenario) -> DDKernel:
        phi = _reference_matrix(code, sc)  # (D, F, L)
        n_d, n_f, L = phi.shape
        l0 = sc.true_bin[0]
        shift = (np.arange(L) + l0) % L
        flat = phi.reshape(n_d * n_f, L).T  # (L, D*F)
        flat = np.ascontiguousarray(flat)
        return cls(
            code=np.asarray(code),
            phi=flat,
            ref_power=_reference_power(sc),
            cross=flat[shift] * np.conj(flat),
            echo_code=np.roll(code, l0),
            shift=shift,
            shape=(n_d, n_f),
            p_sen=sc.p_sen,
        )

    @cached_property
    def uniform_reference(self) -> bool:
        """|phi|^2 is the same at every delay ('cyclic' mode): per-pulse floors are flat over the map."""
        return bool(np.all(self.ref_power == self.ref_power[:, :1]))

    @cached_property
    def ref_energy(self) -> np.ndarray:
        """(D,) sum_l |phi[tau, l]|^2 (L in 'cyclic' mode)."""
        return self.ref_power.sum(axis=0)


@dataclass(frozen=True)
class SharedEchoMaps:
    """Expected maps of observers that see one echo up to a gain (Eve over her grid):
    map[..., r, :, :] = gain[r] * echo[..., :, :] + floor[..., r, :, None].

    echo : (..., D, F)   map of the echo for unit observer gain
    gain : (N_E,)        |h_tar,E(p_E)|^2
    floor : (..., N_E, D) UL (+ noise) power per delay; the same for every delay in 'cyclic' mode
    """

    echo: np.ndarray
    gain: np.ndarray
    floor: np.ndarray
    uniform_floor: bool = False  # floor the same at every delay (true by construction in 'cyclic' mode)

    def materialize(self) -> np.ndarray:
        """(..., N_E, D, F) maps."""
        return self.gain[:, None, None] * self.echo[..., None, :, :] + self.floor[..., :, :, None]


def expected_map_parts(model: ObservationModel, kernel: DDKernel, noise: bool = False) -> SharedEchoMaps:
    """`expected_map` of a shared-echo model (observer_gain set) without materialising every map."""
    if model.observer_gain is None or model.code_direct is not None or model.sym_direct is not None:
        raise ValueError('expected_map_parts needs a shared-echo model (observer_gain, no direct terms)')
    n_d, n_f = kernel.shape
    p = kernel.p_sen
    power = p * abs2((model.code_echo * kernel.echo_code) @ kernel.phi)
    echo_var = np.sum(abs2(model.sym_echo), axis=-2)
    echo = power.reshape(power.shape[:-1] + (n_d, n_f)) + p * (echo_var @ kernel.ref_power)[..., :, None]
    floor = np.sum(abs2(model.ul), axis=-2) @ kernel.ref_power  # (..., N_E, D)
    if noise:
        floor = floor + model.noise_power * kernel.ref_energy
    return SharedEchoMaps(echo, abs2(model.observer_gain), p * floor, uniform_floor=kernel.uniform_reference)


def expected_map(model: ObservationModel, kernel: DDKernel, noise: bool = False) -> np.ndarray:
    """Closed-form E{D(l_tau, f)} (docs/model.md §5) for every batch entry of `model`.

    |E A|^2 from the probing-code part plus the variance of the symbol, UL and (optionally)
    noise parts. A DL symbol enters both through the echo (at pulse n + l0) and the residual SI
    (at pulse n); those two contributions add coherently before their power is taken.

    Returns (..., n_delay, n_doppler) float.  `noise=False` gives the "noise-free" map of the
    optimiser (only the sigma^2 term is dropped).
    """
    if model.observer_gain is not None:
        return expected_map_parts(model, kernel, noise).materialize()
    n_d, n_f = kernel.shape
    p = kernel.p_sen
    det = model.code_echo * kernel.echo_code
    if model.code_direct is not None:
        det = det + model.code_direct * kernel.code
    power = p * abs2(det @ kernel.phi)  # (..., D*F)
    # per-pulse variance carried by each reference power |phi[tau, l]|^2
    var_pulse = np.sum(abs2(model.sym_echo), axis=-2) + np.sum(abs2(model.ul), axis=-2)
    if model.sym_direct is not None:
        var_pulse = var_pulse + np.sum(abs2(model.sym_direct), axis=-2)
    if noise and np.ndim(model.noise_power):  # per-pulse noise (a reweighted observation, `bs_receiver`)
        var_pulse = var_pulse + model.noise_power
    var_delay = var_pulse @ kernel.ref_power  # (..., D)
    if noise and not np.ndim(model.noise_power):
        var_delay = var_delay + model.noise_power * kernel.ref_energy
    out = power.reshape(power.shape[:-1] + (n_d, n_f)) + p * var_delay[..., :, None]
    if model.sym_direct is not None:
        # 2 Re sum_n E_k[(n + l0)] conj(S_k[n]) phi[(n + l0)] conj(phi[n])
        pair = np.sum(model.sym_echo[..., kernel.shift] * np.conj(model.sym_direct), axis=-2)  # (..., L)
        out = out + 2 * p * np.real(pair @ kernel.cross).reshape(pair.shape[:-1] + (n_d, n_f))
    return out


@dataclass(frozen=True)
class RegionMasks:
    """Boolean (n_delay, n_doppler) masks around one centre bin."""

    guard: np.ndarray
    ring: np.ndarray
    remainder: np.ndarray


def region_masks(
    center: tuple[int, int], shape: tuple[int, int], guard: tuple[int, int], ring: tuple[int, int]
) -> RegionMasks:
    """Guard |da| <= g_d, |db| <= g_f; ring inside |da| <= g_d + r_d, |db| <= g_f + r_f minus the guard;
    remainder the rest. Index distances on the grid, clipped at its edges (no wrap)."""
    da = np.abs(np.arange(shape[0]) - center[0])[:, None]
    db = np.abs(np.arange(shape[1]) - center[1])[None, :]
    in_guard = (da <= guard[0]) & (db <= guard[1])
    in_outer = (da <= guard[0] + ring[0]) & (db <= guard[1] + ring[1])
    return RegionMasks(guard=in_guard, ring=in_outer & ~in_guard, remainder=~in_outer)

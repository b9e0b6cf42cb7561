"""Sampled worlds in the design model's closed form: what a design meets when its antennas jitter and
its channels are not the ones the BS believes (docs/model.md §12).

A robust design (`optimizer.robust`, `optim.robust`) scores every candidate on S worlds drawn once
per design. Each is the world of docs/model.md §11 with two impairments - `world.position_jitter_m`
(every antenna of both arrays, every pulse: an N(0, sigma^2) offset on x and y) and
`world.csi_error` (h + eps |h| n on the DL, UL and SI channels, the BS round trip and Eve's echo
row) - drawn by the same code (`model.world.world_positions`) and in the same order as
`model.world.realise` draws them for S trials. What differs from the Monte Carlo is only what is
done with a draw: here it is written in the design model's per-pulse form (`signals.PulseChannels`),
so the closed-form expected maps and surrogates of a design *in that world* (their expectation over
the symbols and the noise, the world held fixed) follow from the usual code - and, for the gradient
method, their derivatives (`optim.smooth_surrogates.forward` takes one `WorldSamples.take(s)`).

The BS keeps processing with what it believes, as in `model.world`: its combiner u_BS[l] is
a_r / sqrt(N_rx) at the design's Rx positions, so on the world's echo it has the gain
u_BS[l]^H a_r(P_r[l] + e[l]) = sum_i exp(-j k0 u.e_i[l]) / sqrt(N_rx) (`echo_gain`, sqrt(N_rx) without
Rx jitter: it depends on the offsets alone), and its aware reference (`sensing.bs_receiver: aware`)
uses the design's Tx positions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from maisac_ros.config import Scenario, WorldConfig
from maisac_ros.model import channels as ch
from maisac_ros.model.signals import PulseChannels, complex_normal, echo_indices
from maisac_ros.model.world import IMPAIRMENT_STREAMS, world_positions

__all__ = ['WorldSamples', 'draw_world_samples', 'sampled_pulse_channels']


@dataclass(frozen=True)
class WorldSamples:
    """S sampled worlds (a leading axis S on every array; `take(s)` gives world s without it).

    tx_offset : (S, L, N_tx, 3)            world minus believed Tx positions [m] (x, y; z = 0)
    rx_offset : (S, L, N_rx, 3)            likewise for the Rx array
    echo_gain : (S, L) complex             u_BS[l]^H a_r(P_r[l] + e[l]): the BS combiner's gain on the
                                           world's echo at receive pulse l (sqrt(N_rx) without Rx jitter)
    dl_error : (S, K_dl, N_tx) or None     added to h_dl,k: eps alpha_k n (|h_dl,k| = alpha_k per element)
    ul_error : (S, K_ul, N_rx) or None     added to h_ul,j: eps alpha_j n
    si_error : (S, N_rx, N_tx) or None     added to H_SI: eps rho_SI n
    bs_echo_error : (S, N_rx, N_tx) or None   the error eps |alpha| n added to the round-trip matrix
                                           alpha a_r a_t^H, over alpha sqrt(N_rx) (the unit of
                                           `PulseChannels.bs_echo_h`)
    eve_echo_error : (S, N_E, N_tx) or None   the error eps |h_tar,E| n_r added to Eve's echo row
                                           h_tar,E a_t^H at grid point r, over h_tar,E (the unit of
                                           `PulseChannels.eve_echo_error`)

    Every n is CN(0, 1) per element, drawn once per world and held over its pulses.
    """

    tx_offset: np.ndarray
    rx_offset: np.ndarray
    echo_gain: np.ndarray
    dl_error: np.ndarray | None = None
    ul_error: np.ndarray | None = None
    si_error: np.ndarray | None = None
    bs_echo_error: np.ndarray | None = None
    eve_echo_error: np.ndarray | None = None

    @property
    def count(self) -> int:
        """S, the number of worlds."""
        return int(self.tx_offset.shape[0])

    @property
    def has_csi_error(self) -> bool:
        return self.dl_error is not None

    def with_design_model(self) -> WorldSamples:
        """These worlds after a world 0 that is the design model itself (no offsets, no errors)."""

        def first(a: np.ndarray, value: complex = 0.0) -> np.ndarray:
            return np.concatenate([np.full((1,) + a.shape[1:], value, dtype=a.dtype), a])

        rx = self.rx_offset.shape[-2]
        return WorldSamples(
            first(self.tx_offset),
            first(self.rx_offset),
            first(self.echo_gain, np.sqrt(rx)),
            *(None if a is None else first(a) for a in (self.dl_error, self.ul_error, self.si_error)),
            *(None if a is None else first(a) for a in (self.bs_echo_error, self.eve_echo_error)),
        )

    def take(self, s: int) -> WorldSamples:
        """World s alone (the arrays without the leading S axis)."""
        return WorldSamples(
            self.tx_offset[s],
            self.rx_offset[s],
            self.echo_gain[s],
            *(None if a is None else a[s] for a in (self.dl_error, self.ul_error, self.si_error)),
            *(None if a is None else a[s] for a in (self.bs_echo_error, self.eve_echo_error)),
        )


def draw_world_samples(
    sc: Scenario,
    count: int,
    position_jitter_m: float,
    csi_error: float,
    streams: Callable[[int], np.random.Generator],
) -> WorldSamples:
    """`count` worlds with this jitter and CSI error: the draws `model.world.realise` makes for `count`
    trials of such a world from the same `streams` (jitter: `world_positions`, Tx then Rx; CSI error:
    DL, UL, SI, the BS round trip, Eve's echo row at each of the scenario's grid points), as
    `WorldSamples`. A strength of 0 draws nothing (zero offsets; no CSI error)."""
    world = WorldConfig(position_jitter_m=position_jitter_m)
    zeros_tx, zeros_rx = np.zeros((sc.n_pulses, sc.n_tx, 3)), np.zeros((sc.n_pulses, sc.n_rx, 3))
    tx_offset, rx_offset = world_positions(zeros_tx, zeros_rx, world, streams, count)
    tx_offset = np.broadcast_to(tx_offset, (count,) + zeros_tx.shape).copy()
    rx_offset = np.broadcast_to(rx_offset, (count,) + zeros_rx.shape).copy()
    u = ch.target_direction(sc)
    # u_BS^H a_r(p + e) = sum_i exp(+j k0 u.p_i) exp(-j k0 u.(p_i + e_i)) / sqrt(N_rx): the offsets' alone
    echo_gain = np.sum(ch.steering(rx_offset, u, sc.wavelength_m), axis=-1) / np.sqrt(sc.n_rx)
    if not csi_error > 0:
        return WorldSamples(tx_offset, rx_offset, echo_gain)
    eps = csi_error
    rng = streams(IMPAIRMENT_STREAMS['csi_error'])
    # realise's draws, in its order and sizes ((T, 1, ...) there is (T, ...) here: the same numbers)
    n_dl = complex_normal(rng, (count, sc.k_dl, sc.n_tx), 1.0)
    n_ul = complex_normal(rng, (count, sc.k_ul, sc.n_rx), 1.0)
    n_si = complex_normal(rng, (count, sc.n_rx, sc.n_tx), 1.0)
    n_bs = complex_normal(rng, (count, sc.n_rx, sc.n_tx), 1.0)
    n_eve = complex_normal(rng, (count, sc.n_eve, sc.n_tx), 1.0)
    alpha = ch.bs_round_trip_gain(sc)
    h_te = ch.target_to_eve_gain(sc.eve_grid_m, sc)  # (N_E,)
    return WorldSamples(
        tx_offset,
        rx_offset,
        echo_gain,
        dl_error=eps * sc.alpha_dl[:, None] * n_dl,
        ul_error=eps * sc.alpha_ul[:, None] * n_ul,
        si_error=eps * sc.rho_si * n_si,
        bs_echo_error=(eps * abs(alpha) / (alpha * np.sqrt(sc.n_rx))) * n_bs,
        eve_echo_error=(eps * np.abs(h_te) / h_te)[:, None] * n_eve,
    )


def sampled_pulse_channels(p_tx: np.ndarray, p_rx: np.ndarray, sc: Scenario, world: WorldSamples) -> PulseChannels:
    """The per-pulse channels of the design (p_tx, p_rx) in sampled world(s) `world`.

    p_tx : (..., L, N_tx, 3), p_rx : (..., L, N_rx, 3)   the design's (believed) trajectories [m]
    world : WorldSamples, its arrays' leading axes (S, or none after `take`) broadcasting against
            the positions' leading axes (e.g. (S,) worlds of one design, or one world and (B,)
            candidates)

    Returns PulseChannels of the world's positions and channels, seen through the BS's combiner at
    the believed Rx positions, with `bs_echo_h`, `eve_echo_error` and `reference_a_t_h` set.
    """
    u, k0 = ch.target_direction(sc), ch.wavenumber(sc.wavelength_m)
    wp_tx, wp_rx = p_tx + world.tx_offset, p_rx + world.rx_offset
    a_t_h = ch.steering_h(wp_tx, u, k0)
    comb_h = ch.steering_h(p_rx, u, k0) / np.sqrt(sc.n_rx)  # the BS's combiner: what it believes
    h_si, h_ul, h_dl = ch.si_channel(wp_tx, wp_rx, sc), ch.ul_channels(wp_rx, sc), ch.dl_channels(wp_tx, sc)
    if world.has_csi_error:  # the same error at every pulse
        assert world.si_error is not None and world.ul_error is not None and world.dl_error is not None
        h_si = h_si + world.si_error[..., None, :, :]
        h_ul = h_ul + world.ul_error[..., None, :, :]
        h_dl = h_dl + world.dl_error[..., None, :, :]
    si = np.einsum('...i,...in->...n', comb_h, h_si)
    ul_bs = np.sqrt(sc.ul_power) * np.einsum('...i,...ji->...j', comb_h, h_ul)
    state = echo_indices(sc)[2]
    bs_echo_h = (world.echo_gain / np.sqrt(sc.n_rx))[..., None] * a_t_h[..., state, :]
    if world.bs_echo_error is not None:  # u_BS[l]^H E / (alpha sqrt(N_rx)) at receive pulse l
        bs_echo_h = bs_echo_h + np.einsum('...li,...in->...ln', comb_h, world.bs_echo_error)
    return PulseChannels(
        a_t_h,
        si,
        ul_bs,
        np.conj(h_dl),
        bs_echo_h=bs_echo_h,
        eve_echo_error=world.eve_echo_error,
        reference_a_t_h=ch.steering_h(p_tx, u, k0),
    )

"""The world: what the signals really go through when it is not the design's model (docs/model.md §11).

The design is made with the model the BS believes (the design's antenna positions, the configured
target, LoS channels, an ideal Eve receiver). `realise` builds the channels of the *world* for a
batch of trials (Monte Carlo) or one CPI (the graph, `simulate_cpi`) with the same kernels
(`model.channels`) fed with the world's inputs - true antenna positions (port grid, calibration
bias, per-pulse jitter), the true target, perturbed channels (CSI error, Rician user links),
a fluctuating target (Swerling), static clutter and the world's residual SI - and returns them
as `signals.Links` for `signals.propagate_links`; Eve's receiver impairments (CFO, phase noise)
as a per-pulse factor on her samples (`EveOscillator`). The BS's own processing (its combiner,
its aware reference) stays what it believes: the design's.

Randomness. Every impairment draws from a generator of its own (``streams(stream_id)``: in the
graph and `simulate_cpi` ``default_rng([seed, cpi, STREAM_WORLD, id])``, in the Monte Carlo
``default_rng([seed, WORLD_STREAM, batch, id])``), standard draws scaled by its strength. So an
impairment at strength 0 draws nothing and is exactly the ideal world, no other draw of the run
moves (symbols, noise, the other impairments), and a sweep of one strength reuses the same
standard draws (common random numbers: smooth curves).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from maisac_ros.config import Config, Scenario, WorldConfig
from maisac_ros.model import channels as ch
from maisac_ros.model.geometry import constraint_violations, regions_for
from maisac_ros.model.signals import EchoPath, Links, complex_normal, design_links

__all__ = [
    'IMPAIRMENT_STREAMS',
    'EveOscillator',
    'WorldRealisation',
    'clutter_lag',
    'eve_points',
    'realise',
    'snap_to_ports',
    'world_positions',
]

#: Stream id of each impairment's generator (see the module docstring).
IMPAIRMENT_STREAMS = {
    'position_bias': 1,
    'position_jitter': 2,
    'csi_error': 3,
    'rician': 4,
    'swerling': 5,
    'eve_oscillator': 6,
}
#: Stream of world.eve_positions: uniform:N points: default_rng([evaluation seed, EVE_POINTS_STREAM]).
EVE_POINTS_STREAM = 19

Streams = Callable[[int], np.random.Generator]


@dataclass(frozen=True)
class EveOscillator:
    """Eve's receiver: her samples (surveillance and direct-path reference) times
    exp(j (2 pi f_cfo l T_r + phi[l])), phi a random walk (docs/model.md §11).

    factor : ([T,] L) complex unit-modulus
    """

    factor: np.ndarray

    def apply(self, samples: np.ndarray) -> np.ndarray:
        """samples (T, ..., L) -> the same times the factor of each trial and pulse."""
        f = self.factor
        return samples * f.reshape(f.shape[:-1] + (1,) * (samples.ndim - f.ndim) + f.shape[-1:])


@dataclass(frozen=True)
class WorldRealisation:
    """The world of a batch of trials (or one CPI: T = 1).

    links : Links                 the channels (trial axis T where an impairment draws per trial)
    p_tx, p_rx : ([T,] L, N, 3)   the world's antenna positions [m]
    eve : EveOscillator | None    Eve's receiver factor (None: ideal)
    violations : dict | None      with moved antennas: per constraint key of
                                  `geometry.constraint_violations` ('1a_tx', '1a_rx', '1b', '1c',
                                  '1d', '1e') how many entries (trial, pulse, antenna or pair) break
                                  it beyond the tolerance, and under 'checked' how many were checked
    """

    links: Links
    p_tx: np.ndarray
    p_rx: np.ndarray
    eve: EveOscillator | None = None
    violations: dict | None = field(default=None)


def snap_to_ports(positions_m: np.ndarray, pitch_m: float) -> np.ndarray:
    """x and y snapped to the nearest point of a port grid of this pitch anchored at the BS origin (z kept)."""
    out = np.array(positions_m, dtype=float, copy=True)
    out[..., :2] = np.round(out[..., :2] / pitch_m) * pitch_m
    return out


def world_positions(
    p_tx: np.ndarray, p_rx: np.ndarray, world: WorldConfig, streams: Streams, n_trials: int
) -> tuple[np.ndarray, np.ndarray]:
    """The world's antenna positions: the design's (L, N, 3) snapped to the port grid, then a bias per
    trial and antenna and a jitter per trial, pulse and antenna (x and y). Shared (L, N, 3) when
    neither is drawn, else (T, L, N, 3). Draws: bias Tx then Rx (T, N, 2); jitter Tx then Rx (T, L, N, 2)."""
    if world.port_pitch_m > 0:
        p_tx, p_rx = snap_to_ports(p_tx, world.port_pitch_m), snap_to_ports(p_rx, world.port_pitch_m)
    if not (world.position_bias_m > 0 or world.position_jitter_m > 0):
        return p_tx, p_rx
    L = p_tx.shape[0]
    out = []
    bias_rng = streams(IMPAIRMENT_STREAMS['position_bias']) if world.position_bias_m > 0 else None
    jitter_rng = streams(IMPAIRMENT_STREAMS['position_jitter']) if world.position_jitter_m > 0 else None
    offsets = [np.zeros((n_trials, L, p.shape[1], 2)) for p in (p_tx, p_rx)]
    if bias_rng is not None:
        for off, p in zip(offsets, (p_tx, p_rx), strict=True):
            off += world.position_bias_m * bias_rng.standard_normal((n_trials, 1, p.shape[1], 2))
    if jitter_rng is not None:
        for off, p in zip(offsets, (p_tx, p_rx), strict=True):
            off += world.position_jitter_m * jitter_rng.standard_normal((n_trials, L, p.shape[1], 2))
    for off, p in zip(offsets, (p_tx, p_rx), strict=True):
        moved = np.repeat(p[None], n_trials, axis=0)
        moved[..., :2] += off
        out.append(moved)
    return out[0], out[1]


def clutter_lag(path_m: np.ndarray, target_path_m: np.ndarray, sc: Scenario) -> np.ndarray:
    """A scatterer's pulse lag at a receiver: round(l0 * path / the target's path), clipped to the
    delay grid's range (docs/model.md §11). path_m, target_path_m (...,) [m] -> (...,) int."""
    l0 = sc.true_bin[0]
    lag = np.rint(l0 * np.asarray(path_m) / np.asarray(target_path_m)).astype(int)
    return np.clip(lag, int(sc.delay_bins.min()), int(sc.delay_bins.max()))


def _perturbed(h: np.ndarray, n: np.ndarray, scale: float, los: float = 1.0) -> np.ndarray:
    """los h + scale |h| n, n (T, ...) broadcast over h's pulse axis where it has one."""
    return (los * h if los != 1.0 else h) + scale * np.abs(h) * n


def realise(
    p_tx: np.ndarray,
    p_rx: np.ndarray,
    config: Config,
    eve_m: np.ndarray,
    streams: Streams,
    n_trials: int,
    rho: float | None = None,
) -> WorldRealisation:
    """The world's channels for `n_trials` trials of a design's trajectories (docs/model.md §11).

    Parameters
    ----------
    p_tx : (L, N_tx, 3), p_rx : (L, N_rx, 3)   the design's trajectories [m]
    eve_m : (N_E, 3) or (T, 1, 3)               Eve's points (shared, or one per trial) [m]
    streams : int -> Generator                  each impairment's generator (IMPAIRMENT_STREAMS)
    n_trials : int                              T, the realisations drawn (1 for one CPI)
    rho : float or None                         the design's area ratio C_r / C_t, for the (1a) counts of
                                                moved antennas (None: unknown, (1a) not counted)

    With the ideal world the links are exactly `signals.design_links(p_tx, p_rx, sc, eve_m)`.
    """
    sc, world = config.scenario, config.world
    believed = design_links(p_tx, p_rx, sc, eve_m)
    if world.ideal:
        return WorldRealisation(believed, p_tx, p_rx)
    T = n_trials
    wp_tx, wp_rx = world_positions(p_tx, p_rx, world, streams, T)
    target_m = sc.target_m + world.target_offset_m
    u = ch.unit_vector(target_m)
    lam = sc.wavelength_m
    alpha = ch.round_trip_gain(target_m, sc.target_reflection, sc)
    h_te = ch.bistatic_gain(target_m, sc.target_reflection, eve_m, sc)
    h_ul, h_dl = ch.ul_channels(wp_rx, sc), ch.dl_channels(wp_tx, sc)
    h_si = ch.si_channel(wp_tx, wp_rx, sc, rho_si=world.rho_si)
    h_jk, h_je = ch.ul_to_dl_user_gains(sc), ch.ul_to_eve_gains(eve_m, sc)

    # Rician user links (DL and UL array channels, h_jk, h_jE): n per element, per trial, fixed over the CPI
    if not math.isinf(world.rician_k_db):
        k = 10 ** (world.rician_k_db / 10)
        los, scattered = math.sqrt(k / (k + 1)), math.sqrt(1 / (k + 1))
        rng = streams(IMPAIRMENT_STREAMS['rician'])
        n_dl = complex_normal(rng, (T, 1) + h_dl.shape[-2:], 1.0)
        n_ul = complex_normal(rng, (T, 1) + h_ul.shape[-2:], 1.0)
        n_jk = complex_normal(rng, (T,) + h_jk.shape, 1.0)
        n_je = complex_normal(rng, (T,) + h_je.shape[-2:], 1.0)
        h_dl = _perturbed(h_dl, n_dl, scattered, los)
        h_ul = _perturbed(h_ul, n_ul, scattered, los)
        h_jk = _perturbed(h_jk, n_jk, scattered, los)
        h_je = _perturbed(h_je, n_je, scattered, los)

    # CSI error: the world's channel h + eps |h| n of each believed link, n per element, per trial
    bs_error = eve_error = None
    if world.csi_error > 0:
        eps = world.csi_error
        rng = streams(IMPAIRMENT_STREAMS['csi_error'])
        n_dl = complex_normal(rng, (T, 1) + h_dl.shape[-2:], 1.0)
        n_ul = complex_normal(rng, (T, 1) + h_ul.shape[-2:], 1.0)
        n_si = complex_normal(rng, (T, 1) + h_si.shape[-2:], 1.0)
        n_bs = complex_normal(rng, (T, sc.n_rx, sc.n_tx), 1.0)
        n_eve = complex_normal(rng, (T, h_te.shape[-1], sc.n_tx), 1.0)
        h_dl = _perturbed(h_dl, n_dl, eps)
        h_ul = _perturbed(h_ul, n_ul, eps)
        h_si = _perturbed(h_si, n_si, eps)
        # |elements| of alpha a_r a_t^H and h_tar,E a_t^H: |alpha| and |h_tar,E| (unit-modulus steering)
        bs_error = eps * abs(alpha) * n_bs
        eve_error = eps * np.abs(h_te)[..., :, None] * n_eve

    # Swerling: the target's amplitude ~ CN(0, 1) per trial (1) or per receive pulse (2), BS and Eve alike
    amplitude = None
    if world.swerling:
        rng = streams(IMPAIRMENT_STREAMS['swerling'])
        amplitude = complex_normal(rng, (T, 1 if world.swerling == 1 else sc.n_pulses), 1.0)

    a_t, a_r = ch.steering(wp_tx, u, lam), ch.steering(wp_rx, u, lam)
    echoes = [
        EchoPath(a_t, a_r, alpha, h_te, sc.true_bin[0], amplitude=amplitude, bs_error=bs_error, eve_error=eve_error)
    ]
    # clutter: zero-Doppler echoes with their own lags (the target's path length <-> l0)
    d_bt = float(np.linalg.norm(target_m))
    d_te = ch.distance(eve_m, target_m)
    for scatterer in world.clutter:
        c = scatterer.position_m
        u_c = ch.unit_vector(c)
        d_bc = float(np.linalg.norm(c))
        d_ce = ch.distance(eve_m, c)
        eve_gain = ch.bistatic_gain(c, scatterer.reflectivity, eve_m, sc)
        eve_lag = clutter_lag(d_bc + d_ce, d_bt + d_te, sc)
        echoes.append(
            EchoPath(
                ch.steering(wp_tx, u_c, lam),
                ch.steering(wp_rx, u_c, lam),
                ch.round_trip_gain(c, scatterer.reflectivity, sc),
                eve_gain,
                int(clutter_lag(np.asarray(2 * d_bc), np.asarray(2 * d_bt), sc)),
                eve_lag=eve_lag,
                doppler=False,
            )
        )

    links = Links(
        echoes=tuple(echoes),
        h_ul=h_ul,
        h_si=h_si,
        h_dl=h_dl,
        h_jk=h_jk,
        h_je=h_je,
        combiner_h=believed.combiner_h,  # the BS combines with what it believes
    )
    oscillator = None
    if world.eve_cfo_hz != 0 or world.eve_phase_noise_rad > 0:
        rng = streams(IMPAIRMENT_STREAMS['eve_oscillator'])
        start = rng.uniform(0.0, 2 * np.pi, (T, 1))
        steps = world.eve_phase_noise_rad * rng.standard_normal((T, sc.n_pulses - 1))
        phi = start + np.concatenate([np.zeros((T, 1)), np.cumsum(steps, axis=-1)], axis=-1)
        cfo = 2 * np.pi * world.eve_cfo_hz * np.arange(sc.n_pulses) * sc.pri_s
        oscillator = EveOscillator(np.exp(1j * (cfo + phi)))
    violations = count_violations(wp_tx, wp_rx, config, rho) if world.moves_antennas else None
    return WorldRealisation(links, wp_tx, wp_rx, oscillator, violations)


def count_violations(p_tx: np.ndarray, p_rx: np.ndarray, config: Config, rho: float | None) -> dict:
    """How many world positions break each of (1a)-(1e) beyond geometry.tolerance_m, and how many
    were checked (under 'checked'): p_tx, p_rx ([T,] L, N, 3) [m].

    Keys as `geometry.constraint_violations`: '1a_tx', '1a_rx' (antenna-pulses outside C_t / C_r;
    left out when rho is None: the regions are unknown), '1b', '1c' (antenna moves from one pulse to
    the next), '1d', '1e' (antenna pairs per pulse).
    """
    regions = regions_for(rho if rho is not None else 1.0, config.geometry)
    amounts = constraint_violations(p_tx, p_rx, regions, config.geometry)
    if rho is None:
        amounts = {k: v for k, v in amounts.items() if not k.startswith('1a')}
    tol = config.geometry.tolerance_m
    out: dict = {key: int(np.count_nonzero(a > tol)) for key, a in amounts.items()}
    pairs = {'1d': p_tx.shape[-2], '1e': p_rx.shape[-2]}
    # (1d)/(1e) are upper-triangle matrices per pulse: count the pairs, not the N x N entries
    out['checked'] = {
        key: int(a.size // (pairs[key] ** 2) * (pairs[key] * (pairs[key] - 1) // 2)) if key in pairs else int(a.size)
        for key, a in amounts.items()
    }
    return out


def eve_points(config: Config, seed: int | None = None) -> np.ndarray:
    """The Monte Carlo's Eve points of world.eve_positions: (P, 3) [m] (docs/model.md §11).

    'grid' and the points of 'dense' / 'distance' come from the config (validated there);
    'uniform:N' draws N points uniform in R_E (the box of the Eve grid: x and y between its extreme
    points, its z) from default_rng([seed, EVE_POINTS_STREAM]) (seed: the Monte Carlo's, default
    evaluation.seed).
    """
    sc, spec = config.scenario, config.world.eve_positions
    if spec.kind == 'grid':
        return sc.eve_grid_m
    if spec.points_m is not None:
        return spec.points_m
    grid = sc.eve_grid_m
    lo, hi = grid.min(axis=0), grid.max(axis=0)
    rng = np.random.default_rng([config.evaluation.seed if seed is None else seed, EVE_POINTS_STREAM])
    xy = rng.uniform(lo[:2], hi[:2], (spec.count, 2))
    return np.column_stack([xy, np.full(spec.count, float(grid[0, 2]))])

"""One CPI of the emulator, split the way the ROS graph splits it (no ROS here).

`bs_tx` draws the DL symbols and forms x[l]; `channel` draws the UL symbols and the noise
and produces every receiver's samples; `eve_detector` and `bs_sensing` form DD maps and decide.
Each part draws from its own seeded stream per CPI, so the graph and `simulate_cpi` (the
library's reference for the same seed) produce identical numbers. The channel also forms Eve's
direct-path reference samples r_E[l] (docs/model.md §9), their noise drawn after every other draw
of its stream, so every other number is the same with or without them;
``sensing.eve_reference`` chooses which reference Eve's map is formed with.

The channel's signals go through ``config.world`` (docs/model.md §11): the paper's ideal world by
default, else the world's channels of the CPI, drawn from streams of their own
(``cpi_rng``-like ``default_rng([seed, cpi, STREAM_WORLD, impairment])``), so every other draw is
the same in every world.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from maisac_ros.config import Config
from maisac_ros.detectors.base import Decisions, Detector, decide
from maisac_ros.detectors.paper import PaperDetector, bs_detection
from maisac_ros.model.bs_receiver import bs_sampled_reference
from maisac_ros.model.ddmap import dd_map, dd_map_with_reference
from maisac_ros.model.design import Design
from maisac_ros.model.signals import eve_reference, propagate_links, qpsk, transmit
from maisac_ros.model.surrogates import map_regions
from maisac_ros.model.world import WorldRealisation, realise
from maisac_ros.simulation.dl_sinr import dl_stream_gains, measured_dl_sinr

__all__ = [
    'STREAM_CHANNEL',
    'STREAM_TX',
    'STREAM_WORLD',
    'CpiResult',
    'channel_cpi',
    'cpi_rng',
    'cpi_world',
    'eve_map',
    'simulate_cpi',
    'transmit_cpi',
]

STREAM_TX, STREAM_CHANNEL, STREAM_WORLD = 1, 2, 3


def cpi_rng(seed: int, cpi: int, stream: int) -> np.random.Generator:
    """The generator of one part (STREAM_TX | STREAM_CHANNEL) for one CPI of a seeded run."""
    return np.random.default_rng([int(seed), int(cpi), int(stream)])


def cpi_world(
    p_tx: np.ndarray, p_rx: np.ndarray, config: Config, eve_m: np.ndarray, seed: int, cpi: int, rho: float | None = None
) -> WorldRealisation:
    """The world of one CPI (`model.world.realise`, one trial): p_tx, p_rx (L, N, 3) the trajectories
    the BS sent, eve_m (N_E, 3); each impairment from default_rng([seed, cpi, STREAM_WORLD, id])."""

    def streams(impairment: int) -> np.random.Generator:
        return np.random.default_rng([int(seed), int(cpi), STREAM_WORLD, int(impairment)])

    return realise(p_tx, p_rx, config, eve_m, streams, 1, rho=rho)


def transmit_cpi(design: Design, config: Config, seed: int, cpi: int) -> tuple[np.ndarray, np.ndarray]:
    """bs_tx's CPI: DL symbols s (L, K_dl) and transmitted x (L, N_tx)."""
    sc = config.scenario
    s_dl = qpsk(cpi_rng(seed, cpi, STREAM_TX), (sc.n_pulses, sc.k_dl))
    return s_dl, transmit(design.w, design.code, s_dl, sc)


def channel_cpi(
    x: np.ndarray, design: Design, config: Config, eve_m: np.ndarray, seed: int, cpi: int
) -> dict[str, Any]:
    """channel's CPI: x (L, N_tx) -> UL symbols and the samples of BS, Eve (each row of eve_m) and UEs.

    Returns x_ul (L, K_ul), y_bs (L, N_rx), y_bs_comb (L,), z_eve (N_E, L), y_ue (L, K_dl) and
    r_eve (N_E, L), Eve's direct-path reference samples (docs/model.md §9). Draw order of the
    channel's stream: UL symbols, the noise of `propagate` (BS, Eve, UE), then the reference noise.
    With a world that moves the antennas also world_p_tx (L, N_tx, 3), world_p_rx (L, N_rx, 3)
    and world_violations (`model.world.count_violations` of this CPI's world positions).
    """
    sc = config.scenario
    rng = cpi_rng(seed, cpi, STREAM_CHANNEL)
    x_ul = qpsk(rng, (sc.n_pulses, sc.k_ul))
    eve_m = np.atleast_2d(eve_m)
    rho = design.rho if design.rho > 0 else None  # the channel node knows only the trajectories
    world = cpi_world(design.p_tx, design.p_rx, config, eve_m, seed, cpi, rho=rho)
    y_bs, y_bs_comb, z_eve, y_ue = propagate_links(x[None], x_ul[None], world.links, sc, rng)
    p_tx = world.p_tx if world.p_tx.ndim == 3 else world.p_tx[0]  # the world's Tx positions (the direct path)
    r_eve = eve_reference(x, p_tx, eve_m, sc, rng)  # after every other draw: nothing else moves
    z = z_eve[0]
    if world.eve is not None:  # Eve's receiver (CFO, phase noise) on her surveillance and reference samples
        z, r_eve = world.eve.apply(z[None])[0], world.eve.apply(r_eve[None])[0]
    out = {
        'x_ul': x_ul,
        'y_bs': y_bs[0],
        'y_bs_comb': y_bs_comb[0],
        'z_eve': z,
        'y_ue': y_ue[0],
        'r_eve': r_eve,
    }
    if config.world.moves_antennas:
        out['world_p_tx'], out['world_p_rx'] = p_tx, world.p_rx if world.p_rx.ndim == 3 else world.p_rx[0]
        out['world_violations'] = world.violations
    return out


def eve_map(z_eve: np.ndarray, r_eve: np.ndarray | None, code: np.ndarray, config: Config) -> np.ndarray:
    """Eve's DD map with the reference ``sensing.eve_reference`` names (docs/model.md §9).

    Parameters
    ----------
    z_eve : (..., L) complex          her surveillance samples
    r_eve : (..., L) complex or None  her direct-path reference samples (used by ``direct``)
    code : (L,) complex               the probing code (used by ``code``)

    Returns
    -------
    (..., n_delay, n_doppler) float   D(l_tau, f), linear power
    """
    if config.sensing.eve_reference == 'direct':
        if r_eve is None:
            raise ValueError('the reference-channel Eve needs her direct-path samples r_eve')
        return dd_map_with_reference(z_eve, r_eve, config.scenario)
    return dd_map(z_eve, code, config.scenario)


@dataclass(frozen=True)
class CpiResult:
    eve_map: np.ndarray  # (N_E, D, F)
    eve: Decisions
    bs_map: np.ndarray  # (D, F)
    bs_detected: bool
    bs_threshold: float
    sinr_dl_measured: np.ndarray  # (K_dl,) the UE's estimate (simulation.dl_sinr, docs/model.md §10)
    sinr_dl_measured_se: np.ndarray  # (K_dl,)
    sinr_dl_min_pulse: np.ndarray  # (K_dl,)
    dl_floor_w: np.ndarray  # (K_dl,) measured UL interference + noise [W]


def simulate_cpi(
    design: Design, config: Config, eve_m: np.ndarray, seed: int, cpi: int, eve_detector: Detector | None = None
) -> CpiResult:
    """The whole graph's CPI in one call: what the nodes must reproduce for the same seed."""
    sc, sen = config.scenario, config.sensing
    regions = map_regions(sc, sen)
    s_dl, x = transmit_cpi(design, config, seed, cpi)
    rx = channel_cpi(x, design, config, eve_m, seed, cpi)
    eve_power = eve_map(rx['z_eve'], rx['r_eve'], design.code, config)
    detector = eve_detector or PaperDetector.for_eve(regions, sen.beta_th)
    bs_map = bs_sampled_reference(design.code, design.p_tx, config).map(rx['y_bs_comb'])  # sensing.bs_receiver
    detected, eta = bs_detection(bs_map, regions, sen.beta_th, sc.true_index)
    link = measured_dl_sinr(rx['y_ue'], s_dl, design.code, dl_stream_gains(design.w, design.p_tx, sc))
    return CpiResult(
        eve_power,
        decide(detector, eve_power, sc),
        bs_map,
        bool(detected),
        float(eta),
        link.sinr,
        link.sinr_se,
        link.sinr_min_pulse,
        link.floor_w,
    )

"""The DL users' true SINR in the world: eq. (5) with the world's channels (docs/model.md §11).

In the design model a user's per-pulse SINR is the design's `sinr_dl` (surrogates: eq. (5) with
the channels the BS believes). In an impaired world the user receives through the world's
channels (`model.world.realise`: true antenna positions, CSI error, Rician links), so its SINR at
pulse l of a trial is

    SINR_k[l] = |g_kk[l]|^2 / (sum_{m != k} |g_km[l]|^2 + |g_kK[l]|^2 + sum_j p_j |h_jk|^2 + sigma^2),

with g_km[l] = h_dl,k^H[l] w_m (m < K), g_kK[l] = h_dl,k^H[l] s_sen and h_dl, h_jk the world's
(per trial where the world draws them). It is the SINR the users actually get - what they would
measure with perfect knowledge of the world's channels (not the estimator of
`simulation.dl_sinr`, which subtracts the design's channels). The study's figure of merit is the
worst of it, min over pulses and users, per trial: its mean over trials (and how often it meets
every user's gamma_k at every pulse).

The trials are the Monte Carlo's (`simulation.monte_carlo`): the same batches and world streams
(``default_rng([seed, WORLD_STREAM, batch, impairment])``), so each trial's SINR belongs to the
CPI whose detections the Monte Carlo counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maisac_ros.config import Config
from maisac_ros.model.design import Design
from maisac_ros.model.signals import Links, sensing_vector
from maisac_ros.model.world import eve_points, realise
from maisac_ros.simulation.monte_carlo import WORLD_STREAM

__all__ = ['WorldDlSinr', 'link_sinr', 'world_dl_sinr']

#: The Monte Carlo's batch size (`monte_carlo(batch=400)`): the world is drawn per batch.
MC_BATCH = 400


def link_sinr(w: np.ndarray, links: Links, config: Config) -> np.ndarray:
    """Eq. (5) per pulse and user through `links`: (L, K) shared, or (T, L, K) per trial.

    w : (N_tx, K) the DL beamformer; links.h_dl ([T,] L, K, N_tx), links.h_jk ([T,] K, K_ul).
    """
    sc = config.scenario
    streams = np.concatenate([w, sensing_vector(sc)[:, None]], axis=1)  # (N_tx, K + 1)
    gains = np.conj(links.h_dl) @ streams  # ([T,] L, K, K + 1)
    power = np.abs(gains) ** 2
    k = power.shape[-2]
    wanted = np.diagonal(power[..., :k], axis1=-2, axis2=-1)  # ([T,] L, K)
    floor = np.sum(sc.ul_power * np.abs(links.h_jk) ** 2, axis=-1) + sc.noise_power  # ([T,] K)
    return wanted / (power.sum(axis=-1) - wanted + floor[..., None, :])


@dataclass(frozen=True)
class WorldDlSinr:
    """The world's DL SINR over a Monte Carlo's trials.

    min_sinr : (T,)   per trial, min over pulses and users of SINR_k[l]
    met : (T,) bool   per trial, SINR_k[l] >= gamma_k for every pulse and user (the design's
                      tolerance: a relative 1e-12)
    """

    min_sinr: np.ndarray
    met: np.ndarray

    def summary(self) -> dict[str, float]:
        """``min_sinr_dl`` (mean over trials) and its standard error, ``p_dl_met`` and its."""
        n = self.min_sinr.size
        p = float(self.met.mean())
        return {
            'min_sinr_dl': float(self.min_sinr.mean()),
            'min_sinr_dl_se': float(self.min_sinr.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0,
            'p_dl_met': p,
            'p_dl_met_se': float(np.sqrt(p * (1 - p) / n)),
        }


def world_dl_sinr(
    design: Design, config: Config, trials_per_point: int, seed: int, batch: int = MC_BATCH
) -> WorldDlSinr:
    """The DL SINR of the trials of ``monte_carlo(design, config, trials_per_point, seed)``.

    The world of each batch is drawn as the Monte Carlo draws it (its Eve points, batch split and
    streams); only its DL links are used. In the ideal world every trial's SINR is the design's.
    """
    sc = config.scenario
    eve = eve_points(config, seed)
    on_grid = config.world.eve_positions.kind == 'grid'
    total = trials_per_point * eve.shape[0]
    gamma = np.asarray(config.sensing.sinr_dl_min, dtype=float) * (1 - 1e-12)
    mins, met = [], []
    for number, start in enumerate(range(0, total, batch)):
        idx = np.arange(start, min(start + batch, total))
        synth_eve = eve if on_grid else eve[idx // trials_per_point][:, None, :]

        def streams(impairment: int, number: int = number) -> np.random.Generator:
            return np.random.default_rng([seed, WORLD_STREAM, number, impairment])

        world = realise(design.p_tx, design.p_rx, config, synth_eve, streams, idx.size, rho=design.rho)
        sinr = link_sinr(design.w, world.links, config)
        sinr = np.broadcast_to(sinr, (idx.size, sc.n_pulses, sc.k_dl))  # shared links: every trial alike
        mins.append(sinr.min(axis=(-2, -1)))
        met.append(np.all(sinr >= gamma, axis=(-2, -1)))
    return WorldDlSinr(np.concatenate(mins), np.concatenate(met))

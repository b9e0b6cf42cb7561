"""Fast objective ingredients for the optimiser: one design, a batch, or a position sweep.

`Evaluator` fixes what does not change during a design (scenario, code, regions, DD kernels)
and evaluates expected maps + surrogates for
* a design (`analyse`),
* many beamformers on fixed positions (the per-pulse channels are reused),
* a batch of single-antenna, single-pulse moves (`sweep`): only the moved pulse's channel
  vectors are recomputed; everything downstream is one vectorised pass over the batch.
All three go through `design.analyse_channels` (the same maps and surrogates as
`design.analyse`), so they agree to rounding.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import Config
from .ddmap import DDKernel
from .design import Analysis, analyse_channels
from .geometry import Regions, regions_for
from .metrics import map_regions
from .signals import PulseChannels, eve_channels, pulse_channels

__all__ = ['Moves', 'Evaluator']

TX, RX = 0, 1


@dataclass(frozen=True)
class Moves:
    """A batch of candidate moves: antenna `antenna` of array `array` (0 Tx, 1 Rx) at `pulse` to `position`."""
    array: np.ndarray      # (B,) int
    antenna: np.ndarray    # (B,) int
    pulse: np.ndarray      # (B,) int
    position: np.ndarray   # (B, 3) [m]

    def __len__(self) -> int:
        return self.array.size

    def take(self, index) -> 'Moves':
        return Moves(self.array[index], self.antenna[index], self.pulse[index], self.position[index])


class Evaluator:
    """Expected maps and surrogates for designs of one scenario, code and area ratio."""

    def __init__(self, config: Config, code: np.ndarray, rho: float):
        self.config = config
        self.sc = config.scenario
        self.kernel = DDKernel.build(code, self.sc)
        self.map_regions = map_regions(self.sc, config.sensing)
        self.regions: Regions = regions_for(rho, config.geometry)
        self.eve = eve_channels(self.sc.eve_grid_m, self.sc)

    def channels(self, p_tx: np.ndarray, p_rx: np.ndarray) -> PulseChannels:
        return pulse_channels(p_tx, p_rx, self.sc)

    def analyse(self, pc: PulseChannels, w: np.ndarray) -> Analysis:
        """Maps and surrogates; pc and w broadcast over their leading (batch) axes."""
        return analyse_channels(pc, w, self.config, self.kernel, self.map_regions, self.eve)

    # ------------------------------------------------------------------ position sweeps
    def moved_channels(self, pc: PulseChannels, p_tx: np.ndarray, p_rx: np.ndarray, moves: Moves) -> PulseChannels:
        """Per-pulse channels of each candidate: the base with the moved pulse recomputed.

        p_tx (L, N_tx, 3), p_rx (L, N_rx, 3): the base trajectory; returns batch shape (B,).
        """
        b = np.arange(len(moves))
        tx_at = p_tx[moves.pulse].copy()                  # (B, N_tx, 3) positions at the moved pulse
        rx_at = p_rx[moves.pulse].copy()
        is_tx = moves.array == TX
        tx_at[b[is_tx], moves.antenna[is_tx]] = moves.position[is_tx]
        rx_at[b[~is_tx], moves.antenna[~is_tx]] = moves.position[~is_tx]
        fresh = pulse_channels(tx_at, rx_at, self.sc)    # (B, ...) one pulse each
        out = []
        for base, new in ((pc.a_t_h, fresh.a_t_h), (pc.si, fresh.si), (pc.ul_bs, fresh.ul_bs),
                          (pc.dl_h, fresh.dl_h)):
            arr = np.repeat(base[None], len(moves), axis=0)
            arr[b, moves.pulse] = new
            out.append(arr)
        return PulseChannels(*out)

    def sweep(self, pc: PulseChannels, w: np.ndarray, p_tx: np.ndarray, p_rx: np.ndarray,
              moves: Moves) -> Analysis:
        """Analysis of every candidate move from the base design (incremental + batched)."""
        return self.analyse(self.moved_channels(pc, p_tx, p_rx, moves), w)

    def move_feasible(self, p_tx: np.ndarray, p_rx: np.ndarray, moves: Moves) -> np.ndarray:
        """(B,) bool: the moved antenna stays in its region, keeps d_min at its pulse and the
        pulse-to-pulse step limits to its neighbours (constraints (1a)-(1e) for that move)."""
        geo, tol = self.config.geometry, self.config.geometry.tolerance_m
        ok = np.ones(len(moves), dtype=bool)
        L = p_tx.shape[0]
        for array, traj, region, d_min, step in (
                (TX, p_tx, self.regions.tx, geo.d_min_tx_m, geo.max_step_tx_m),
                (RX, p_rx, self.regions.rx, geo.d_min_rx_m, geo.max_step_rx_m)):
            sel = np.flatnonzero(moves.array == array)
            if sel.size == 0:
                continue
            pos, n, l = moves.position[sel], moves.antenna[sel], moves.pulse[sel]
            good = region.outside_m(pos) <= tol
            others = traj[l]                                               # (b, N, 3)
            dist = np.linalg.norm(others - pos[:, None, :], axis=-1)
            dist[np.arange(sel.size), n] = np.inf
            good &= dist.min(axis=-1) >= d_min - tol
            for nb in (l - 1, l + 1):
                inside = (nb >= 0) & (nb < L)
                nb_c = np.clip(nb, 0, L - 1)
                move = np.linalg.norm(traj[nb_c, n] - pos, axis=-1)
                good &= ~inside | (move <= step + tol)
            ok[sel] = good
        return ok

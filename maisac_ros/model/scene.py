"""The scene at each CPI: constant-velocity motion of the target, the users and Eve.

Positions are held for a whole CPI and move once per CPI: p(k) = p(0) + v t_k with
t_k = k * cpi_period_s (default L T_r, back-to-back CPIs). Only the geometry moves; the
target's DD bin (delay lag, Doppler) stays the configured one (docs/model.md §4).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from maisac_ros.config import Config
from maisac_ros.errors import MaisacInputError, ParameterError


def velocities(name: str, values: list[float], n: int) -> np.ndarray:
    """A velocity parameter -> (n, 3) [m/s]: 3 values (the same for all n) or 3 n values."""
    v = np.asarray(values, dtype=float)
    if v.size == 3:
        return np.broadcast_to(v, (n, 3)).copy()
    if v.size == 3 * n:
        return v.reshape(n, 3)
    raise MaisacInputError(name, '3 numbers [m/s]' if n == 1 else f'3 or {3 * n} numbers [m/s]', list(values))


def eve_start(config: Config, grid_index: int, position_m: Any, node: str) -> tuple[np.ndarray, int]:
    """Eve's actual position (3,) [m] at CPI 0 and her uncertainty-grid index, from a node's
    ``eve_grid_index`` (a point of the grid, x-major; -1 = ``eve_position_m``) and ``eve_position_m``
    (`maisac_ros.graph.params.eve_position_params`). The index is ``n_eve`` when she is off the
    grid. A bad value raises the one-line `ParameterError` naming ``node.<param>``."""
    grid = config.scenario.eve_grid_m
    n_e = grid.shape[0]
    if grid_index >= n_e:
        raise ParameterError(f'{node}.eve_grid_index', f'-1 or an index in 0 .. {n_e - 1}', grid_index)
    if grid_index >= 0:
        return grid[grid_index].copy(), int(grid_index)
    if len(position_m) != 3:
        raise ParameterError(f'{node}.eve_position_m', '3 numbers (x, y, z) [m]', position_m)
    eve0 = np.asarray(position_m, float)
    hit = np.flatnonzero(np.all(np.isclose(grid, eve0, atol=1e-12), axis=1))
    return eve0, int(hit[0]) if hit.size else n_e


@dataclass(frozen=True)
class SceneMotion:
    target_mps: np.ndarray  # (3,)
    dl_users_mps: np.ndarray  # (K_dl, 3)
    ul_users_mps: np.ndarray  # (K_ul, 3)
    eve_mps: np.ndarray  # (3,)
    cpi_period_s: float

    @classmethod
    def from_params(cls, config: Config, params: Any, node: str) -> SceneMotion:
        """From a node's motion parameters (`maisac_ros.graph.params.motion_params`); node names errors."""
        sc = config.scenario
        period = params.cpi_period_s if params.cpi_period_s > 0 else sc.n_pulses * sc.pri_s
        return cls(
            velocities(f'{node}.target_velocity_mps', params.target_velocity_mps, 1)[0],
            velocities(f'{node}.dl_users_velocity_mps', params.dl_users_velocity_mps, sc.k_dl),
            velocities(f'{node}.ul_users_velocity_mps', params.ul_users_velocity_mps, sc.k_ul),
            velocities(f'{node}.eve_velocity_mps', getattr(params, 'eve_velocity_mps', [0.0, 0.0, 0.0]), 1)[0],
            float(period),
        )

    @property
    def static(self) -> bool:
        return not (self.target_mps.any() or self.dl_users_mps.any() or self.ul_users_mps.any())

    def config_at(self, config: Config, cpi: int) -> Config:
        """The config whose scenario has the target and users where they are during CPI ``cpi``."""
        if self.static:
            return config
        t = cpi * self.cpi_period_s
        sc = config.scenario
        moved = replace(
            sc,
            target_m=sc.target_m + self.target_mps * t,
            dl_users_m=sc.dl_users_m + self.dl_users_mps * t,
            ul_users_m=sc.ul_users_m + self.ul_users_mps * t,
        )
        return replace(config, scenario=moved)

    def eve_at(self, eve0_m: np.ndarray, cpi: int) -> np.ndarray:
        """Eve's position (3,) during CPI ``cpi``."""
        return np.asarray(eve0_m, float) + self.eve_mps * (cpi * self.cpi_period_s)

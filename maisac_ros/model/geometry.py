"""MA regions, the constraints (1a)-(1e), and seeded feasible layouts (docs/model.md §2).

Positions are arrays of shape (..., L, N, 3) in metres (leading axes batch candidates).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maisac_ros.config import Config, GeometryConfig
from maisac_ros.errors import MaisacInputError

__all__ = [
    'CONSTRAINTS',
    'Region',
    'Regions',
    'Violation',
    'check_constraints',
    'constraint_violations',
    'random_static_layout',
    'regions_for',
]

#: Constraint labels of the paper's (1a)-(1e); '1a' covers both arrays' regions.
CONSTRAINTS = {
    '1a': 'antenna inside its region C_t / C_r',
    '1b': 'Tx pulse-to-pulse displacement <= Delta_t',
    '1c': 'Rx pulse-to-pulse displacement <= Delta_r',
    '1d': 'Tx spacing >= d_min_t',
    '1e': 'Rx spacing >= d_min_r',
}


@dataclass(frozen=True)
class Region:
    """Axis-aligned square in the z = 0 plane: x in [x_lo, x_hi], y in [y_lo, y_hi] [m]."""

    x_lo: float
    x_hi: float
    y_lo: float
    y_hi: float

    @property
    def side_m(self) -> float:
        return self.x_hi - self.x_lo

    @property
    def center_m(self) -> np.ndarray:
        return np.array([(self.x_lo + self.x_hi) / 2, (self.y_lo + self.y_hi) / 2, 0.0])

    def outside_m(self, positions: np.ndarray) -> np.ndarray:
        """(...,) distance [m] by which each (..., 3) position lies outside the region (0 inside)."""
        dx = np.maximum(np.maximum(self.x_lo - positions[..., 0], positions[..., 0] - self.x_hi), 0.0)
        dy = np.maximum(np.maximum(self.y_lo - positions[..., 1], positions[..., 1] - self.y_hi), 0.0)
        return np.sqrt(dx**2 + dy**2 + positions[..., 2] ** 2)


@dataclass(frozen=True)
class Regions:
    tx: Region
    rx: Region
    rho: float


def regions_for(rho: float, geometry: GeometryConfig) -> Regions:
    """C_t, C_r for area ratio rho = A_r / A_t with A_t + A_r = total area (docs/model.md §2)."""
    if not (isinstance(rho, (int, float)) and np.isfinite(rho) and 0 < rho <= 100):
        raise MaisacInputError('rho', 'a number in (0, 100]', rho)
    area_t = geometry.total_area_m2 / (1 + rho)
    area_r = geometry.total_area_m2 * rho / (1 + rho)
    s_t, s_r, g = np.sqrt(area_t), np.sqrt(area_r), geometry.region_gap_m
    return Regions(
        tx=Region(-s_t / 2, s_t / 2, g / 2, g / 2 + s_t),
        rx=Region(-s_r / 2, s_r / 2, -g / 2 - s_r, -g / 2),
        rho=float(rho),
    )


@dataclass(frozen=True)
class Violation:
    constraint: str  # '1a' .. '1e'
    array: str  # 'tx' | 'rx'
    pulse: int  # pulse l (for 1b/1c: the move from l to l+1)
    antennas: tuple  # (n,) for 1a-1c, (n, m) for 1d/1e
    amount_m: float  # by how much the constraint is broken [m]

    def __str__(self) -> str:
        return (
            f'({self.constraint}) {CONSTRAINTS[self.constraint]}: {self.array} antenna(s) '
            f'{self.antennas} at pulse {self.pulse}, off by {self.amount_m:.3g} m'
        )


def _pair_distances(p: np.ndarray) -> np.ndarray:
    """(..., N, N) distances between the antennas of (..., N, 3)."""
    return np.linalg.norm(p[..., :, None, :] - p[..., None, :, :], axis=-1)


def constraint_violations(
    p_tx: np.ndarray, p_rx: np.ndarray, regions: Regions, geometry: GeometryConfig
) -> dict[str, np.ndarray]:
    """Vectorised amounts [m] by which (1a)-(1e) are broken, 0 where satisfied (before tolerance).

    Parameters
    ----------
    p_tx : (..., L, N_tx, 3)   Tx trajectory [m]
    p_rx : (..., L, N_rx, 3)   Rx trajectory [m]

    Returns
    -------
    dict with '1a_tx' (..., L, N_tx), '1a_rx' (..., L, N_rx), '1b' (..., L-1, N_tx),
    '1c' (..., L-1, N_rx), '1d' (..., L, N_tx, N_tx), '1e' (..., L, N_rx, N_rx) (upper triangle).
    """
    out = {
        '1a_tx': regions.tx.outside_m(p_tx),
        '1a_rx': regions.rx.outside_m(p_rx),
        '1b': np.maximum(np.linalg.norm(np.diff(p_tx, axis=-3), axis=-1) - geometry.max_step_tx_m, 0.0),
        '1c': np.maximum(np.linalg.norm(np.diff(p_rx, axis=-3), axis=-1) - geometry.max_step_rx_m, 0.0),
    }
    for key, p, d_min in (('1d', p_tx, geometry.d_min_tx_m), ('1e', p_rx, geometry.d_min_rx_m)):
        n = p.shape[-2]
        short = np.maximum(d_min - _pair_distances(p), 0.0)
        out[key] = short * np.triu(np.ones((n, n), dtype=bool), k=1)
    return out


def feasible(p_tx: np.ndarray, p_rx: np.ndarray, regions: Regions, geometry: GeometryConfig) -> np.ndarray:
    """(...,) bool: all of (1a)-(1e) hold within the tolerance."""
    tol = geometry.tolerance_m
    v = constraint_violations(p_tx, p_rx, regions, geometry)
    ok = np.ones(p_tx.shape[:-3], dtype=bool)
    for _key, amount in v.items():
        axes = tuple(range(p_tx.ndim - 3, amount.ndim))
        ok &= np.all(amount <= tol, axis=axes)
    return ok


def check_constraints(
    p_tx: np.ndarray, p_rx: np.ndarray, regions: Regions, geometry: GeometryConfig
) -> list[Violation]:
    """Every violated constraint of one trajectory pair, with where it fails and by how much."""
    tol = geometry.tolerance_m
    found = []
    for key, amount in constraint_violations(p_tx, p_rx, regions, geometry).items():
        constraint = key[:2]
        array = key[3:] if key.startswith('1a') else ('tx' if key in ('1b', '1d') else 'rx')
        for idx in zip(*np.nonzero(amount > tol), strict=True):
            found.append(Violation(constraint, array, int(idx[0]), tuple(int(i) for i in idx[1:]), float(amount[idx])))
    return found


def _random_points(
    region: Region, n: int, d_min: float, rng: np.random.Generator, field: str, attempts: int = 20000
) -> np.ndarray:
    """n points uniform in the region with pairwise spacing >= d_min (random sequential addition)."""
    side = region.side_m
    capacity = (int(np.floor(side / d_min + 1e-12)) + 1) ** 2 if d_min > 0 else n
    if capacity < n:
        raise MaisacInputError(
            field,
            f'large enough for {n} antennas at d_min = {d_min:g} m',
            f'a {side:.4g} m square, which holds at most {capacity}',
        )
    for _ in range(50):
        pts: list[np.ndarray] = []
        for _ in range(attempts):
            cand = np.array([rng.uniform(region.x_lo, region.x_hi), rng.uniform(region.y_lo, region.y_hi), 0.0])
            if all(np.linalg.norm(cand - q) >= d_min + 1e-9 for q in pts):
                pts.append(cand)
                if len(pts) == n:
                    return np.array(pts)
    raise MaisacInputError(
        field, f'a region where {n} antennas fit at spacing {d_min:g} m by random placement', 'placement failed'
    )


def random_static_layout(config: Config, regions: Regions, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Seeded random feasible positions, the same at every pulse (docs/model.md §7 initialisation).

    Returns
    -------
    p_tx : (L, N_tx, 3), p_rx : (L, N_rx, 3)   [m]
    """
    sc, geo = config.scenario, config.geometry
    tx = _random_points(regions.tx, sc.n_tx, geo.d_min_tx_m, rng, f'rho={regions.rho:g}: C_t')
    rx = _random_points(regions.rx, sc.n_rx, geo.d_min_rx_m, rng, f'rho={regions.rho:g}: C_r')
    L = sc.n_pulses
    return np.repeat(tx[None], L, axis=0), np.repeat(rx[None], L, axis=0)

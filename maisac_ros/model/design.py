"""A design: the beamformer W, the MA trajectories and the probing code; its maps and surrogates.

`analyse` computes the expected BS/Eve maps and all surrogates of a design - or of a batch
of candidate designs stacked on leading axes - in one vectorised pass.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace

import numpy as np

from maisac_ros.config import Config
from maisac_ros.model import channels as ch
from maisac_ros.model.bs_receiver import bs_map_model
from maisac_ros.model.ddmap import DDKernel, expected_map
from maisac_ros.model.geometry import Regions, check_constraints, random_static_layout, regions_for
from maisac_ros.model.signals import (
    EveChannels,
    PulseChannels,
    eve_channels,
    eve_model,
    probing_code,
    pulse_channels,
)
from maisac_ros.model.surrogates import MapRegions, Surrogates, dl_sinr_from_channels, surrogates

SCHEMES = ('proposed', 'b1', 'b2', 'b3')


@dataclass(frozen=True)
class Design:
    """W : (N_tx, K_dl) complex; p_tx : (L, N_tx, 3), p_rx : (L, N_rx, 3) [m]; code : (L,) complex."""

    w: np.ndarray
    p_tx: np.ndarray
    p_rx: np.ndarray
    code: np.ndarray
    rho: float
    scheme: str
    seed: int
    config_sha256: str
    metrics: dict = field(default_factory=dict, compare=False)
    #: `Config.problem_sha256` of the config it was made with ('' = unknown: a design file from
    #: before the field, a design received over ROS)
    problem_sha256: str = ''

    def with_metrics(self, metrics: dict) -> Design:
        return replace(self, metrics=metrics)

    @property
    def content_id(self) -> str:
        """A content id: the scheme and a hash of W, trajectories and code (same design -> same id)."""
        h = hashlib.sha256()
        for arr in (self.w, self.p_tx, self.p_rx, self.code):
            h.update(np.ascontiguousarray(arr).tobytes())
        return f'{self.scheme}-{h.hexdigest()[:12]}'


@dataclass(frozen=True)
class Analysis:
    """Expected maps and surrogates (batch axes lead every array).

    bs_map : (..., D, F) and eve_maps : (..., N_E, D, F), noise-free (sigma^2 term dropped).
    """

    bs_map: np.ndarray
    eve_maps: np.ndarray
    surrogates: Surrogates


def analyse_channels(
    pc: PulseChannels,
    w: np.ndarray,
    config: Config,
    kernel: DDKernel,
    regions: MapRegions | None = None,
    eve: EveChannels | None = None,
) -> Analysis:
    """Maps and surrogates from per-pulse channel vectors; pc and w broadcast over batch axes."""
    sc = config.scenario
    eve = eve_channels(sc.eve_grid_m, sc) if eve is None else eve
    bs = expected_map(bs_map_model(pc, w, sc, config.sensing.bs_receiver), kernel)
    eve_maps = expected_map(eve_model(pc, w, eve, sc), kernel)
    sur = surrogates(bs, eve_maps, dl_sinr_from_channels(pc.dl_h, w, sc), config, regions)
    return Analysis(bs, eve_maps, sur)


def analyse(
    w: np.ndarray,
    p_tx: np.ndarray,
    p_rx: np.ndarray,
    config: Config,
    kernel: DDKernel,
    regions: MapRegions | None = None,
    eve_m: np.ndarray | None = None,
) -> Analysis:
    """Maps and surrogates for a design or a batch.

    w : (..., N_tx, K); p_tx : (..., L, N_tx, 3); p_rx : (..., L, N_rx, 3); leading axes broadcast.
    eve_m defaults to the configured Eve grid.
    """
    sc = config.scenario
    eve = eve_channels(sc.eve_grid_m if eve_m is None else eve_m, sc)
    return analyse_channels(pulse_channels(p_tx, p_rx, sc), w, config, kernel, regions, eve)


def matched_beamformer(p_tx: np.ndarray, config: Config) -> np.ndarray:
    """W = [h_1 ... h_K] matched to the pulse-mean DL channels, ||W||_F^2 = P_max - P_sen."""
    sc = config.scenario
    h_mean = ch.dl_channels(p_tx, sc).mean(axis=-3)  # (..., K, N_tx)
    w = np.swapaxes(h_mean, -1, -2)  # UE sees h^H w: w ~ h
    norm = np.sqrt(np.sum(np.abs(w) ** 2, axis=(-2, -1), keepdims=True))
    return w * np.sqrt(sc.beam_budget) / norm


def design_matches(design: Design, config: Config) -> bool:
    """Whether ``design`` means the same under ``config`` as under the config it was made with:
    the same problem (`Config.problem_sha256`: scenario, geometry, sensing), however it was found.
    A design without a problem hash (a file from before it) is judged as before: by the full
    `Config.sha256`."""
    if design.problem_sha256:
        return design.problem_sha256 == config.problem_sha256
    return design.config_sha256 == config.sha256


def design_mismatch(what: str, design: Design, config: Config) -> str:
    """The warning / error text when not `design_matches`: ``what`` (e.g. 'design d.npz') was made
    for another problem, with the hashes compared."""
    if design.problem_sha256:
        return (
            f'{what} was made with another config (its scenario, geometry or sensing settings differ: '
            f'problem_sha256 {design.problem_sha256[:12]}, the loaded config has {config.problem_sha256[:12]})'
        )
    return (  # a file from before problem_sha256: every setting counts, as it always did
        f'{what} was made with another config (config_sha256 {design.config_sha256[:12]}, the loaded config '
        f'is {config.sha256[:12]})'
    )


def initial_design(config: Config, rho: float, seed: int, scheme: str = 'b1') -> Design:
    """Benchmark 1 / every scheme's start: seeded random static feasible layout, matched W."""
    regions = regions_for(rho, config.geometry)
    p_tx, p_rx = random_static_layout(config, regions, np.random.default_rng(seed))
    design = Design(
        w=matched_beamformer(p_tx, config),
        p_tx=p_tx,
        p_rx=p_rx,
        code=probing_code(config.scenario),
        rho=float(rho),
        scheme=scheme,
        seed=int(seed),
        config_sha256=config.sha256,
        problem_sha256=config.problem_sha256,
    )
    return design.with_metrics(design_report(design, config))


def power_violation(w: np.ndarray, config: Config) -> np.ndarray:
    """[||W||_F^2 + P_sen - P_max]_+ (..., ) with a relative tolerance of 1e-9."""
    sc = config.scenario
    excess = np.sum(np.abs(w) ** 2, axis=(-2, -1)) - sc.beam_budget
    return np.where(excess > 1e-9 * sc.p_max, excess, 0.0)


def design_report(
    design: Design, config: Config, kernel: DDKernel | None = None, surrogates: Surrogates | None = None
) -> dict:
    """Metrics JSON of a design: every surrogate plus its constraint status.

    kernel : the code's DD kernel if the caller has it (a replan loop checks one code's designs
    every CPI); surrogates : the design's exact surrogates in `config`'s scene if the caller has
    computed them (the gradient replan's `forward` with EXACT smoothing: `analyse`'s numbers, tested
    to 1e-9) - the constraint checks below run on them all the same.
    """
    sc = config.scenario
    if surrogates is None:
        kernel = DDKernel.build(design.code, sc) if kernel is None else kernel
        surrogates = analyse(design.w, design.p_tx, design.p_rx, config, kernel).surrogates
    regions: Regions = regions_for(design.rho, config.geometry)
    violations = check_constraints(design.p_tx, design.p_rx, regions, config.geometry)
    metrics = surrogates.to_json()
    metrics['power'] = float(np.sum(np.abs(design.w) ** 2) + sc.p_sen)
    metrics['violations'] = _violation_summary(design, config, surrogates, violations)
    metrics['feasible'] = not any(metrics['violations'].values())
    return metrics


def _violation_summary(design: Design, config: Config, sur: Surrogates, geometric: list) -> dict:
    out = {c: [str(v) for v in geometric if v.constraint == c] for c in ('1a', '1b', '1c', '1d', '1e')}
    pv = float(power_violation(design.w, config))
    out['power'] = [f'||W||^2 + P_sen exceeds P_max by {pv:.3g}'] if pv > 0 else []
    out['sinr_bs'] = (
        [f'SINR_BS {float(sur.sinr_bs_true):.4g} < {config.sensing.sinr_bs_min:g}'] if float(sur.v_bs) > 0 else []
    )
    low = np.argwhere(sur.sinr_dl < config.sensing.sinr_dl_min[None, :] * (1 - 1e-12))
    out['sinr_dl'] = [
        f'SINR_DL user {k} pulse {l}: {sur.sinr_dl[l, k]:.4g} < {config.sensing.sinr_dl_min[k]:g}' for l, k in low
    ]
    return out

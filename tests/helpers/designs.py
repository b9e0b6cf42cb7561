"""Designs the model tests are built on: a random W on a random walk of small per-pulse moves, a
translation along the target direction, a stressed scenario, three DL users, and beamformers
around a design's and the stages that score them (the beam block's objective tests)."""

from __future__ import annotations

import numpy as np

from maisac_ros.model import channels as ch
from maisac_ros.model.design import matched_beamformer
from maisac_ros.model.geometry import check_constraints, random_static_layout, regions_for
from maisac_ros.optim.stages import preserve_floors, stage_spec

STRESSED = {'scenario.rho_si': 0.2, 'scenario.ul_power': [2e-3, 1e-3], 'scenario.noise_power': 1e-2}
#: Three DL users: sums over K_dl of three terms, where the order of the additions shows
THREE_DL_USERS = {
    'scenario.dl_users_m': [[4.0, 7.0, 0.0], [5.0, -7.0, 0.0], [6.0, 2.0, 0.0]],
    'scenario.alpha_dl': [0.18, 0.16, 0.17],
    'sensing.sinr_dl_min': [0.1, 0.1, 0.1],
}


def every_stage_spec(surrogates, config) -> list:
    """The StageSpec of every stage a beam block scores: the AO's, the benchmarks' and the BCP's
    with its preserve floors from ``surrogates`` (the design the block starts from)."""
    specs = [stage_spec(name) for name in ('mws', 'hc', 'edd', 'b2_mws', 'b2', 'b3')]
    return specs + [stage_spec('bcp', preserve_floor=preserve_floors(surrogates, config))]


def beams_around(w, rng, n: int) -> list[np.ndarray]:
    """n beamformers around w (N_tx, K_dl): scaled by 0.5 ... 1.5, small and large perturbations,
    some above the power budget."""
    beams = []
    for i in range(n):
        noise = rng.standard_normal(w.shape) + 1j * rng.standard_normal(w.shape)
        beams.append(w * (0.5 + i / n) + (0.02 if i % 2 else 0.3) * noise)
    return beams


def random_dynamic_design(cfg, seed, rho=0.5, step_m=2e-3):
    """Random W at full power and a random walk of small per-pulse moves from a feasible static layout."""
    sc = cfg.scenario
    rng = np.random.default_rng(seed)
    p_tx, p_rx = random_static_layout(cfg, regions_for(rho, cfg.geometry), rng)
    walks = []
    for p in (p_tx, p_rx):
        steps = rng.uniform(-step_m, step_m, p.shape)
        steps[..., 2] = 0.0
        steps[0] = 0.0
        walks.append(p + np.cumsum(steps, axis=0))
    w = rng.standard_normal((sc.n_tx, sc.k_dl)) + 1j * rng.standard_normal((sc.n_tx, sc.k_dl))
    w *= np.sqrt(sc.p_max - sc.p_sen) / np.linalg.norm(w)
    return w, walks[0], walks[1]


def translated_design(cfg):
    """Tx on a 3x2 grid (30 mm) in the middle of C_t translated along u by lambda * 1250 Hz * T_r per
    pulse; Rx static on a grid in C_r; W matched to the mean DL channels."""
    sc = cfg.scenario
    reg = regions_for(0.5, cfg.geometry)
    u = ch.unit_vector(sc.target_m)
    step = sc.wavelength_m * 1250.0 * sc.pri_s  # 1.25 mm per pulse
    grid = np.array([[x, y, 0.0] for x in (-0.03, 0.0, 0.03) for y in (-0.015, 0.015)])
    start_tx = reg.tx.center_m + grid - 7.5 * step * u
    l = np.arange(sc.n_pulses)[:, None, None]
    p_tx = start_tx[None] + l * step * u
    p_rx = np.repeat((reg.rx.center_m + grid)[None], sc.n_pulses, axis=0)
    static_tx = np.repeat(start_tx[None], sc.n_pulses, axis=0)
    assert check_constraints(p_tx, p_rx, reg, cfg.geometry) == []
    return matched_beamformer(p_tx, cfg), p_tx, static_tx, p_rx

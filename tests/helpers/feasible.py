"""A design checked against every constraint from scratch: geometry (1a)-(1e), power, SINR_BS and
every pulse's SINR_DL, with the core's plain analysis (not the optimiser's own bookkeeping)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.design import analyse
from maisac_ros.model.geometry import check_constraints, regions_for
from maisac_ros.model.surrogates import dl_sinr
from maisac_ros.storage.design_file import load_design


def assert_feasible(d, config) -> None:
    """Every constraint from scratch: geometry, power, SINR_BS, every SINR_DL."""
    sc, sen = config.scenario, config.sensing
    assert check_constraints(d.p_tx, d.p_rx, regions_for(d.rho, config.geometry), config.geometry) == []
    assert np.sum(np.abs(d.w) ** 2) + sc.p_sen <= sc.p_max * (1 + 1e-9)
    sur = analyse(d.w, d.p_tx, d.p_rx, config, DDKernel.build(d.code, sc)).surrogates
    assert sur.sinr_bs_true >= sen.sinr_bs_min
    sinr = dl_sinr(d.w, d.p_tx, sc)
    assert sinr.shape == (sc.n_pulses, sc.k_dl)
    assert np.all(sinr >= sen.sinr_dl_min)


def assert_feasible_from_file(path: Path, config):
    """The saved design at ``path``, read back and checked from scratch; returns it."""
    d = load_design(path, config)
    assert_feasible(d, config)
    return d

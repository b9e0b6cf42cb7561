"""A design (beamformer W, MA trajectories, probing code) and its `.npz` file (SPEC §8).

`analyse` computes the expected BS/Eve maps and all surrogates of a design - or of a batch
of candidate designs stacked on leading axes - in one vectorised pass.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .config import Config
from .ddmap import DDKernel, expected_map
from .errors import MaisacInputError
from . import channels as ch
from .geometry import Regions, check_constraints, random_static_layout, regions_for
from .metrics import MapRegions, Surrogates, dl_sinr_from_channels, surrogates
from .signals import (EveChannels, PulseChannels, bs_model, eve_channels, eve_model, probing_code,
                      pulse_channels)

__all__ = ['Design', 'Analysis', 'analyse', 'analyse_channels', 'design_report', 'initial_design', 'save_design', 'load_design',
           'power_violation', 'SCHEMES']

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

    def with_metrics(self, metrics: dict) -> 'Design':
        return replace(self, metrics=metrics)


@dataclass(frozen=True)
class Analysis:
    """Expected maps and surrogates (batch axes lead every array).

    bs_map : (..., D, F) and eve_maps : (..., N_E, D, F), noise-free (sigma^2 term dropped).
    """
    bs_map: np.ndarray
    eve_maps: np.ndarray
    surrogates: Surrogates


def analyse_channels(pc: PulseChannels, w: np.ndarray, config: Config, kernel: DDKernel,
                     regions: MapRegions | None = None, eve: EveChannels | None = None) -> Analysis:
    """Maps and surrogates from per-pulse channel vectors; pc and w broadcast over batch axes."""
    sc = config.scenario
    eve = eve_channels(sc.eve_grid_m, sc) if eve is None else eve
    bs = expected_map(bs_model(pc, w, sc), kernel)
    eve_maps = expected_map(eve_model(pc, w, eve, sc), kernel)
    sur = surrogates(bs, eve_maps, dl_sinr_from_channels(pc.dl_h, w, sc), config, regions)
    return Analysis(bs, eve_maps, sur)


def analyse(w: np.ndarray, p_tx: np.ndarray, p_rx: np.ndarray, config: Config, kernel: DDKernel,
            regions: MapRegions | None = None, eve_m: np.ndarray | None = None) -> Analysis:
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
    h_mean = ch.dl_channels(p_tx, sc).mean(axis=-3)                  # (..., K, N_tx)
    w = np.swapaxes(h_mean, -1, -2)                                   # UE sees h^H w: w ~ h
    norm = np.sqrt(np.sum(np.abs(w) ** 2, axis=(-2, -1), keepdims=True))
    return w * np.sqrt(sc.p_max - sc.p_sen) / norm


def initial_design(config: Config, rho: float, seed: int, scheme: str = 'b1') -> Design:
    """Benchmark 1 / every scheme's start: seeded random static feasible layout, matched W."""
    regions = regions_for(rho, config.geometry)
    p_tx, p_rx = random_static_layout(config, regions, np.random.default_rng(seed))
    design = Design(w=matched_beamformer(p_tx, config), p_tx=p_tx, p_rx=p_rx,
                    code=probing_code(config.scenario), rho=float(rho), scheme=scheme, seed=int(seed),
                    config_sha256=config.sha256)
    return design.with_metrics(design_report(design, config))


def power_violation(w: np.ndarray, config: Config) -> np.ndarray:
    """[||W||_F^2 + P_sen - P_max]_+ (..., ) with a relative tolerance of 1e-9."""
    sc = config.scenario
    excess = np.sum(np.abs(w) ** 2, axis=(-2, -1)) + sc.p_sen - sc.p_max
    return np.where(excess > 1e-9 * sc.p_max, excess, 0.0)


def design_report(design: Design, config: Config) -> dict:
    """Metrics JSON of a design: every surrogate plus its constraint status."""
    sc = config.scenario
    kernel = DDKernel.build(design.code, sc)
    a = analyse(design.w, design.p_tx, design.p_rx, config, kernel)
    regions: Regions = regions_for(design.rho, config.geometry)
    violations = check_constraints(design.p_tx, design.p_rx, regions, config.geometry)
    metrics = a.surrogates.to_json()
    metrics['power'] = float(np.sum(np.abs(design.w) ** 2) + sc.p_sen)
    metrics['violations'] = _violation_summary(design, config, a.surrogates, violations)
    metrics['feasible'] = not any(metrics['violations'].values())
    return metrics


def _violation_summary(design: Design, config: Config, sur: Surrogates, geometric: list) -> dict:
    out = {c: [str(v) for v in geometric if v.constraint == c] for c in ('1a', '1b', '1c', '1d', '1e')}
    pv = float(power_violation(design.w, config))
    out['power'] = [f'||W||^2 + P_sen exceeds P_max by {pv:.3g}'] if pv > 0 else []
    out['sinr_bs'] = ([f'SINR_BS {float(sur.sinr_bs_true):.4g} < {config.sensing.sinr_bs_min:g}']
                      if float(sur.v_bs) > 0 else [])
    low = np.argwhere(sur.sinr_dl < config.sensing.sinr_dl_min[None, :] * (1 - 1e-12))
    out['sinr_dl'] = [f'SINR_DL user {k} pulse {l}: {sur.sinr_dl[l, k]:.4g} < {config.sensing.sinr_dl_min[k]:g}'
                      for l, k in low]
    return out


# ----------------------------------------------------------------------------- files
_FIELDS = ('W_re', 'W_im', 'P_tx', 'P_rx', 'code_re', 'code_im', 'rho', 'scheme', 'seed',
           'config_sha256', 'metrics')


def save_design(path: str | Path, design: Design) -> Path:
    """Write a design as one `.npz` (SPEC §8). Atomic: a partial file never replaces a good one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + '.part')
    with open(tmp, 'wb') as fh:
        np.savez(fh, W_re=design.w.real, W_im=design.w.imag, P_tx=design.p_tx, P_rx=design.p_rx,
                 code_re=design.code.real, code_im=design.code.imag, rho=np.float64(design.rho),
                 scheme=np.str_(design.scheme), seed=np.int64(design.seed),
                 config_sha256=np.str_(design.config_sha256), metrics=np.str_(json.dumps(design.metrics)))
    tmp.replace(path)
    return path


def load_design(path: str | Path, config: Config | None = None) -> Design:
    """Read and check a design file; a corrupt or wrong-shape file raises MaisacInputError."""
    path = Path(path)
    name = f'design file {path}'
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in _FIELDS if k not in data.files]
            if missing:
                raise MaisacInputError(name, f'an .npz with the SPEC §8 fields ({", ".join(_FIELDS)})',
                                       f'missing {", ".join(missing)}')
            arrays = {k: data[k] for k in _FIELDS}
    except MaisacInputError:
        raise
    except FileNotFoundError:
        raise MaisacInputError(name, 'an existing file', 'not found') from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise MaisacInputError(name, 'a readable .npz design', f'corrupt: {exc}') from None
    try:
        w = arrays['W_re'].astype(float) + 1j * arrays['W_im'].astype(float)
        code = arrays['code_re'].astype(float) + 1j * arrays['code_im'].astype(float)
        p_tx, p_rx = arrays['P_tx'].astype(float), arrays['P_rx'].astype(float)
        metrics = json.loads(str(arrays['metrics']))
        design = Design(w=w, p_tx=p_tx, p_rx=p_rx, code=code, rho=float(arrays['rho']),
                        scheme=str(arrays['scheme']), seed=int(arrays['seed']),
                        config_sha256=str(arrays['config_sha256']), metrics=metrics)
    except (ValueError, TypeError) as exc:
        raise MaisacInputError(name, 'fields of the SPEC §8 types', str(exc)) from None
    _check_shapes(design, name, config)
    return design


def _check_shapes(d: Design, name: str, config: Config | None) -> None:
    def need(cond: bool, fld: str, allowed: str, got: object) -> None:
        if not cond:
            raise MaisacInputError(f'{name}: {fld}', allowed, got)

    need(d.w.ndim == 2, 'W', 'a 2-D (N_tx, K_dl) array', d.w.shape)
    need(d.p_tx.ndim == 3 and d.p_tx.shape[-1] == 3, 'P_tx', 'an (L, N_tx, 3) array', d.p_tx.shape)
    need(d.p_rx.ndim == 3 and d.p_rx.shape[-1] == 3, 'P_rx', 'an (L, N_rx, 3) array', d.p_rx.shape)
    need(d.code.ndim == 1 and d.code.shape[0] == d.p_tx.shape[0], 'code', f'an (L,) = ({d.p_tx.shape[0]},) array',
         d.code.shape)
    need(d.p_rx.shape[0] == d.p_tx.shape[0], 'P_rx', f'L = {d.p_tx.shape[0]} pulses like P_tx', d.p_rx.shape)
    need(d.w.shape[0] == d.p_tx.shape[1], 'W', f'N_tx = {d.p_tx.shape[1]} rows like P_tx', d.w.shape)
    for fld, arr in (('W', d.w), ('P_tx', d.p_tx), ('P_rx', d.p_rx), ('code', d.code)):
        need(bool(np.all(np.isfinite(arr))), fld, 'finite values', 'NaN or Inf')
    need(bool(np.allclose(np.abs(d.code), 1.0, atol=1e-9)), 'code', 'unit-modulus entries', 'non-unit values')
    need(d.scheme in SCHEMES, 'scheme', 'one of ' + '|'.join(SCHEMES), d.scheme)
    need(np.isfinite(d.rho) and d.rho > 0, 'rho', 'a positive number', d.rho)
    if config is not None:
        sc = config.scenario
        want = {'W': (sc.n_tx, sc.k_dl), 'P_tx': (sc.n_pulses, sc.n_tx, 3), 'P_rx': (sc.n_pulses, sc.n_rx, 3)}
        for fld, arr in (('W', d.w), ('P_tx', d.p_tx), ('P_rx', d.p_rx)):
            need(arr.shape == want[fld], fld, f'shape {want[fld]} for the loaded config', arr.shape)

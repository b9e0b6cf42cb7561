"""Scenario and algorithm settings: YAML -> validated, frozen dataclasses.

`load_config()` reads `config/paper.yaml` (the paper's §V / Table I values plus the decisions of
docs/model.md), applies optional overrides, and validates every field: type, range, shape and
consistency. Bad values raise `MaisacInputError` naming the dotted key and the allowed range.
"""

from __future__ import annotations

import copy
import hashlib
import importlib.util
import json
import math
import sys
from collections.abc import Mapping
from dataclasses import Field, dataclass, field, fields
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from maisac_ros.errors import MaisacInputError
from maisac_ros.paths import shown
from maisac_ros.resources import require_shipped_config, shipped_config
from maisac_ros.yamlio import load_yaml

#: The BS's DD matched filter (docs/model.md §9): the paper's code reference, or the per-pulse
#: reference its own echo carries (it knows its antenna trajectories).
BS_RECEIVERS = ('matched', 'aware')

__all__ = [
    'BS_RECEIVERS',
    'EVE_POSITION_FORMS',
    'PROBLEM_SECTIONS',
    'ROBUST_AGGREGATES',
    'ROBUST_CONSTRAINTS',
    'SWERLING_MODELS',
    'Config',
    'EvaluationConfig',
    'EvePositions',
    'GeometryConfig',
    'OptimizerConfig',
    'RobustConfig',
    'Scatterer',
    'Scenario',
    'SensingConfig',
    'WorldConfig',
    'config_from_dict',
    'default_config_path',
    'load_config',
    'with_overrides',
]


#: The stages of the paper's AO (§IV), in order; `optimizer.stage_iterations` has one budget each.
AO_STAGES = ('mws', 'hc', 'edd', 'bcp')


def default_config_path() -> Path:
    """`config/paper.yaml` of a source checkout, else of an installed share/maisac_ros."""
    return require_shipped_config('paper.yaml')


@dataclass(frozen=True)
class Scenario:
    wavelength_m: float
    n_tx: int
    n_rx: int
    n_pulses: int
    pri_s: float
    p_max: float
    p_sen: float
    noise_power: float
    rho_si: float
    beta0: float
    path_loss_exponent: float
    target_reflection: float
    target_m: np.ndarray  # (3,)
    dl_users_m: np.ndarray  # (K_dl, 3)
    ul_users_m: np.ndarray  # (K_ul, 3)
    alpha_dl: np.ndarray  # (K_dl,)
    alpha_ul: np.ndarray  # (K_ul,)
    ul_power: np.ndarray  # (K_ul,)
    eve_grid_m: np.ndarray  # (N_E, 3), x-major
    delay_bins: np.ndarray  # (n_delay,) int pulse lags
    doppler_bins_hz: np.ndarray  # (n_doppler,)
    true_bin: tuple[int, float]  # (delay lag, Doppler Hz)
    dummy_bin: tuple[int, float]
    signals_before_cpi: str  # 'cyclic' | 'zero'
    echo_tx_state: str  # 'rx' | 'tx'
    code_seed: int

    @property
    def beam_budget(self) -> float:
        """||W||_F^2 allowed for the DL beams: P_max - P_sen (the sensing vector takes P_sen)."""
        return self.p_max - self.p_sen

    @property
    def k_dl(self) -> int:
        return self.dl_users_m.shape[0]

    @property
    def k_ul(self) -> int:
        return self.ul_users_m.shape[0]

    @property
    def n_eve(self) -> int:
        return self.eve_grid_m.shape[0]

    def bin_index(self, dd_bin: tuple[int, float]) -> tuple[int, int]:
        """(delay index, Doppler index) of a (lag, Hz) bin on the grid."""
        di = int(np.flatnonzero(self.delay_bins == dd_bin[0])[0])
        fi = int(np.flatnonzero(np.isclose(self.doppler_bins_hz, dd_bin[1]))[0])
        return di, fi

    @cached_property
    def true_index(self) -> tuple[int, int]:
        return self.bin_index(self.true_bin)

    @cached_property
    def dummy_index(self) -> tuple[int, int]:
        return self.bin_index(self.dummy_bin)


@dataclass(frozen=True)
class GeometryConfig:
    total_area_m2: float
    region_gap_m: float
    d_min_tx_m: float
    d_min_rx_m: float
    max_step_tx_m: float
    max_step_rx_m: float
    tolerance_m: float


@dataclass(frozen=True)
class SensingConfig:
    sinr_bs_min: float
    sinr_dl_min: np.ndarray  # (K_dl,)
    beta_th: float
    guard: tuple[int, int]  # half-widths (delay bins, Doppler bins)
    ring: tuple[int, int]  # depth of the sidelobe ring outside the guard
    omega: float
    epsilon: float
    # The BS's matched filter (docs/model.md §9): 'matched' (the paper: s_ref = ||s_sen|| c) or
    # 'aware' (the per-pulse reference of its own trajectory). It changes the designs, so it is
    # hashed - except at the paper's default, so the designs made before the option keep their hash.
    bs_receiver: str = field(default='matched', metadata={'unhashed_value': 'matched'})
    # Eve's matched-filter reference (docs/model.md §9): 'code' (the paper: she knows c) or
    # 'direct' (her own direct-path channel). Changes no design, so it stays out of the hash.
    eve_reference: str = field(default='code', metadata={'hashed': False})


@dataclass(frozen=True)
class EvaluationConfig:
    trials_per_point: int
    seed: int


@dataclass(frozen=True)
class OptimizerConfig:
    seed: int
    random_starts: int
    stage_iterations: Mapping[str, int]
    convergence_rtol: float
    n_b: int
    powell_maxiter: int
    step_m: float
    min_step_m: float
    mu_bs: float
    mu_dl: float
    weights: Mapping[str, float]
    preserve: Mapping[str, float]
    rho_list: tuple[float, ...]
    method: str = 'paper'  # 'paper' | 'gradient' (optim/gradient_method.py)
    gradient: Mapping[str, Any] = field(default_factory=dict)  # the gradient method's settings
    # A design that expects the world (docs/model.md §12), None while off (every strength 0). It
    # changes how a design is found, not what it means: in `Config.sha256` when on, never in
    # `Config.problem_sha256`; off it is not hashed, so the designs made before it keep their hash.
    robust: RobustConfig | None = field(default=None, metadata={'unhashed_value': None})
    # How the beam block evaluates a Powell point (BEAM_EVALUATIONS); 'compiled' finds another design
    # of the same method (optim/beam_kernel.py), so it is hashed, but not while it is the default.
    beam_evaluation: str = field(default='numpy', metadata={'unhashed_value': 'numpy'})
    # How the gradient method evaluates its stage objective (GRADIENT_EVALUATIONS); 'compiled' gives
    # its numbers to rounding (optim/gradient_kernel.py), so another path of L-BFGS: hashed likewise.
    gradient_evaluation: str = field(default='numpy', metadata={'unhashed_value': 'numpy'})


#: optimizer.beam.evaluation: 'numpy' (the default: `Evaluator.surrogates`'s numbers to the last bit,
#: `optim.beam_objective`) or 'compiled' (the same surrogates to rounding, ~2.5x faster a design:
#: `optim.beam_kernel`; Powell's path is sensitive to the last bit, so its design is another one).
BEAM_EVALUATIONS = ('numpy', 'compiled')
#: optimizer.gradient.evaluation: 'numpy' (the default: `StageObjective`, numpy to the last bit) or
#: 'compiled' (the same value, gradient and accept rule to rounding in one numba call, several times
#: faster a replan: `optim.gradient_kernel`; L-BFGS's path can then differ in the last digits).
GRADIENT_EVALUATIONS = ('numpy', 'compiled')


#: optimizer.robust.aggregate: each surrogate's mean over the sampled worlds, or its CVaR (the mean
#: of the ceil(cvar_alpha S) worst).
ROBUST_AGGREGATES = ('mean', 'cvar')
#: optimizer.robust.constraints: where SINR_BS and SINR_DL must meet Gamma_BS and gamma_k - in the
#: design model alone ('model', the default: the worlds shape only the objective terms), or in the
#: design model and on the worlds' aggregate ('both': the smaller of the two; it buys the BS's
#: detection with the deception, README "A design that expects the world").
ROBUST_CONSTRAINTS = ('model', 'both')


@dataclass(frozen=True)
class RobustConfig:
    """optimizer.robust: the optimiser designs against S sampled worlds (docs/model.md §12,
    `optim.robust`); on while a strength is > 0.

    position_jitter_m : float   sigma of the worlds' per-pulse x/y antenna jitter (as world.position_jitter_m)
    csi_error : float           eps of their CSI error (as world.csi_error)
    samples : int               S, the worlds, drawn once per design (common random numbers)
    aggregate : str             'mean' | 'cvar' (ROBUST_AGGREGATES)
    cvar_alpha : float          in (0, 1]: 'cvar' averages the ceil(cvar_alpha S) worst worlds of each surrogate
    constraints : str           'model' | 'both' (ROBUST_CONSTRAINTS): where the SINR constraints are met
    seed : int                  the worlds' generators: default_rng([seed, ROBUST_STREAM, impairment])
    """

    position_jitter_m: float = 0.0
    csi_error: float = 0.0
    samples: int = 32
    aggregate: str = 'mean'
    cvar_alpha: float = 0.25
    constraints: str = 'model'
    seed: int = 0

    @property
    def enabled(self) -> bool:
        return self.position_jitter_m > 0 or self.csi_error > 0

    def describe(self) -> str:
        """One line for logs and reports."""
        strengths = [f'{k}={getattr(self, k):g}' for k in ('position_jitter_m', 'csi_error') if getattr(self, k) > 0]
        how = 'mean' if self.aggregate == 'mean' else f'CVaR {self.cvar_alpha:g}'
        return (
            f'robust: {", ".join(strengths)}; {self.samples} worlds, {how}, '
            f'constraints: {self.constraints}, seed {self.seed}'
        )


#: world.swerling: 0 a steady target (the paper's), 1 its amplitude drawn per CPI / trial, 2 per pulse.
SWERLING_MODELS = (0, 1, 2)
#: The forms of world.eve_positions (docs/model.md §11).
EVE_POSITION_FORMS = 'grid | uniform:N | dense:AxB | distance:D1,D2,...'


@dataclass(frozen=True)
class Scatterer:
    """A static point scatterer of the world's clutter: where it is and its amplitude (in place of xi)."""

    position_m: np.ndarray  # (3,)
    reflectivity: complex


@dataclass(frozen=True)
class EvePositions:
    """world.eve_positions, parsed: where the Monte Carlo puts Eve (docs/model.md §11).

    kind : 'grid' (the scenario's uncertainty grid) | 'uniform' (count points uniform in R_E) |
           'dense' (shape[0] x shape[1] points over R_E's box, x-major) | 'distance' (points beyond
           R_E at these distances [m] from its centre, along the BS -> region-centre axis)
    """

    kind: str = 'grid'
    count: int = 0
    shape: tuple[int, int] = (0, 0)
    distances_m: tuple[float, ...] = ()
    text: str = 'grid'
    points_m: np.ndarray | None = field(default=None, compare=False)  # (P, 3) of 'dense' / 'distance'


@dataclass(frozen=True)
class WorldConfig:
    """The world the signals really go through (docs/model.md §11). The default is the paper's
    ideal world - exactly the design's model - and changes nothing. It changes no design either,
    so it stays out of `Config.sha256`.

    csi_error : float               eps: every believed channel h is h + eps |h| n in the world
    target_offset_m : (3,)          the world's target is at target_m + this
    position_jitter_m : float       sigma of an independent N(0, sigma^2) x/y offset per antenna, pulse, trial
    position_bias_m : float         the same, drawn once per trial / CPI (calibration error)
    port_pitch_m : float            world positions snapped to a port grid of this pitch; 0 = continuous
    eve_positions : EvePositions    where the Monte Carlo puts Eve
    clutter : tuple[Scatterer, ...] static point scatterers (zero-Doppler echoes at the BS and Eve)
    rician_k_db : float             Rician K factor [dB] of the user links; inf = pure LoS
    swerling : int                  0 | 1 | 2 (SWERLING_MODELS)
    eve_cfo_hz : float              Eve's carrier frequency offset [Hz]
    eve_phase_noise_rad : float     std of one step of Eve's per-pulse phase random walk [rad]
    rho_si : float | None           the world's residual-SI factor (None: the scenario's)
    """

    csi_error: float = 0.0
    target_offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    position_jitter_m: float = 0.0
    position_bias_m: float = 0.0
    port_pitch_m: float = 0.0
    eve_positions: EvePositions = field(default_factory=EvePositions)
    clutter: tuple[Scatterer, ...] = ()
    rician_k_db: float = math.inf
    swerling: int = 0
    eve_cfo_hz: float = 0.0
    eve_phase_noise_rad: float = 0.0
    rho_si: float | None = None

    @cached_property
    def impairments(self) -> tuple[str, ...]:
        """The keys whose value differs from the ideal world's (eve_positions aside: it changes where
        Eve is evaluated, not what the signals go through)."""
        on = (
            ('csi_error', self.csi_error > 0),
            ('target_offset_m', bool(np.any(self.target_offset_m != 0))),
            ('position_jitter_m', self.position_jitter_m > 0),
            ('position_bias_m', self.position_bias_m > 0),
            ('port_pitch_m', self.port_pitch_m > 0),
            ('clutter', bool(self.clutter)),
            ('rician_k_db', not math.isinf(self.rician_k_db)),
            ('swerling', self.swerling != 0),
            ('eve_cfo_hz', self.eve_cfo_hz != 0),
            ('eve_phase_noise_rad', self.eve_phase_noise_rad > 0),
            ('rho_si', self.rho_si is not None),
        )
        return tuple(name for name, active in on if active)

    @cached_property
    def ideal(self) -> bool:
        """True when the signals go through exactly the design's model (every impairment off)."""
        return not self.impairments

    @cached_property
    def moves_antennas(self) -> bool:
        """True when the world's antenna positions differ from the design's."""
        return self.position_jitter_m > 0 or self.position_bias_m > 0 or self.port_pitch_m > 0

    def describe(self) -> str:
        """One line: 'ideal' or each impairment's value (logs, reports)."""
        parts = []
        for name in self.impairments:
            value = getattr(self, name)
            if name == 'clutter':
                parts.append(f'clutter: {len(value)} scatterer{"s" if len(value) != 1 else ""}')
            elif name == 'target_offset_m':
                parts.append(f'target_offset_m={np.asarray(value).tolist()}')
            else:
                parts.append(f'{name}={value:g}')
        text = ', '.join(parts) if parts else 'ideal (the design model)'
        if self.eve_positions.kind != 'grid':
            text += f'; Eve at {self.eve_positions.text}'
        return text

    def to_json(self) -> dict:
        """The settings as plain values (reports)."""
        return {
            'csi_error': self.csi_error,
            'target_offset_m': np.asarray(self.target_offset_m).tolist(),
            'position_jitter_m': self.position_jitter_m,
            'position_bias_m': self.position_bias_m,
            'port_pitch_m': self.port_pitch_m,
            'eve_positions': self.eve_positions.text,
            'clutter': [
                {
                    'position_m': np.asarray(c.position_m).tolist(),
                    'reflectivity': [c.reflectivity.real, c.reflectivity.imag],
                }
                for c in self.clutter
            ],
            'rician_k_db': self.rician_k_db if math.isfinite(self.rician_k_db) else 'inf',
            'swerling': self.swerling,
            'eve_cfo_hz': self.eve_cfo_hz,
            'eve_phase_noise_rad': self.eve_phase_noise_rad,
            'rho_si': self.rho_si,
        }


@dataclass(frozen=True)
class Config:
    scenario: Scenario
    geometry: GeometryConfig
    sensing: SensingConfig
    evaluation: EvaluationConfig
    optimizer: OptimizerConfig
    raw: Mapping[str, Any] = field(repr=False, compare=False, default_factory=dict)
    # The world changes no design (docs/model.md §11): it stays out of the hash that names one.
    world: WorldConfig = field(default_factory=WorldConfig, metadata={'hashed': False})

    @cached_property
    def sha256(self) -> str:
        """Hash of the validated settings (typed values, so `1` and `1.0` for a float agree):
        identifies the designs made from them, and how they were found (`reproduce` and `sweep`
        reuse a design on disk only if it matches). The world is not part of it: it changes no
        design."""
        return _sections_sha256(self, [f.name for f in fields(self) if f.name != 'raw' and _hashed(f, self)])

    @cached_property
    def problem_sha256(self) -> str:
        """Hash of what a design means: the settings of its problem (`PROBLEM_SECTIONS`: the
        scenario, the array geometry and the sensing constraints and detectors), not how it was
        found (the optimiser's method, budgets and weights) nor how it is evaluated (Monte-Carlo
        trials and seed, the world). A design made with ``optimizer.method: gradient`` has the
        paper config's problem hash; `design_matches` compares it."""
        return _sections_sha256(self, list(PROBLEM_SECTIONS))

    @cached_property
    def world_sha256(self) -> str:
        """Hash of the world section alone (what a study over worlds keys its results by, next to
        `sha256`)."""
        text = json.dumps(self.world.to_json(), sort_keys=True, separators=(',', ':'))
        return hashlib.sha256(text.encode()).hexdigest()


#: The config sections that define a design's problem (`Config.problem_sha256`).
PROBLEM_SECTIONS = ('scenario', 'geometry', 'sensing')


def _sections_sha256(config: Config, names: list[str]) -> str:
    sections = {name: _canonical(getattr(config, name)) for name in names}
    text = json.dumps(sections, sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(text.encode()).hexdigest()


def _hashed(f: Field, owner: Any) -> bool:
    """Whether field f of a config dataclass enters the hash: not with metadata hashed=False, nor
    while it holds its metadata 'unhashed_value' (a new key's default: older hashes stay valid)."""
    if not f.metadata.get('hashed', True):
        return False
    return 'unhashed_value' not in f.metadata or getattr(owner, f.name) != f.metadata['unhashed_value']


def _canonical(value: Any) -> Any:
    if hasattr(value, '__dataclass_fields__'):
        return {f.name: _canonical(getattr(value, f.name)) for f in fields(value) if _hashed(f, value)}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Mapping):
        return {k: _canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    return value


# ----------------------------------------------------------------------------- validation
class _Section:
    """Typed accessors over one YAML mapping that raise with the full dotted key."""

    def __init__(self, data: Any, path: str):
        if not isinstance(data, Mapping):
            raise MaisacInputError(path, 'a mapping', type(data).__name__)
        self.data = data
        self.path = path
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f'{self.path}.{name}' if self.path else name

    def get(self, name: str) -> Any:
        if name not in self.data:
            raise MaisacInputError(
                self.key(name),
                'present (a config file needs only the keys it changes: `maisac --config FILE` lays it over '
                'config/paper.yaml)',
                'missing',
            )
        self.used.add(name)
        return self.data[name]

    def section(self, name: str) -> _Section:
        return _Section(self.get(name), self.key(name))

    def number(
        self, name: str, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False, hi_open: bool = False
    ) -> float:
        value = self.get(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise MaisacInputError(self.key(name), f'a finite number in {_range(lo, hi, lo_open, hi_open)}', value)
        if value < lo or (lo_open and value == lo) or value > hi or (hi_open and value == hi):
            raise MaisacInputError(self.key(name), f'in {_range(lo, hi, lo_open, hi_open)}', value)
        return float(value)

    def integer(self, name: str, lo: int = -sys.maxsize, hi: int = sys.maxsize) -> int:
        value = self.get(name)
        if isinstance(value, bool) or not isinstance(value, int):
            raise MaisacInputError(self.key(name), f'an integer in [{lo}, {hi}]', value)
        if not lo <= value <= hi:
            raise MaisacInputError(self.key(name), f'an integer in [{lo}, {hi}]', value)
        return int(value)

    def choice(self, name: str, options: tuple[str, ...]) -> str:
        value = self.get(name)
        if value not in options:
            raise MaisacInputError(self.key(name), 'one of ' + '|'.join(options), value)
        return str(value)

    def array(
        self,
        name: str,
        shape: tuple[int | None, ...],
        lo: float = -math.inf,
        hi: float = math.inf,
        lo_open: bool = False,
    ) -> np.ndarray:
        value = self.get(name)
        want = 'x'.join('N' if s is None else str(s) for s in shape)
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise MaisacInputError(self.key(name), f'a numeric array of shape ({want})', value) from None
        if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape, strict=True)):
            raise MaisacInputError(self.key(name), f'a numeric array of shape ({want})', value)
        if arr.size == 0:
            raise MaisacInputError(self.key(name), 'non-empty', value)
        if not np.all(np.isfinite(arr)) or np.any(arr < lo) or np.any(arr > hi) or (lo_open and np.any(arr == lo)):
            raise MaisacInputError(self.key(name), f'finite values in {_range(lo, hi, lo_open, False)}', value)
        arr.setflags(write=False)
        return arr

    def finish(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise MaisacInputError(self.key(extra[0]), 'a known key of ' + (self.path or 'the config'), 'unknown key')


def _range(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    return f'{"(" if lo_open else "["}{lo:g}, {hi:g}{")" if hi_open else "]"}'


def _scenario(s: _Section) -> Scenario:
    wavelength = s.number('wavelength_m', 0, 10, lo_open=True)
    n_tx = s.integer('n_tx', 1, 64)
    n_rx = s.integer('n_rx', 1, 64)
    n_pulses = s.integer('n_pulses', 2, 4096)
    pri = s.number('pri_s', 0, 1, lo_open=True)
    p_max = s.number('p_max', 0, lo_open=True)
    p_sen = s.number('p_sen', 0, p_max, lo_open=True, hi_open=True)
    noise = s.number('noise_power', 0, lo_open=True)
    rho_si = s.number('rho_si', 0, 1)
    beta0 = s.number('beta0', 0, lo_open=True)
    nu = s.number('path_loss_exponent', 0, 10, lo_open=True)
    xi = s.number('target_reflection', 0, lo_open=True)
    target = s.array('target_m', (3,))
    if np.linalg.norm(target) == 0:
        raise MaisacInputError(s.key('target_m'), 'away from the BS at the origin', target.tolist())
    dl = s.array('dl_users_m', (None, 3))
    ul = s.array('ul_users_m', (None, 3))
    alpha_dl = s.array('alpha_dl', (dl.shape[0],), lo=0, lo_open=True)
    alpha_ul = s.array('alpha_ul', (ul.shape[0],), lo=0, lo_open=True)
    ul_power = s.array('ul_power', (ul.shape[0],), lo=0)
    g = s.section('eve_grid')
    x_lim = g.array('x_m', (2,))
    y_lim = g.array('y_m', (2,))
    z = g.number('z_m')
    nx = g.integer('nx', 1, 100)
    ny = g.integer('ny', 1, 100)
    g.finish()
    xs, ys = np.linspace(x_lim[0], x_lim[1], nx), np.linspace(y_lim[0], y_lim[1], ny)
    eve = np.array([[x, y, z] for x in xs for y in ys])
    if np.any(np.linalg.norm(eve - target, axis=1) == 0):
        raise MaisacInputError(g.path, 'grid points distinct from the target', 'a point on the target')
    eve.setflags(write=False)
    delays = s.array('delay_bins', (None,), lo=0, hi=n_pulses - 1)
    if np.any(delays != np.round(delays)) or len(np.unique(delays)) != delays.size:
        raise MaisacInputError(s.key('delay_bins'), f'distinct integer lags in [0, {n_pulses - 1}]', delays.tolist())
    delays = delays.astype(int)
    delays.setflags(write=False)
    dopplers = s.array('doppler_bins_hz', (None,), lo=-0.5 / pri, hi=0.5 / pri)
    if len(np.unique(dopplers)) != dopplers.size:
        raise MaisacInputError(s.key('doppler_bins_hz'), 'distinct values', dopplers.tolist())
    bins = []
    for name in ('true_bin', 'dummy_bin'):
        pair = s.get(name)
        ok = (
            isinstance(pair, (list, tuple))
            and len(pair) == 2
            and isinstance(pair[0], int)
            and not isinstance(pair[0], bool)
            and isinstance(pair[1], (int, float))
        )
        if not ok or pair[0] not in delays or not np.any(np.isclose(dopplers, pair[1])):
            raise MaisacInputError(
                s.key(name),
                f'[lag, Doppler Hz] on the grid: lag in {delays.tolist()}, Doppler in {dopplers.tolist()}',
                pair,
            )
        bins.append((int(pair[0]), float(pair[1])))
    if bins[0] == bins[1]:
        raise MaisacInputError(s.key('dummy_bin'), 'different from true_bin', list(bins[1]))
    scenario = Scenario(
        wavelength_m=wavelength,
        n_tx=n_tx,
        n_rx=n_rx,
        n_pulses=n_pulses,
        pri_s=pri,
        p_max=p_max,
        p_sen=p_sen,
        noise_power=noise,
        rho_si=rho_si,
        beta0=beta0,
        path_loss_exponent=nu,
        target_reflection=xi,
        target_m=target,
        dl_users_m=dl,
        ul_users_m=ul,
        alpha_dl=alpha_dl,
        alpha_ul=alpha_ul,
        ul_power=ul_power,
        eve_grid_m=eve,
        delay_bins=delays,
        doppler_bins_hz=dopplers,
        true_bin=bins[0],
        dummy_bin=bins[1],
        signals_before_cpi=s.choice('signals_before_cpi', ('cyclic', 'zero')),
        echo_tx_state=s.choice('echo_tx_state', ('rx', 'tx')),
        code_seed=s.integer('code_seed', 0, 2**63 - 1),
    )
    s.finish()
    return scenario


def _geometry(s: _Section) -> GeometryConfig:
    cfg = GeometryConfig(
        total_area_m2=s.number('total_area_m2', 0, 100, lo_open=True),
        region_gap_m=s.number('region_gap_m', 0, 10),
        d_min_tx_m=s.number('d_min_tx_m', 0, 10),
        d_min_rx_m=s.number('d_min_rx_m', 0, 10),
        max_step_tx_m=s.number('max_step_tx_m', 0, 10),
        max_step_rx_m=s.number('max_step_rx_m', 0, 10),
        tolerance_m=s.number('tolerance_m', 0, 1e-3),
    )
    s.finish()
    return cfg


def _half_widths(s: _Section, name: str, lo: int) -> tuple[int, int]:
    value = s.get(name)
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v >= lo for v in value)
    ):
        raise MaisacInputError(s.key(name), f'[delay bins, Doppler bins], integers >= {lo}', value)
    return int(value[0]), int(value[1])


def _sensing(s: _Section, k_dl: int) -> SensingConfig:
    cfg = SensingConfig(
        sinr_bs_min=s.number('sinr_bs_min', 0),
        sinr_dl_min=s.array('sinr_dl_min', (k_dl,), lo=0),
        beta_th=s.number('beta_th', 0, lo_open=True),
        guard=_half_widths(s, 'guard', 0),
        ring=_half_widths(s, 'ring', 1),
        omega=s.number('omega', 0, 1),
        epsilon=s.number('epsilon', 0, 1, lo_open=True),
        bs_receiver=s.choice('bs_receiver', BS_RECEIVERS),
        eve_reference=s.choice('eve_reference', ('code', 'direct')),
    )
    s.finish()
    return cfg


def _optimizer(s: _Section) -> OptimizerConfig:
    stages = s.section('stage_iterations')
    iters = {name: stages.integer(name, 0, 1000) for name in AO_STAGES}
    stages.finish()
    beam = s.section('beam')
    n_b = beam.integer('n_b', 1, 64)
    powell = beam.integer('powell_maxiter', 1, 100000)
    beam_evaluation = _evaluation(beam, BEAM_EVALUATIONS)
    beam.finish()
    pos = s.section('position')
    step = pos.number('step_m', 0, 1, lo_open=True)
    min_step = pos.number('min_step_m', 0, step, lo_open=True)
    pos.finish()
    pen = s.section('penalties')
    mu_bs, mu_dl = pen.number('mu_bs', 0), pen.number('mu_dl', 0)
    pen.finish()
    w = s.section('weights')
    weights = {
        name: w.number(name, 0)
        for name in (
            'lambda_bs_mws',
            'lambda_e_dom',
            'lambda_e_thr',
            'lambda_e_pk',
            'true_bin_penalty',
            'lambda_wc',
            'lambda_bs_dom',
            'lambda_bs_peak',
            'lambda_bs_thr',
        )
    }
    w.finish()
    p = s.section('preserve')
    preserve = {name: p.number(name, 0, 1) for name in ('margin', 'dominance', 'threshold', 'peak')}
    p.finish()
    rho_list = s.array('rho_list', (None,), lo=0, hi=100, lo_open=True)
    method = s.choice('method', OPTIMIZER_METHODS)
    gradient_section = s.section('gradient')
    gradient_evaluation = _evaluation(gradient_section, GRADIENT_EVALUATIONS)
    gradient = _gradient(gradient_section)
    cfg = OptimizerConfig(
        seed=s.integer('seed', 0, 2**63 - 1),
        random_starts=s.integer('random_starts', 1, 100),
        stage_iterations=iters,
        convergence_rtol=s.number('convergence_rtol', 0, 1),
        n_b=n_b,
        powell_maxiter=powell,
        beam_evaluation=beam_evaluation,
        gradient_evaluation=gradient_evaluation,
        step_m=step,
        min_step_m=min_step,
        mu_bs=mu_bs,
        mu_dl=mu_dl,
        weights=weights,
        preserve=preserve,
        rho_list=tuple(float(r) for r in rho_list),
        method=method,
        gradient=gradient,
        robust=_robust(s.section('robust')) if 'robust' in s.data else None,
    )
    s.finish()
    return cfg


def _robust(r: _Section) -> RobustConfig | None:
    """optimizer.robust: every key optional (its RobustConfig default); None while every strength is 0."""
    default = RobustConfig()
    kwargs: dict[str, Any] = {}
    for name, hi in (('position_jitter_m', 1.0), ('csi_error', 10.0)):
        if name in r.data:
            kwargs[name] = r.number(name, 0, hi)
    if 'samples' in r.data:
        kwargs['samples'] = r.integer('samples', 1, 1000)
    if 'aggregate' in r.data:
        kwargs['aggregate'] = r.choice('aggregate', ROBUST_AGGREGATES)
    if 'cvar_alpha' in r.data:
        kwargs['cvar_alpha'] = r.number('cvar_alpha', 0, 1, lo_open=True)
    if 'constraints' in r.data:
        kwargs['constraints'] = r.choice('constraints', ROBUST_CONSTRAINTS)
    if 'seed' in r.data:
        kwargs['seed'] = r.integer('seed', 0, 2**63 - 1)
    r.finish()
    robust = RobustConfig(**{**{f.name: getattr(default, f.name) for f in fields(default)}, **kwargs})
    return robust if robust.enabled else None


#: optimizer.method: the paper's AO (Powell beam block + coordinate moves) or the same stages by
#: L-BFGS on analytic gradients (maisac_ros/optim/gradient_method.py).
OPTIMIZER_METHODS = ('paper', 'gradient')


def _evaluation(section: _Section, choices: tuple[str, ...]) -> str:
    """The section's `evaluation` key: numpy, or compiled when numba can be imported."""
    evaluation = section.choice('evaluation', choices)
    if evaluation == 'compiled' and importlib.util.find_spec('numba') is None:
        # numba is pinned in requirements.lock, but optional on a ROS install: said here, not mid-design
        raise MaisacInputError(
            section.key('evaluation'), 'numpy, or compiled with numba installed (pip install numba)', 'compiled'
        )
    return evaluation


def _gradient(g: _Section) -> dict[str, Any]:
    """optimizer.gradient: budgets and smoothing of the gradient method (optim.GradientSettings)."""
    its = g.section('iterations')
    iterations = {name: its.integer(name, 0, 100000) for name in AO_STAGES}
    its.finish()
    out = {
        'iterations': iterations,
        'rounds': g.integer('rounds', 1, 100),
        'psi_temperature': g.number('psi_temperature', 0, 10),
        'peak_order': g.number('peak_order', 1, 1e4),
        'hinge_temperature': g.number('hinge_temperature', 0, 10),
        'sharpen': g.number('sharpen', 1, 100),
        'penalty': g.number('penalty', 0, 1e9, lo_open=True),
        'margin': g.number('margin', 0, 0.5),
        'memory': g.integer('memory', 1, 100),
        'replan_penalty': g.number('replan_penalty', 0, 1e12, lo_open=True),
    }
    g.finish()
    return out


def _eve_positions(value: Any, key: str, sc: Scenario) -> EvePositions:
    """Parse world.eve_positions (EVE_POSITION_FORMS); the points of 'dense' and 'distance' (R_E is
    the box of the scenario's Eve grid: x and y between its extreme points, its z)."""
    spec = _eve_position_form(value, key)
    if spec.kind not in ('dense', 'distance'):
        return spec
    grid = sc.eve_grid_m
    lo, hi, z = grid.min(axis=0), grid.max(axis=0), float(grid[0, 2])
    if spec.kind == 'dense':
        xs, ys = np.linspace(lo[0], hi[0], spec.shape[0]), np.linspace(lo[1], hi[1], spec.shape[1])
        points = np.array([[x, y, z] for x in xs for y in ys])
    else:  # beyond R_E along the BS -> region-centre axis
        centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, z])
        points = centre + np.asarray(spec.distances_m)[:, None] * (centre / np.linalg.norm(centre))
    points.setflags(write=False)
    return EvePositions(spec.kind, spec.count, spec.shape, spec.distances_m, spec.text, points)


def _eve_position_form(value: Any, key: str) -> EvePositions:
    bad = MaisacInputError(key, EVE_POSITION_FORMS + ' (N, A, B integers >= 1; D > 0 metres)', value)
    if not isinstance(value, str):
        raise bad
    text = value.strip()
    kind, _, arg = text.partition(':')
    try:
        if text == 'grid':
            return EvePositions()
        if kind == 'uniform' and arg:
            count = int(arg)
            if 1 <= count <= 10**6:
                return EvePositions('uniform', count=count, text=text)
        elif kind == 'dense' and arg:
            a, b = (int(v) for v in arg.lower().split('x'))
            if 1 <= a <= 1000 and 1 <= b <= 1000:
                return EvePositions('dense', shape=(a, b), text=text)
        elif kind == 'distance' and arg:
            distances = tuple(float(v) for v in arg.split(','))
            if all(math.isfinite(d) and 0 < d <= 1e6 for d in distances):
                return EvePositions('distance', distances_m=distances, text=text)
    except ValueError:
        pass
    raise bad


def _reflectivity(value: Any, key: str) -> complex:
    """A scatterer's amplitude: a real number or [re, im]."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return complex(value)
    if (
        isinstance(value, (list, tuple))
        and len(value) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    ):
        return complex(value[0], value[1])
    raise MaisacInputError(key, 'a finite number or [re, im]', value)


def _clutter(value: Any, sc: Scenario, key: str) -> tuple[Scatterer, ...]:
    if not isinstance(value, (list, tuple)):
        raise MaisacInputError(key, 'a list of {position_m: [x, y, z], reflectivity: a}', value)
    out = []
    for i, item in enumerate(value):
        c = _Section(item, f'{key}[{i}]')
        position = c.array('position_m', (3,))
        if np.linalg.norm(position) == 0:
            raise MaisacInputError(c.key('position_m'), 'away from the BS at the origin', position.tolist())
        if np.any(np.linalg.norm(sc.eve_grid_m - position, axis=1) == 0):
            raise MaisacInputError(c.key('position_m'), 'distinct from every Eve grid point', position.tolist())
        out.append(Scatterer(position, _reflectivity(c.get('reflectivity'), c.key('reflectivity'))))
        c.finish()
    return tuple(out)


def _world(data: Any, sc: Scenario) -> WorldConfig:
    """world: every key optional (its default is the ideal world's); each validated."""
    w = _Section(data if data is not None else {}, 'world')
    default = WorldConfig()

    def has(name: str) -> bool:
        return name in w.data

    kwargs: dict[str, Any] = {}
    for name, hi in (('csi_error', 10.0), ('position_jitter_m', 1.0), ('position_bias_m', 1.0), ('port_pitch_m', 1.0)):
        if has(name):
            kwargs[name] = w.number(name, 0, hi)
    if has('eve_phase_noise_rad'):
        kwargs['eve_phase_noise_rad'] = w.number('eve_phase_noise_rad', 0, 10)
    if has('eve_cfo_hz'):
        kwargs['eve_cfo_hz'] = w.number('eve_cfo_hz', -1e9, 1e9)
    if has('target_offset_m'):
        offset = w.array('target_offset_m', (3,), lo=-1e3, hi=1e3)
        target = sc.target_m + offset
        if np.linalg.norm(target) == 0:
            raise MaisacInputError(
                w.key('target_offset_m'), 'a world target away from the BS at the origin', offset.tolist()
            )
        if np.any(np.linalg.norm(sc.eve_grid_m - target, axis=1) == 0):
            raise MaisacInputError(w.key('target_offset_m'), 'a world target off every Eve grid point', offset.tolist())
        kwargs['target_offset_m'] = offset
    if has('rician_k_db'):
        value = w.get('rician_k_db')
        if isinstance(value, str) and value.strip().lower() in ('inf', '+inf', '.inf', 'infinity'):
            value = math.inf
        ok = (
            isinstance(value, (int, float))
            and not isinstance(value, bool)
            and (value == math.inf or -100 <= value <= 100)
        )
        if not ok:
            raise MaisacInputError(
                w.key('rician_k_db'), 'a K factor in dB in [-100, 100] (K = 10^(k/10) > 0), or inf for pure LoS', value
            )
        kwargs['rician_k_db'] = float(value)
    if has('swerling'):
        value = w.get('swerling')
        if isinstance(value, bool) or value not in SWERLING_MODELS:
            raise MaisacInputError(w.key('swerling'), 'one of ' + '|'.join(map(str, SWERLING_MODELS)), value)
        kwargs['swerling'] = int(value)
    if has('rho_si') and w.get('rho_si') is not None:
        kwargs['rho_si'] = w.number('rho_si', 0, 1)
    else:
        w.used.add('rho_si')
    if has('eve_positions'):
        kwargs['eve_positions'] = _eve_positions(w.get('eve_positions'), w.key('eve_positions'), sc)
    if has('clutter'):
        kwargs['clutter'] = _clutter(w.get('clutter') or [], sc, w.key('clutter'))
    points = kwargs.get('eve_positions', default.eve_positions).points_m
    if points is not None:  # Eve's points off the target and the scatterers (their gains are 1/d)
        target = sc.target_m + kwargs.get('target_offset_m', default.target_offset_m)
        others = [('the (world) target', target)] + [
            (f'clutter[{i}]', c.position_m) for i, c in enumerate(kwargs.get('clutter', ()))
        ]
        for name, where in others + [('the BS at the origin', np.zeros(3))]:
            if np.any(np.linalg.norm(points - where, axis=1) == 0):
                raise MaisacInputError(
                    w.key('eve_positions'), f'points distinct from {name}', kwargs['eve_positions'].text
                )
    w.finish()
    return WorldConfig(**{**{f.name: getattr(default, f.name) for f in fields(default)}, **kwargs})


def _merge(base: dict, overrides: Mapping[str, Any]) -> dict:
    """Apply {'scenario.p_sen': 0.3} style (dotted) or nested overrides to a copy of base."""
    out = copy.deepcopy(base)
    for key, value in overrides.items():
        if isinstance(value, Mapping) and '.' not in key and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
            continue
        node = out
        parts = key.split('.')
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise MaisacInputError(key, 'a key path that exists in the config', 'unknown section')
            node = node[part]
        node[parts[-1]] = value
    return out


def config_from_dict(data: Mapping[str, Any]) -> Config:
    """Validate a config mapping (the parsed YAML) into a frozen `Config`."""
    root = _Section(data, '')
    scenario = _scenario(root.section('scenario'))
    geometry = _geometry(root.section('geometry'))
    sensing = _sensing(root.section('sensing'), scenario.k_dl)
    ev = root.section('evaluation')
    evaluation = EvaluationConfig(
        trials_per_point=ev.integer('trials_per_point', 1, 10**7), seed=ev.integer('seed', 0, 2**63 - 1)
    )
    ev.finish()
    optimizer = _optimizer(root.section('optimizer'))
    if optimizer.n_b < scenario.k_dl + 2 or optimizer.n_b > scenario.n_tx:
        raise MaisacInputError(
            'optimizer.beam.n_b', f'in [K_dl + 2, N_tx] = [{scenario.k_dl + 2}, {scenario.n_tx}]', optimizer.n_b
        )
    world = _world(data.get('world'), scenario) if 'world' in data else WorldConfig()
    root.used.add('world')
    root.finish()
    return Config(scenario, geometry, sensing, evaluation, optimizer, raw=json.loads(json.dumps(data)), world=world)


def _read_yaml(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """Parse a config file; `extends: other.yaml` deep-merges it over another: ``other.yaml``
    beside the file, else the shipped ``config/other.yaml`` (so ``extends: paper.yaml`` works
    from any folder)."""
    try:
        data = load_yaml(path.read_text())
    except OSError as exc:
        raise MaisacInputError('config', 'a readable YAML file', f'{shown(path)}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise MaisacInputError('config', 'valid YAML', f'{shown(path)}: {str(exc).splitlines()[0]}') from None
    if data is None:  # an empty file: no change to the defaults
        data = {}
    if not isinstance(data, dict):
        raise MaisacInputError('config', 'a YAML mapping', shown(path))
    base = data.pop('extends', None)
    if base is None:
        return data
    base_path = (path.parent / str(base)).resolve()
    if not base_path.is_file():
        shipped = shipped_config(str(base)) if '/' not in str(base) else None
        if shipped is None:
            raise MaisacInputError(
                f'{shown(path)}: extends',
                f'a config file beside it or a shipped one ({", ".join(shipped_config_names())})',
                str(base),
            )
        base_path = shipped.resolve()
    if base_path in chain or base_path == path.resolve():
        raise MaisacInputError('extends', 'a chain of config files without a cycle', str(base))
    return _merge(_read_yaml(base_path, chain + (path.resolve(),)), data)


def shipped_config_names() -> list[str]:
    """The scenario files shipped in config/ (every ``*.yaml`` but the ROS params file)."""
    folder = default_config_path().parent
    return sorted(p.name for p in folder.glob('*.yaml') if p.name != 'emulator.yaml')


def load_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> Config:
    """Load and validate a YAML config, with optional overrides.

    A config file holds only the keys it changes: it is laid over the shipped
    `config/paper.yaml` (every value of the paper's §V / Table I), as ``--set`` is. It may start
    from another file instead with ``extends: other.yaml`` (beside it, or a shipped one). A full
    file gives the same config as before; the config hash is of the validated settings, so a
    file that sets one key and ``--set`` of that key are the same config. Overrides use dotted
    keys, e.g. ``{'scenario.p_sen': 0.3}``.
    """
    data = _read_yaml(default_config_path())
    if path is not None:
        data = _merge(data, _read_yaml(Path(path)))
    if overrides:
        data = _merge(data, overrides)
    return config_from_dict(data)


def with_overrides(config: Config, overrides: Mapping[str, Any]) -> Config:
    """`config` with dotted-key overrides (as `load_config` takes them) applied and validated again."""
    return config_from_dict(_merge(dict(config.raw), overrides))

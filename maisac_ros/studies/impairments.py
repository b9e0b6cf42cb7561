"""The impairments the robustness study sweeps: each a one-parameter family of worlds (docs/model.md §11).

An `Impairment` maps a *strength* (a number in its own unit) to the overrides of the config's
``world:`` section that make that world, with every other world key left as the config has it
(default: the paper's ideal world). Its default grid runs from the ideal point (the strength at
which the world is the design's model: 0, or 1 for a factor) into the range where the deception
is known to fail, in physically meaningful steps (README "Outside the paper's assumptions").

Where a world key is not itself a scalar strength, the family is decided here:

* ``target_cross_m`` / ``target_range_m`` - ``world.target_offset_m`` of this length across the
  BS-target line (in the x-y plane, toward +y: the counter-clockwise normal of the line seen from
  above) or along it (away from the BS). Across moves the target's direction (an angle error of
  atan(d / |p_T|)), along it only its range and gains;
* ``rician`` - the scattered share f = 1 / (K + 1) of the user links' power (0 = pure LoS, the
  paper's; 0.5 = K = 0 dB): ``world.rician_k_db = 10 log10((1 - f) / f)``;
* ``clutter`` - the example street scene of ``config/world_clutter.yaml`` (a lamp pole and three
  wall patches) with every reflectivity times the strength (1 = the scene as shipped, 0 = none);
* ``rho_si`` - the world's residual SI as a factor of the scenario's ``rho_si`` (1 = the design's);
* ``swerling`` - the fluctuation model 0, 1, 2 (categorical: no interpolation between them).

``world.eve_positions`` is not a strength (it moves where Eve is evaluated; the ideal point, the
grid, is not one of its distances), so it is not an impairment of the study.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from maisac_ros.config import Config, load_config, with_overrides
from maisac_ros.errors import MaisacInputError
from maisac_ros.resources import require_shipped_config

__all__ = [
    'IMPAIRMENTS',
    'Impairment',
    'clutter_scene',
    'parse_impairments',
    'parse_strengths',
    'strengths_of',
    'world_config',
]

#: The shipped clutter scene the ``clutter`` impairment scales.
CLUTTER_SCENE_FILE = 'world_clutter.yaml'
_SCENE: list[dict] = []


def clutter_scene() -> list[dict]:
    """The scatterers of ``config/world_clutter.yaml`` (its ``world.clutter`` list, as YAML values)."""
    if not _SCENE:
        _SCENE.extend(load_config(require_shipped_config(CLUTTER_SCENE_FILE)).raw['world']['clutter'])
    return [dict(s) for s in _SCENE]


def _scaled_reflectivity(value: Any, factor: float) -> Any:
    if isinstance(value, (list, tuple)):  # [re, im]
        return [factor * float(v) for v in value]
    return factor * float(value)


@dataclass(frozen=True)
class Impairment:
    """One family of worlds, indexed by a strength.

    name : str                  the study's name of it (``--impairments``)
    world_key : str             the ``world:`` key it sets
    unit : str                  the strength's unit ('m', 'Hz', 'rad', '' for a ratio)
    label : str                 what the strength is, for axes and tables
    grid : tuple of float       default strengths, ascending, the ideal point first
    ideal : float               the strength at which the world is the design's model
    lo, hi : float              the allowed strengths (closed interval)
    scale, display_unit         figures and tables show strength * scale in display_unit (m -> mm)
    categorical : bool          the strengths are cases, not a continuum (no interpolation)
    log_x : bool                draw the strength axis logarithmically
    to_world : callable         (strength, config) -> world overrides ({'world.KEY': value})
    meaning : str               one sentence: what a strength means physically
    """

    name: str
    world_key: str
    unit: str
    label: str
    grid: tuple[float, ...]
    ideal: float
    lo: float
    hi: float
    to_world: Callable[[float, Config], dict[str, Any]]
    meaning: str
    scale: float = 1.0
    display_unit: str = ''
    categorical: bool = False
    log_x: bool = False

    def overrides(self, strength: float, config: Config) -> dict[str, Any]:
        """The world overrides of this strength (laid over the config's own world)."""
        return self.to_world(float(strength), config)

    def display(self, strength: float) -> float:
        """The strength in the unit figures and tables show."""
        return float(strength) * self.scale

    @property
    def axis_label(self) -> str:
        unit = self.display_unit or self.unit
        return f'{self.label} [{unit}]' if unit else self.label

    def allowed(self) -> str:
        if self.categorical:
            return 'cases out of ' + ','.join(f'{v:g}' for v in self.grid)
        unit = f' {self.unit}' if self.unit else ''
        return f'numbers in [{self.lo:g}, {self.hi:g}]{unit}, distinct'


def _key(world_key: str) -> Callable[[float, Config], dict[str, Any]]:
    return lambda s, _config: {f'world.{world_key}': s}


def _target_offset(along: bool) -> Callable[[float, Config], dict[str, Any]]:
    def to_world(s: float, config: Config) -> dict[str, Any]:
        target = np.asarray(config.scenario.target_m, dtype=float)
        u = np.array([target[0], target[1], 0.0]) / math.hypot(target[0], target[1])
        direction = u if along else np.array([-u[1], u[0], 0.0])
        # + 0.0: no -0.0 at s = 0 (it would hash as another world than the ideal one)
        return {'world.target_offset_m': (s * direction + 0.0).tolist()}

    return to_world


def _rician(f: float, _config: Config) -> dict[str, Any]:
    return {'world.rician_k_db': math.inf if f == 0 else 10 * math.log10((1 - f) / f)}


def _clutter(factor: float, _config: Config) -> dict[str, Any]:
    if factor == 0:
        return {'world.clutter': []}
    scene = [
        {'position_m': list(s['position_m']), 'reflectivity': _scaled_reflectivity(s['reflectivity'], factor)}
        for s in clutter_scene()
    ]
    return {'world.clutter': scene}


def _rho_si(factor: float, config: Config) -> dict[str, Any]:
    return {'world.rho_si': None if factor == 1 else factor * config.scenario.rho_si}


def _swerling(case: float, _config: Config) -> dict[str, Any]:
    return {'world.swerling': int(case)}


#: The study's impairments, in the order of its tables.
IMPAIRMENTS: dict[str, Impairment] = {
    imp.name: imp
    for imp in (
        Impairment(
            'position_jitter',
            'position_jitter_m',
            'm',
            'antenna position jitter sigma (per pulse)',
            (0.0, 0.25e-3, 0.5e-3, 0.75e-3, 1e-3, 1.25e-3, 1.5e-3, 2e-3, 3e-3),
            0.0,
            0.0,
            0.05,
            _key('position_jitter_m'),
            'every antenna of both arrays misplaced by N(0, sigma^2) on x and y at every pulse (lambda = 10 mm)',
            scale=1e3,
            display_unit='mm',
        ),
        Impairment(
            'position_bias',
            'position_bias_m',
            'm',
            'antenna calibration bias sigma (per CPI)',
            (0.0, 0.25e-3, 0.5e-3, 1e-3, 1.5e-3, 2e-3, 3e-3, 5e-3),
            0.0,
            0.0,
            0.05,
            _key('position_bias_m'),
            'every antenna offset by N(0, sigma^2) on x and y, drawn once per CPI and held for its pulses',
            scale=1e3,
            display_unit='mm',
        ),
        Impairment(
            'port_pitch',
            'port_pitch_m',
            'm',
            'port grid pitch',
            (0.0, 0.5e-3, 1e-3, 2e-3, 3e-3, 4e-3, 5e-3, 7.5e-3, 10e-3),
            0.0,
            0.0,
            0.05,
            _key('port_pitch_m'),
            'fluid-antenna ports: every position snapped to a square grid of this pitch (5 mm = lambda / 2)',
            scale=1e3,
            display_unit='mm',
        ),
        Impairment(
            'csi_error',
            'csi_error',
            '',
            'relative CSI error eps',
            (0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0),
            0.0,
            0.0,
            10.0,
            _key('csi_error'),
            "each channel element h is h + eps |h| n, n ~ CN(0, 1): the estimate's NMSE is 20 log10(eps) dB",
        ),
        Impairment(
            'target_cross',
            'target_offset_m',
            'm',
            'target offset across the line of sight',
            (0.0, 0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5),
            0.0,
            0.0,
            5.0,
            _target_offset(along=False),
            'the target this far beside where the BS believes it (toward +y): a pointing error of atan(d / 8.25 m)',
        ),
        Impairment(
            'target_range',
            'target_offset_m',
            'm',
            'target offset along the line of sight',
            (0.0, 0.25, 0.5, 1.0, 2.0, 4.0),
            0.0,
            0.0,
            20.0,
            _target_offset(along=True),
            'the target this much farther than the BS believes, in its direction (gains change, not the direction)',
        ),
        Impairment(
            'rician',
            'rician_k_db',
            '',
            'scattered share of the user links 1 / (K + 1)',
            (0.0, 0.05, 0.1, 0.2, 0.33, 0.5, 0.67, 0.9),
            0.0,
            0.0,
            0.99,
            _rician,
            'Rician DL/UL user links with K = (1 - f) / f (f = 0.5: K = 0 dB); pure LoS at 0',
        ),
        Impairment(
            'swerling',
            'swerling',
            '',
            'target fluctuation (Swerling case)',
            (0.0, 1.0, 2.0),
            0.0,
            0.0,
            2.0,
            _swerling,
            '0 a steady target, 1 its amplitude ~ CN(0, 1) drawn per CPI, 2 drawn per pulse',
            categorical=True,
        ),
        Impairment(
            'clutter',
            'clutter',
            '',
            'clutter scene reflectivity (x config/world_clutter.yaml)',
            (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0),
            0.0,
            0.0,
            100.0,
            _clutter,
            "the example street scene's four static scatterers (pole, wall) with their reflectivities times this",
        ),
        Impairment(
            'eve_cfo',
            'eve_cfo_hz',
            'Hz',
            "Eve's carrier frequency offset",
            (0.0, 50.0, 100.0, 150.0, 200.0, 250.0, 300.0, 400.0, 625.0),
            0.0,
            0.0,
            1e6,
            _key('eve_cfo_hz'),
            "Eve's oscillator off by this (625 Hz = one Doppler bin = 0.021 ppm of 30 GHz)",
        ),
        Impairment(
            'eve_phase_noise',
            'eve_phase_noise_rad',
            'rad',
            "Eve's phase noise (random-walk step per pulse)",
            (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.75, 1.0, 1.5),
            0.0,
            0.0,
            math.pi,
            _key('eve_phase_noise_rad'),
            "Eve's receiver phase a random walk with this standard deviation per pulse (T_r = 0.1 ms)",
        ),
        Impairment(
            'rho_si',
            'rho_si',
            '',
            'residual SI (x scenario.rho_si)',
            (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0),
            1.0,
            0.0,
            500.0,
            _rho_si,
            "the world's residual self-interference factor, as a multiple of the design's scenario.rho_si",
            log_x=True,
        ),
    )
}


def parse_impairments(text: str | None, option: str = '--impairments') -> tuple[Impairment, ...]:
    """'position_jitter,csi_error' -> those impairments (None: all of `IMPAIRMENTS`), distinct names."""
    if text is None:
        return tuple(IMPAIRMENTS.values())
    names = [n.strip() for n in text.split(',')]
    if not names or any(n not in IMPAIRMENTS for n in names) or len(set(names)) != len(names):
        raise MaisacInputError(option, 'distinct names out of ' + ','.join(IMPAIRMENTS), text)
    return tuple(IMPAIRMENTS[n] for n in names)


def parse_strengths(
    specs: Sequence[str], impairments: Sequence[Impairment], option: str = '--strengths'
) -> dict[str, tuple[float, ...]]:
    """``['position_jitter=0,0.001,0.002']`` -> {name: ascending strengths, the ideal point included}.

    Each name must be one of `impairments`, given once; the values numbers in the impairment's
    allowed range (its cases for a categorical one), distinct. An impairment not named keeps its
    default grid (not in the result).
    """
    chosen = {imp.name: imp for imp in impairments}
    out: dict[str, tuple[float, ...]] = {}
    for spec in specs:
        name, sep, values_text = spec.partition('=')
        name = name.strip()
        if not sep or not name or not values_text.strip():
            raise MaisacInputError(option, 'NAME=V1,V2,... with NAME an impairment of the study', spec)
        if name not in chosen:
            raise MaisacInputError(f'{option} {name}', 'an impairment of --impairments: ' + ','.join(chosen), spec)
        if name in out:
            raise MaisacInputError(f'{option} {name}', 'given once', spec)
        imp = chosen[name]
        try:
            values = [float(v) for v in values_text.split(',')]
        except ValueError:
            raise MaisacInputError(f'{option} {name}', imp.allowed(), values_text) from None
        bad = [
            v
            for v in values
            if not math.isfinite(v) or not imp.lo <= v <= imp.hi or (imp.categorical and v not in imp.grid)
        ]
        if bad or len(set(values)) != len(values):
            raise MaisacInputError(f'{option} {name}', imp.allowed(), values_text)
        out[name] = tuple(sorted(set(values) | {imp.ideal}))
    return out


def world_config(config: Config, impairment: Impairment, strength: float, option: str = '--strengths') -> Config:
    """`config` with the impairment's world at this strength (validated; a refusal names the impairment)."""
    try:
        return with_overrides(config, impairment.overrides(strength, config))
    except MaisacInputError as err:
        raise MaisacInputError(
            f'{option} {impairment.name}={strength:g} -> {err.field}', err.allowed, err.got
        ) from None


def strengths_of(impairments: Sequence[Impairment], chosen: Mapping[str, tuple[float, ...]]) -> dict[str, tuple]:
    """Each impairment's strengths: the user's (`parse_strengths`) or its default grid."""
    return {imp.name: chosen.get(imp.name, imp.grid) for imp in impairments}

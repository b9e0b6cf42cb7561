"""Declared node parameters as data (no rclpy): `Param` (default, description, range) and the sets
every node shares. A node declares them through rclpy (`maisac_ros.ros.node.ParamNode`, the
descriptor: `maisac_ros.ros.params.descriptor`); `maisac launch` checks a run's values against
the same specs before any node starts (`maisac_ros.commands.preflight`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from maisac_ros.errors import ParameterError

TIMING_MODES = ('lockstep', 'free')
#: How the per-pulse streams travel (docs/ros.md "Transports", `maisac_ros.graph.topics.transported`).
TRANSPORTS = ('pulse', 'cpi')


@dataclass(frozen=True)
class Param:
    """A node parameter: default, description, optional range/choices; read-only unless dynamic.

    ``path``: a file path, ``'in'`` (read: must exist) or ``'out'`` (written); `maisac launch`
    makes such a value absolute against the caller's working directory before any node starts
    (the nodes run in the project root) and checks it (`maisac_ros.commands.preflight`).
    """

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    dynamic: bool = False
    path: str | None = None

    @property
    def _float_list(self) -> bool:
        return isinstance(self.default, list) and bool(self.default) and isinstance(self.default[0], float)

    @property
    def is_float(self) -> bool:
        """A float or a float-array parameter (integers given for it are coerced to floats)."""
        return isinstance(self.default, float) or self._float_list

    def allowed(self) -> str:
        if self.choices:
            return 'one of ' + '|'.join(self.choices)
        kind = {bool: 'a bool', int: 'an integer', float: 'a number', str: 'a string'}.get(
            type(self.default), f'a {type(self.default).__name__}'
        )
        if isinstance(self.default, list):
            kind = 'a list of ' + ('strings' if self.default and isinstance(self.default[0], str) else 'numbers')

        def num(v: float) -> str:
            return str(int(v)) if isinstance(self.default, int) else f'{v:g}'

        if self.lo is not None and self.hi is not None:
            return f'{kind} in [{num(self.lo)}, {num(self.hi)}]'
        if self.lo is not None:
            return f'{kind} >= {num(self.lo)}'
        if self.hi is not None:
            return f'{kind} <= {num(self.hi)}'
        return kind

    def coerce(self, value: Any, field: str) -> Any:
        """A value as rclpy hands it -> the spec's Python type (int -> float for float params;
        arrays -> lists); ParameterError naming ``field`` if it cannot be."""
        if isinstance(self.default, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(field, self.allowed(), value)
            return float(value)
        if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
            value = list(value)
        if self._float_list:
            if not isinstance(value, list) or any(
                isinstance(v, bool) or not isinstance(v, (int, float)) for v in value
            ):
                raise ParameterError(field, self.allowed(), value)
            value = [float(v) for v in value]
        return value

    def validate(self, value: Any, field: str) -> Any:
        """A value from a params file or ``-p`` (no rclpy): the type rclpy would accept, coerced
        (`coerce`) and in range (`check`); ParameterError naming ``field`` otherwise."""
        default = self.default
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, int):
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif isinstance(default, str):
            ok = isinstance(value, str)
        elif isinstance(default, list) and default and isinstance(default[0], str):
            ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
        else:
            ok = True  # floats and float lists: `coerce` checks them
        if not ok:
            raise ParameterError(field, self.allowed(), value)
        value = self.coerce(value, field)
        if self.check(value):
            raise ParameterError(field, self.allowed(), value)
        return value

    def check(self, value: Any) -> str | None:
        """None if ``value`` is allowed, else the reason (rclpy checks types and ranges too)."""
        if self.choices and value not in self.choices:
            return f'must be {self.allowed()} (got {value!r})'
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                return f'must be finite (got {value!r})'
            if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
                return f'must be {self.allowed()} (got {value!r})'
        if isinstance(value, (list, tuple)) and any(isinstance(v, float) and not math.isfinite(v) for v in value):
            return f'must hold finite values (got {list(value)!r})'
        return None


#: Parameters every emulator node declares (so one ``/**`` block of a params file fits all).
COMMON_PARAMS = (
    Param('config_file', '', "scenario YAML; '' = config/paper.yaml", path='in'),
    Param('config_overrides', '', "YAML mapping of dotted config keys, e.g. '{scenario.p_sen: 0.3}'; '' = none"),
    Param(
        'timing',
        'lockstep',
        'lockstep: CPI k starts after every consumer finished CPI k-1 and design k '
        'exists (deterministic); free: as fast as possible / at rate_factor, latest design',
        choices=TIMING_MODES,
    ),
    Param(
        'transport',
        'pulse',
        'pulse: one message per pulse per topic; cpi: one per CPI per topic (/maisac/cpi/...), the same values',
        choices=TRANSPORTS,
    ),
    Param('seed', 2026, 'run seed of the per-CPI DL/UL symbol and noise streams (bs_tx, channel)', lo=0, hi=2**63 - 1),
    Param(
        'run_id',
        '',
        "the run this node belongs to: it uses only that run's messages and counts the others (storage/runs.py); "
        "'' = join the run of the first message heard. The launchers give every run a fresh one",
    ),
)


#: The subscribers each writer of an emulator node must have matched before the node announces
#: ready (bs_tx: before CPI 0); the launcher fills it from the graph (`ros.matching`).
READY_SUBSCRIBERS = Param(
    'ready_subscribers',
    [''],
    "'TOPIC=NODE[,NODE...]' entries: before announcing ready, this node's publisher on TOPIC waits until "
    "it reaches every subscriber the graph shows there, these nodes' included (maisac launch sets it); "
    "[''] = no wait",
)

#: What every emulator node declares besides its own parameters.
EMULATOR_PARAMS = (*COMMON_PARAMS, READY_SUBSCRIBERS)


def cpi_assembly_params(what: str) -> tuple[Param, Param]:
    """The two parameters of every node that assembles CPIs from per-pulse `what` messages."""
    return (
        Param(
            'cpi_timeout_s',
            2.0,
            f'close a CPI as incomplete after this long without {what} for it [s]',
            lo=0.01,
            hi=3600.0,
        ),
        Param('max_open_cpis', 3, f'close CPI k as incomplete once {what}s of CPI k + this arrive', lo=1, hi=1000),
    )


def eve_position_params():
    """Where Eve actually is at CPI 0 (the channel's; the viz node's, to draw her:
    `maisac_ros.model.scene.eve_start`)."""
    return [
        Param(
            'eve_grid_index',
            0,
            "Eve's actual location: this point of the uncertainty grid (x-major); -1 = use eve_position_m",
            lo=-1,
            hi=10**6,
        ),
        Param('eve_position_m', [14.0, 0.0, 0.0], "Eve's actual location (x, y, z) [m] when eve_grid_index = -1"),
    ]


def motion_params(with_eve: bool):
    """The motion parameters (channel: with Eve's velocity; optimizer: without - it does not know her)."""
    params = [
        Param('target_velocity_mps', [0.0, 0.0, 0.0], 'target velocity (vx, vy, vz) [m/s], applied per CPI'),
        Param(
            'dl_users_velocity_mps',
            [0.0, 0.0, 0.0],
            'DL users velocity [m/s]: 3 values (all users) or 3 K_dl values (user-major)',
        ),
        Param(
            'ul_users_velocity_mps',
            [0.0, 0.0, 0.0],
            'UL users velocity [m/s]: 3 values (all users) or 3 K_ul values (user-major)',
        ),
        Param('cpi_period_s', 0.0, 'simulated time between CPI starts for the motion [s]; 0 = L T_r', lo=0.0),
    ]
    if with_eve:
        params.append(Param('eve_velocity_mps', [0.0, 0.0, 0.0], "Eve's velocity (vx, vy, vz) [m/s]"))
    return params

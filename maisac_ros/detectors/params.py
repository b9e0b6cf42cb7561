"""A detector's declared parameters: name, default, range (`DetectorParam`), and their check.

One syntax reaches them everywhere: ``maisac launch -p eve_<detector>.<param>=V``, ``maisac league
--param <detector>.<param>=V``, the node ``eve_detector --ros-args -p detector:=<detector> -p
<param>:=V`` (and ``detector_params`` JSON, as before). Every value is checked against the
declaration (`check_detector_params`): an unknown name or a value out of range is one line naming
``<prefix>.<param>`` and what is allowed. A detector declares them as the class attribute
``parameters`` (a tuple of `DetectorParam`); a plug-in without it gets them from its constructor's
signature (`signature_params`: the defaults' types, no range).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from maisac_ros.errors import MaisacInputError

__all__ = ['KINDS', 'DetectorParam', 'check_detector_params', 'signature_params']

#: number: a finite float; integer; choice: one of ``choices``; pair: two integers (>= lo);
#: text: any string
KINDS = ('number', 'integer', 'choice', 'pair', 'text')


@dataclass(frozen=True)
class DetectorParam:
    """One parameter of a detector. ``default`` None: the factory sets it (e.g. from the config)."""

    name: str
    kind: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f'DetectorParam {self.name}: kind must be one of {KINDS}, not {self.kind!r}')

    def allowed(self) -> str:
        """``a number in (0, 1)``, ``one of delay|both``, ``two integers >= 0`` ..."""
        if self.kind == 'choice':
            return 'one of ' + '|'.join(self.choices)
        if self.kind == 'text':
            return 'a string'
        if self.kind == 'pair':
            return 'two integers' + ('' if self.lo is None else f' >= {self.lo:g}') + ', e.g. [1, 1]'
        kind = 'a number' if self.kind == 'number' else 'an integer'
        lo, hi = self.lo, self.hi
        if lo is not None and hi is not None:
            return f'{kind} in {"(" if self.lo_open else "["}{lo:g}, {hi:g}{")" if self.hi_open else "]"}'
        if lo is not None:
            return f'{kind} {">" if self.lo_open else ">="} {lo:g}'
        if hi is not None:
            return f'{kind} {"<" if self.hi_open else "<="} {hi:g}'
        return kind if self.kind == 'integer' else 'a finite number'

    def _in_range(self, v: float) -> bool:
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            return False
        return not (self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi)))

    def validate(self, value: Any, field: str) -> Any:
        """``value`` as the detector takes it (a float, an int, a str, a 2-tuple of ints), or
        MaisacInputError naming ``field`` and `allowed`."""

        given = value

        def bad() -> MaisacInputError:
            shown = list(given) if isinstance(given, tuple) or type(given).__name__ == 'array' else given
            return MaisacInputError(field, self.allowed(), shown)

        if self.kind == 'text':
            if not isinstance(value, str):
                raise bad()
            return value
        if self.kind == 'choice':
            if value not in self.choices:
                raise bad()
            return str(value)
        if self.kind == 'pair':
            try:
                items = list(value)
            except TypeError:
                raise bad() from None
            if len(items) != 2 or not all(
                (isinstance(v, int) and not isinstance(v, bool)) or (isinstance(v, float) and v.is_integer())
                for v in items
            ):
                raise bad()
            pair = (int(items[0]), int(items[1]))
            if self.lo is not None and min(pair) < self.lo:
                raise bad()
            return pair
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad()
        if self.kind == 'integer':
            if isinstance(value, float) and not value.is_integer():
                raise bad()
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise bad()
        if not self._in_range(value):
            raise bad()
        return value


def signature_params(target: Callable, skip: int = 0) -> tuple[DetectorParam, ...]:
    """Parameters of a constructor or factory without declarations: its keyword parameters (after
    ``skip`` leading positionals), kinds from their defaults (no default: a number), no range."""
    out = []
    for p in list(inspect.signature(target).parameters.values())[skip:]:
        if p.kind not in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
            continue
        default = None if p.default is p.empty else p.default
        if isinstance(default, bool) or default is None or isinstance(default, float):
            kind = 'number'
        elif isinstance(default, int):
            kind = 'integer'
        elif isinstance(default, str):
            kind = 'text'
        elif isinstance(default, tuple | list) and len(default) == 2:
            kind = 'pair'
        else:
            kind = 'number'
        out.append(DetectorParam(p.name, kind, default, f'{p.name} of {getattr(target, "__name__", "the detector")}'))
    return tuple(out)


def check_detector_params(
    detector: str, declared: Sequence[DetectorParam], params: Mapping[str, Any], prefix: str | None = None
) -> dict[str, Any]:
    """``params`` checked against ``declared`` and converted (`DetectorParam.validate`); errors name
    ``<prefix>.<param>`` (default prefix: the detector's name)."""
    prefix = prefix or detector
    by_name = {p.name: p for p in declared}
    out = {}
    for key, value in params.items():
        if key not in by_name:
            names = ', '.join(by_name) if by_name else 'none'
            raise MaisacInputError(f'{prefix}.{key}', f'a parameter of the {detector} detector ({names})', 'unknown')
        out[key] = by_name[key].validate(value, f'{prefix}.{key}')
    return out

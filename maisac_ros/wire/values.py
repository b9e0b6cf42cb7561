"""What a received message's fields mean as arrays, and the one set of rules that checks them.

Complex arrays travel as ``maisac_msgs/ComplexArray`` (separate float64 real and imaginary
parts, row-major, with the shape; docs/model.md §1), positions as flat ``float64[]`` of
``(..., 3)`` arrays in metres, DD maps as ``DDMap`` (power row-major delay x Doppler). Every
reader here validates what it reads - lengths, shapes, finite values, the pulse index - and
raises `MalformedMessage` naming the field; a node's callback catches it, counts the drop and
logs it.

The rules are written once and serve every decoder: the fast path's exact reader
(:mod:`maisac_ros.wire.messages`, on the values of :mod:`maisac_ros.wire.cdr`) and the readers
of a decoded message (`complex_from_msg`, `ddmap_arrays`, `design_from_msg`), which take any
object with the message's fields as attributes - as rclpy builds it, or as a bag's decoder
(:mod:`maisac_ros.wire.dynamic`) returns it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from maisac_ros.config import Config
from maisac_ros.model.design import Design

__all__ = [
    'DDMapArrays',
    'MalformedMessage',
    'ShapeSpec',
    'check_index',
    'check_pulses',
    'complex_array',
    'complex_from_msg',
    'ddmap_arrays',
    'design_from_msg',
    'finite',
    'float_array',
    'positions',
    'seconds',
]

#: An expected shape; ``None`` entries match any size (``(None,)``: any 1-D array).
ShapeSpec = Sequence[int | None]


class MalformedMessage(ValueError):
    """A received message fails validation (length, shape, non-finite value)."""

    def __init__(self, field: str, problem: str):
        self.field = field
        self.problem = problem
        super().__init__(f'{field}: {problem}')


# ------------------------------------------------------------------------------- the rules
def finite(field: str, values: np.ndarray) -> np.ndarray:
    """``values`` if every one is finite, else MalformedMessage counting the NaN/Inf."""
    ok = np.isfinite(values)
    if not ok.all():
        bad = int(np.size(values) - np.count_nonzero(ok))
        raise MalformedMessage(field, f'{bad} non-finite value(s) (NaN or Inf)')
    return values


def _check_shape(field: str, shape: tuple[int, ...], expected: ShapeSpec | None) -> None:
    if expected is None:
        return
    exp = tuple(expected)
    ok = len(shape) == len(exp) and all(e is None or int(e) == s for s, e in zip(shape, exp, strict=True))
    if not ok:
        want = '(' + ', '.join('*' if e is None else str(e) for e in exp) + ')'
        raise MalformedMessage(field, f'shape {shape} does not match expected {want}')


def complex_array(
    shape: Sequence[int], re: Sequence[float], im: Sequence[float], field: str, expected: ShapeSpec | None = None
) -> np.ndarray:
    """A ComplexArray's parts -> complex128 array of ``shape``, checked.

    Raises MalformedMessage if the shape is empty, ``len(re)`` or ``len(im)`` is not
    ``prod(shape)``, the shape differs from ``expected`` or any part is NaN/Inf.
    """
    dims = tuple(int(s) for s in shape)
    real = np.asarray(re, dtype=np.float64).ravel()
    imag = np.asarray(im, dtype=np.float64).ravel()
    if not dims:
        raise MalformedMessage(field, 'empty shape (a scalar is shape [1])')
    n = int(np.prod(dims, dtype=np.int64))
    if real.size != n or imag.size != n:
        raise MalformedMessage(field, f'len(re)={real.size}, len(im)={imag.size}, but prod(shape {dims}) = {n}')
    _check_shape(field, dims, expected)
    finite(field + '.re', real)
    finite(field + '.im', imag)
    out = np.empty(n, dtype=np.complex128)
    out.real = real
    out.imag = imag
    return out.reshape(dims)


def float_array(
    values: Sequence[float], expected_shape: ShapeSpec | None = None, field: str = 'float64[]'
) -> np.ndarray:
    """A ``float64[]`` field -> finite float64 array, reshaped to ``expected_shape``.

    ``expected_shape`` may hold one ``-1`` or ``None`` entry for a free dimension (the others
    fix it); without it the result is 1-D.
    """
    flat = np.array(values, dtype=np.float64).ravel()
    if expected_shape is not None:
        exp = tuple(-1 if e is None else int(e) for e in expected_shape)
        free = exp.count(-1)
        known = int(np.prod([e for e in exp if e != -1], dtype=np.int64))
        if free > 1:
            raise ValueError(f'{field}: at most one free dimension in {expected_shape}')
        if (free == 0 and flat.size != known) or (free == 1 and (known == 0 or flat.size % known)):
            raise MalformedMessage(field, f'length {flat.size} does not fit shape {expected_shape}')
        flat = flat.reshape(exp)
    return finite(field, flat)


def positions(values: Sequence[float], leading_shape: ShapeSpec = (None,), field: str = 'positions_m') -> np.ndarray:
    """Flat ``float64[]`` [m] -> finite array of shape ``leading_shape + (3,)`` (e.g. ``(n_tx,)``
    for one pulse, ``(L, n_tx)`` for a trajectory; one entry may be ``None``)."""
    return float_array(values, (*tuple(leading_shape), 3), field)


def check_pulses(what: str, n_pulses: int, expected_pulses: int) -> None:
    """A message's ``n_pulses`` (a per-pulse one's, a CPI batch's) against the scenario's L."""
    if int(n_pulses) != expected_pulses:
        raise MalformedMessage(f'{what}.n_pulses', f'{n_pulses} != L = {expected_pulses}')


def check_index(what: str, pulse: int, n_pulses: int, expected_pulses: int) -> None:
    """A per-pulse message's (pulse, n_pulses) against the scenario's L."""
    check_pulses(what, n_pulses, expected_pulses)
    if pulse >= n_pulses:
        raise MalformedMessage(f'{what}.pulse', f'{pulse} not in 0 .. {n_pulses - 1}')


# ------------------------------------------------------------------- decoded messages
def seconds(stamp: Any) -> float:
    """A builtin_interfaces/Time -> seconds."""
    return int(stamp.sec) + int(stamp.nanosec) * 1e-9


def complex_from_msg(msg: Any, expected_shape: ShapeSpec | None = None, field: str = 'ComplexArray') -> np.ndarray:
    """A ComplexArray message -> complex128 array of its shape (`complex_array`'s checks)."""
    return complex_array(msg.shape, msg.re, msg.im, field, expected_shape)


class DDMapArrays(NamedTuple):
    """A DD map read from a message."""

    power: np.ndarray  # (n_delay, n_doppler) float, linear
    delays: np.ndarray  # (n_delay,) int, pulse lags
    dopplers_hz: np.ndarray  # (n_doppler,) float [Hz]


def ddmap_arrays(msg: Any, expected_shape: tuple[int, int] | None = None) -> DDMapArrays:
    """A DDMap message -> `DDMapArrays`; power must be finite and >= 0."""
    delays = np.array(msg.delays, dtype=np.int64)
    dopplers = float_array(msg.dopplers_hz, field='DDMap.dopplers_hz')
    power = float_array(msg.power, (delays.size, dopplers.size), 'DDMap.power')
    _check_shape('DDMap.power', power.shape, expected_shape)
    if np.any(power < 0):
        raise MalformedMessage('DDMap.power', 'negative power')
    return DDMapArrays(power=power, delays=delays, dopplers_hz=dopplers)


def design_from_msg(msg: Any, config: Config) -> Design:
    """A maisac_msgs/Design message -> Design, shapes checked against the config (MalformedMessage)."""
    sc = config.scenario
    if (msg.n_pulses, msg.n_tx, msg.n_rx) != (sc.n_pulses, sc.n_tx, sc.n_rx):
        raise MalformedMessage(
            'Design', f'(L, n_tx, n_rx) = {(msg.n_pulses, msg.n_tx, msg.n_rx)} != {(sc.n_pulses, sc.n_tx, sc.n_rx)}'
        )
    w = complex_from_msg(msg.w, (sc.n_tx, sc.k_dl), 'Design.w')
    code = complex_from_msg(msg.code, (sc.n_pulses,), 'Design.code')
    p_tx = positions(msg.tx_trajectory_m, (sc.n_pulses, sc.n_tx), 'Design.tx_trajectory_m')
    p_rx = positions(msg.rx_trajectory_m, (sc.n_pulses, sc.n_rx), 'Design.rx_trajectory_m')
    try:
        metrics = json.loads(msg.metrics_json) if msg.metrics_json else {}
    except json.JSONDecodeError as exc:
        raise MalformedMessage('Design.metrics_json', f'not JSON: {exc}') from None
    return Design(
        w=w,
        p_tx=p_tx,
        p_rx=p_rx,
        code=code,
        rho=float(msg.rho),
        scheme=str(msg.scheme),
        seed=int(msg.seed),
        config_sha256=str(msg.config_sha256),
        metrics=metrics,
    )

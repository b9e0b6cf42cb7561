"""The one module converting maisac_msgs messages <-> numpy arrays.

Complex arrays travel as :class:`maisac_msgs.msg.ComplexArray` (separate float64 real and
imaginary parts, row-major, with the shape; docs/model.md §1), positions as flat ``float64[]`` of
``(..., 3)`` arrays in metres, DD maps as :class:`maisac_msgs.msg.DDMap`, simulated time as
``builtin_interfaces/Time``; designs (:class:`~maisac_ros.model.design.Design` <-> ``Design``) and
detections (``Decisions`` -> ``Detection``) too. The per-pulse messages have a faster codec of
their own (:mod:`maisac_ros.ros.codec`).

Every ``msg_to_*`` function validates what it reads (lengths, shapes, finite values) and raises
:class:`MalformedMessage` naming the field; callbacks catch it, count the drop and log it.
"""

from __future__ import annotations

import array
import importlib
import json
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from builtin_interfaces.msg import Time
from maisac_msgs.msg import ComplexArray, DDMap, Detection, MAState
from maisac_msgs.msg import Design as DesignMsg
from std_msgs.msg import Header

from maisac_ros.config import Config
from maisac_ros.detectors.base import OUTCOMES, Decisions
from maisac_ros.model.design import Design
from maisac_ros.ros.codec import MalformedMessage

#: Frame of every position in the emulator: the BS at the origin (docs/model.md §2).
FRAME_ID = 'bs'

ShapeSpec = Sequence[int | None]


# --- plain sequences ------------------------------------------------------------------------


def _float64_seq(values: np.ndarray | Sequence[float]) -> array.array:
    """Flatten (row-major) into the ``array.array('d')`` rosidl stores ``float64[]`` as."""
    flat = np.ascontiguousarray(values, dtype=np.float64).ravel()
    out = array.array('d')
    out.frombytes(flat.tobytes())
    return out


def _check_shape(field: str, shape: tuple[int, ...], expected: ShapeSpec | None) -> None:
    if expected is None:
        return
    exp = tuple(expected)
    ok = len(shape) == len(exp) and all(e is None or int(e) == s for s, e in zip(shape, exp, strict=True))
    if not ok:
        want = '(' + ', '.join('*' if e is None else str(e) for e in exp) + ')'
        raise MalformedMessage(field, f'shape {shape} does not match expected {want}')


def _finite(field: str, values: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(values)):
        bad = int(np.size(values) - np.count_nonzero(np.isfinite(values)))
        raise MalformedMessage(field, f'{bad} non-finite value(s) (NaN or Inf)')
    return values


def float64_to_seq(values: np.ndarray | Sequence[float]) -> array.array:
    """Any real array -> flat row-major ``float64[]`` field value."""
    return _float64_seq(values)


def seq_to_float64(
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
    return _finite(field, flat)


# --- complex arrays -------------------------------------------------------------------------


def complex_to_msg(arr: np.ndarray | complex | Sequence[complex]) -> ComplexArray:
    """A complex (or real) array -> ComplexArray, row-major; a scalar becomes shape [1]."""
    a = np.atleast_1d(np.asarray(arr))
    a = np.ascontiguousarray(a, dtype=np.complex128)
    msg = ComplexArray()
    msg.shape = array.array('I', a.shape)
    msg.re = _float64_seq(a.real)
    msg.im = _float64_seq(a.imag)
    return msg


def msg_to_complex(
    msg: ComplexArray, expected_shape: ShapeSpec | None = None, field: str = 'ComplexArray'
) -> np.ndarray:
    """ComplexArray -> complex128 array of ``msg.shape``.

    Parameters
    ----------
    msg : ComplexArray
    expected_shape : sequence of int or None, optional
        Required shape; ``None`` entries match any size (e.g. ``(None,)`` for any 1-D array).
    field : str
        Name used in the error message.

    Raises
    ------
    MalformedMessage
        If ``len(re) != len(im)``, ``len(re) != prod(shape)``, the shape is empty or differs from
        ``expected_shape``, or any part is NaN/Inf.
    """
    shape = tuple(int(s) for s in msg.shape)
    re = np.array(msg.re, dtype=np.float64)
    im = np.array(msg.im, dtype=np.float64)
    if len(shape) == 0:
        raise MalformedMessage(field, 'empty shape (a scalar is shape [1])')
    n = int(np.prod(shape, dtype=np.int64))
    if re.size != n or im.size != n:
        raise MalformedMessage(field, f'len(re)={re.size}, len(im)={im.size}, but prod(shape {shape}) = {n}')
    _check_shape(field, shape, expected_shape)
    _finite(field + '.re', re)
    _finite(field + '.im', im)
    out = np.empty(n, dtype=np.complex128)
    out.real = re
    out.imag = im
    return out.reshape(shape)


# --- positions ------------------------------------------------------------------------------


def positions_to_seq(positions_m: np.ndarray) -> array.array:
    """Positions ``(..., 3)`` [m] -> flat row-major ``float64[]``."""
    p = np.asarray(positions_m, dtype=np.float64)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f'positions must have shape (..., 3), got {p.shape}')
    return _float64_seq(p)


def seq_to_positions(
    values: Sequence[float], leading_shape: ShapeSpec = (None,), field: str = 'positions_m'
) -> np.ndarray:
    """Flat ``float64[]`` [m] -> finite array of shape ``leading_shape + (3,)``.

    ``leading_shape`` is e.g. ``(n_tx,)`` for one pulse or ``(L, n_tx)`` for a trajectory; one
    entry may be ``None`` (free).
    """
    return seq_to_float64(values, tuple(leading_shape) + (3,), field)


def ma_state_to_msg(
    tx_positions_m: np.ndarray, rx_positions_m: np.ndarray, *, cpi: int, pulse: int, design_id: str, stamp_s: float
) -> MAState:
    """Antenna positions at one pulse (``(N_tx, 3)``, ``(N_rx, 3)`` [m]) -> MAState."""
    tx = np.asarray(tx_positions_m, dtype=np.float64).reshape(-1, 3)
    rx = np.asarray(rx_positions_m, dtype=np.float64).reshape(-1, 3)
    return MAState(
        header=header(stamp_s),
        cpi=int(cpi),
        pulse=int(pulse),
        design_id=design_id,
        tx_positions_m=positions_to_seq(tx),
        rx_positions_m=positions_to_seq(rx),
        n_tx=tx.shape[0],
        n_rx=rx.shape[0],
    )


def msg_to_ma_state(msg: MAState, n_tx: int | None = None, n_rx: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """MAState -> ``(tx (N_tx, 3), rx (N_rx, 3))`` [m], checked against n_tx/n_rx fields."""
    if n_tx is not None and msg.n_tx != n_tx:
        raise MalformedMessage('MAState.n_tx', f'{msg.n_tx} != expected {n_tx}')
    if n_rx is not None and msg.n_rx != n_rx:
        raise MalformedMessage('MAState.n_rx', f'{msg.n_rx} != expected {n_rx}')
    tx = seq_to_positions(msg.tx_positions_m, (msg.n_tx,), 'MAState.tx_positions_m')
    rx = seq_to_positions(msg.rx_positions_m, (msg.n_rx,), 'MAState.rx_positions_m')
    return tx, rx


# --- DD maps --------------------------------------------------------------------------------


class DDMapArrays(NamedTuple):
    """A DD map read from a message."""

    power: np.ndarray  # (n_delay, n_doppler) float, linear
    delays: np.ndarray  # (n_delay,) int, pulse lags
    dopplers_hz: np.ndarray  # (n_doppler,) float [Hz]


def ddmap_to_msg(
    power: np.ndarray,
    delays: Sequence[int] | np.ndarray,
    dopplers_hz: Sequence[float] | np.ndarray,
    *,
    cpi: int,
    observer: str,
    observer_index: int = 0,
    design_id: str = '',
    complete: bool = True,
    pulses_used: int = 0,
    stamp_s: float = 0.0,
    reference: str = 'code',
    run_id: str = '',
) -> DDMap:
    """DD map ``power`` (n_delay, n_doppler), linear, with its axes -> DDMap message of run ``run_id``.

    reference: what the matched filter correlated with - 'code' (s_ref), 'direct' (Eve's
    direct-path samples) or 'aware' (the BS's trajectory-aware reference; docs/model.md §9)."""
    p = np.asarray(power, dtype=np.float64)
    d = np.asarray(delays)
    f = np.asarray(dopplers_hz, dtype=np.float64)
    if p.shape != (d.size, f.size):
        raise ValueError(f'power shape {p.shape} != (len(delays), len(dopplers)) = ({d.size}, {f.size})')
    return DDMap(
        header=header(stamp_s),
        run_id=run_id,
        cpi=int(cpi),
        observer=observer,
        observer_index=int(observer_index),
        design_id=design_id,
        delays=array.array('i', d.astype(np.int32).tolist()),
        dopplers_hz=_float64_seq(f),
        power=_float64_seq(p),
        complete=bool(complete),
        pulses_used=int(pulses_used),
        reference=reference,
    )


def msg_to_ddmap(msg: DDMap, expected_shape: tuple[int, int] | None = None) -> DDMapArrays:
    """DDMap -> :class:`DDMapArrays`; power must be finite and >= 0."""
    delays = np.array(msg.delays, dtype=np.int64)
    dopplers = seq_to_float64(msg.dopplers_hz, field='DDMap.dopplers_hz')
    power = seq_to_float64(msg.power, (delays.size, dopplers.size), 'DDMap.power')
    _check_shape('DDMap.power', power.shape, expected_shape)
    if np.any(power < 0):
        raise MalformedMessage('DDMap.power', 'negative power')
    return DDMapArrays(power=power, delays=delays, dopplers_hz=dopplers)


# --- time -----------------------------------------------------------------------------------


def stamp_from_seconds(t_s: float) -> Time:
    """Simulated time [s] (>= 0) -> builtin_interfaces/Time, rounded to the nanosecond."""
    if not np.isfinite(t_s) or t_s < 0:
        raise ValueError(f'simulated time must be finite and >= 0, got {t_s!r}')
    sec, nsec = divmod(round(float(t_s) * 1e9), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def seconds_from_stamp(stamp: Time) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def header(stamp_s: float, frame_id: str = FRAME_ID) -> Header:
    """std_msgs/Header stamped with simulated time [s]."""
    return Header(stamp=stamp_from_seconds(stamp_s), frame_id=frame_id)


# ------------------------------------------------------------------ designs and detections
def cpi_end_stamp(config: Config, cpi: int) -> float:
    """Simulated end of CPI ``cpi`` [s]: (cpi + 1) L T_r (msg_defs/README: stamps)."""
    sc = config.scenario
    return (cpi + 1) * sc.n_pulses * sc.pri_s


def _violations(metrics: dict) -> list[str]:
    out: list[str] = []
    for key, items in (metrics.get('violations') or {}).items():
        out.extend(f'{key}: {item}' for item in items)
    return out


def design_to_msg(
    design: Design, *, valid_from_cpi: int, stamp_s: float, design_id: str | None = None, run_id: str = ''
):
    """Design -> maisac_msgs/Design of run ``run_id`` (metrics without the optimisation history)."""
    metrics = {k: v for k, v in design.metrics.items() if k != 'history'}
    return DesignMsg(
        header=header(stamp_s),
        run_id=run_id,
        design_id=design_id or design.content_id,
        scheme=design.scheme,
        rho=float(design.rho),
        valid_from_cpi=int(valid_from_cpi),
        w=complex_to_msg(design.w),
        tx_trajectory_m=positions_to_seq(design.p_tx),
        rx_trajectory_m=positions_to_seq(design.p_rx),
        n_pulses=design.p_tx.shape[0],
        n_tx=design.p_tx.shape[1],
        n_rx=design.p_rx.shape[1],
        code=complex_to_msg(design.code),
        metrics_json=json.dumps(metrics),
        feasible=bool(metrics.get('feasible', False)),
        violations=_violations(metrics),
        config_sha256=design.config_sha256,
        seed=int(design.seed) % 2**32,
    )


def msg_to_design(msg, config: Config) -> Design:
    """maisac_msgs/Design -> Design, shapes checked against the config (MalformedMessage)."""
    sc = config.scenario
    if (msg.n_pulses, msg.n_tx, msg.n_rx) != (sc.n_pulses, sc.n_tx, sc.n_rx):
        raise MalformedMessage(
            'Design', f'(L, n_tx, n_rx) = {(msg.n_pulses, msg.n_tx, msg.n_rx)} != {(sc.n_pulses, sc.n_tx, sc.n_rx)}'
        )
    w = msg_to_complex(msg.w, (sc.n_tx, sc.k_dl), 'Design.w')
    code = msg_to_complex(msg.code, (sc.n_pulses,), 'Design.code')
    p_tx = seq_to_positions(msg.tx_trajectory_m, (sc.n_pulses, sc.n_tx), 'Design.tx_trajectory_m')
    p_rx = seq_to_positions(msg.rx_trajectory_m, (sc.n_pulses, sc.n_rx), 'Design.rx_trajectory_m')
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
        scheme=msg.scheme,
        seed=int(msg.seed),
        config_sha256=msg.config_sha256,
        metrics=metrics,
    )


def detection_to_msg(
    dec: Decisions,
    power: np.ndarray,
    config: Config,
    *,
    cpi: int,
    detector: str,
    observer: str,
    complete: bool,
    reference: str = 'code',
    run_id: str = '',
):
    """One map's decision (``decide`` on a (D, F) map) -> maisac_msgs/Detection of run ``run_id``
    (``reference`` as `ddmap_to_msg`'s)."""
    sc = config.scenario
    n_f = sc.doppler_bins_hz.size
    cell = int(dec.cell)
    cells = array.array('I', np.argwhere(dec.detected).astype(np.uint32).ravel().tobytes())
    msg = Detection(
        header=header(cpi_end_stamp(config, cpi)),
        run_id=run_id,
        cpi=int(cpi),
        detector=detector,
        observer=observer,
        outcome=OUTCOMES[int(dec.outcome)],
        threshold=float(dec.threshold),
        detected_cells=cells,
        complete=bool(complete),
        reference=reference,
    )
    if cell < 0:
        msg.delay_index = msg.doppler_index = -1
        msg.delay_lag, msg.doppler_hz = 0, 0.0
        msg.peak = float(np.max(power))
    else:
        di, fi = divmod(cell, n_f)
        msg.delay_index, msg.doppler_index = int(di), int(fi)
        msg.delay_lag, msg.doppler_hz = int(sc.delay_bins[di]), float(sc.doppler_bins_hz[fi])
        msg.peak = float(dec.peak)
    return msg


def msg_class(msg_type: str) -> type:
    """'pkg/msg/Type' -> the rosidl Python class."""
    pkg, _, name = msg_type.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)

"""Typed maisac_msgs messages built from numpy arrays and the core's objects, for the messages the
nodes publish through rclpy's typed path.

Complex arrays as :class:`maisac_msgs.msg.ComplexArray` (separate float64 real and imaginary
parts, row-major, with the shape; docs/model.md §1), positions as flat ``float64[]`` of
``(..., 3)`` arrays in metres, DD maps as :class:`maisac_msgs.msg.DDMap`, simulated time as
``builtin_interfaces/Time``; designs (:class:`~maisac_ros.model.design.Design` -> ``Design``) and
detections (``Decisions`` -> ``Detection``) too. The per-pulse messages and the statuses go as
CDR bytes through the fast path (:mod:`maisac_ros.wire.messages`); what a received message
means as arrays, and the checks on it, is :mod:`maisac_ros.wire.values` (rclpy's messages and a
bag's decoded ones alike).
"""

from __future__ import annotations

import array
import importlib
import json
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from maisac_msgs.msg import ComplexArray, DDMap, Detection
from maisac_msgs.msg import Design as DesignMsg
from std_msgs.msg import Header

from maisac_ros.config import Config
from maisac_ros.detectors.base import OUTCOMES, Decisions
from maisac_ros.model.design import Design
from maisac_ros.wire.messages import FRAME_ID, cpi_end_stamp

# --- plain sequences ------------------------------------------------------------------------


def _float64_seq(values: np.ndarray | Sequence[float]) -> array.array:
    """Flatten (row-major) into the ``array.array('d')`` rosidl stores ``float64[]`` as."""
    flat = np.ascontiguousarray(values, dtype=np.float64).ravel()
    out = array.array('d')
    out.frombytes(flat.tobytes())
    return out


def float64_to_seq(values: np.ndarray | Sequence[float]) -> array.array:
    """Any real array -> flat row-major ``float64[]`` field value."""
    return _float64_seq(values)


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


# --- positions ------------------------------------------------------------------------------


def positions_to_seq(positions_m: np.ndarray) -> array.array:
    """Positions ``(..., 3)`` [m] -> flat row-major ``float64[]``."""
    p = np.asarray(positions_m, dtype=np.float64)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f'positions must have shape (..., 3), got {p.shape}')
    return _float64_seq(p)


# --- DD maps --------------------------------------------------------------------------------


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


# --- time -----------------------------------------------------------------------------------


def stamp_from_seconds(t_s: float) -> Time:
    """Simulated time [s] (>= 0) -> builtin_interfaces/Time, rounded to the nanosecond."""
    if not np.isfinite(t_s) or t_s < 0:
        raise ValueError(f'simulated time must be finite and >= 0, got {t_s!r}')
    sec, nsec = divmod(round(float(t_s) * 1e9), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def header(stamp_s: float, frame_id: str = FRAME_ID) -> Header:
    """std_msgs/Header stamped with simulated time [s]."""
    return Header(stamp=stamp_from_seconds(stamp_s), frame_id=frame_id)


# ------------------------------------------------------------------ designs and detections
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

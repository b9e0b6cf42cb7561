"""Messages of every maisac_msgs type with every field set to a non-default value (and values a
lossy text or float32 path would change): what the round-trip and pub/sub tests send."""

from __future__ import annotations

import json

import numpy as np
from maisac_msgs import msg as M

from maisac_ros.ros import convert

N_TX, N_RX, K_DL, K_UL, L = 6, 6, 2, 2, 16
RNG_SEED = 7


# Values that a lossy text or float32 path would change.
AWKWARD = np.array([0.0, -0.0, 1e-300, -1e300, 5e-324, np.pi, -1 / 3, 2.0**52 + 1])


def complex_values(rng: np.random.Generator, *shape: int) -> np.ndarray:
    """Complex normal values of ``shape``, the first few replaced by AWKWARD ones."""
    z = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    flat = z.ravel()
    k = min(flat.size, AWKWARD.size)
    flat[:k] = AWKWARD[:k] + 1j * AWKWARD[::-1][:k]
    return flat.reshape(shape)


# ------------------------------------------------------------------ the CPI transport, typed
# rclpy's own messages for what the nodes send as CDR bytes (`wire.messages` encode_*_cpi).


def ma_state_cpi_to_msg(
    cpi: int, design_id: str, tx_m: np.ndarray, rx_m: np.ndarray, t0_s: float, run_id: str = ''
) -> M.MAStateCpi:
    """The antenna positions of a CPI's L pulses, tx (L, N_tx, 3) and rx (L, N_rx, 3) [m], as one
    MAStateCpi stamped ``t0_s`` (pulse 0's simulated time [s])."""
    tx, rx = np.asarray(tx_m, float), np.asarray(rx_m, float)
    return M.MAStateCpi(
        header=convert.header(t0_s),
        run_id=run_id,
        cpi=int(cpi),
        n_pulses=tx.shape[0],
        design_id=design_id,
        tx_positions_m=convert.positions_to_seq(tx),
        rx_positions_m=convert.positions_to_seq(rx),
        n_tx=tx.shape[1],
        n_rx=rx.shape[1],
    )


def pulse_cpi_to_msg(
    cpi: int,
    design_id: str,
    x: np.ndarray,
    dl_symbols: np.ndarray,
    ul_symbols: np.ndarray,
    tx_m: np.ndarray,
    rx_m: np.ndarray,
    t0_s: float,
    run_id: str = '',
) -> M.PulseCpi:
    """A CPI's L pulses as one PulseCpi: x (L, N_tx), DL symbols (L, K_dl), UL symbols (L, K_ul)
    or (L, 0), the antenna positions (L, N, 3) [m]; stamped ``t0_s`` (pulse 0's time [s])."""
    x = np.asarray(x)
    return M.PulseCpi(
        header=convert.header(t0_s),
        run_id=run_id,
        cpi=int(cpi),
        n_pulses=x.shape[0],
        design_id=design_id,
        x=convert.complex_to_msg(x),
        dl_symbols=convert.complex_to_msg(dl_symbols),
        ul_symbols=convert.complex_to_msg(ul_symbols),
        state=ma_state_cpi_to_msg(cpi, design_id, tx_m, rx_m, t0_s, run_id),
    )


def observation_cpi_to_msg(
    cpi: int,
    observer: str,
    observer_index: int,
    position_m: np.ndarray,
    samples: np.ndarray,
    combined: np.ndarray,
    design_id: str,
    t0_s: float,
    run_id: str = '',
    reference: np.ndarray | None = None,
) -> M.ObservationCpi:
    """One receiver's L observations of a CPI as one ObservationCpi: samples (L, N), combined
    (L,), Eve's direct-path reference (L,) or none; the observer at ``position_m`` (3,) [m]."""
    combined = np.asarray(combined)
    return M.ObservationCpi(
        header=convert.header(t0_s),
        run_id=run_id,
        cpi=int(cpi),
        n_pulses=combined.shape[0],
        observer=observer,
        observer_index=int(observer_index),
        observer_position_m=convert.positions_to_seq(np.asarray(position_m, float)),
        samples=convert.complex_to_msg(samples),
        combined=convert.complex_to_msg(combined),
        design_id=design_id,
        reference=convert.complex_to_msg(np.zeros(0, complex) if reference is None else reference),
    )


def ma_state(rng: np.random.Generator) -> M.MAState:
    """A seeded MAState of N_TX and N_RX antennas."""
    return M.MAState(
        header=convert.header(0.0123),
        cpi=3,
        pulse=5,
        design_id='d-1',
        tx_positions_m=convert.positions_to_seq(rng.uniform(-0.1, 0.1, (N_TX, 3))),
        rx_positions_m=convert.positions_to_seq(rng.uniform(-0.1, 0.1, (N_RX, 3))),
        n_tx=N_TX,
        n_rx=N_RX,
    )


def build(name: str, rng: np.random.Generator):
    """A message of type ``name`` with every field set to a non-default value."""
    hdr = convert.header(1.25e-3)
    if name == 'ComplexArray':
        return convert.complex_to_msg(complex_values(rng, 3, 4))
    if name == 'MAState':
        return ma_state(rng)
    if name == 'Pulse':
        return M.Pulse(
            header=hdr,
            cpi=2,
            pulse=7,
            n_pulses=L,
            design_id='d-1',
            x=convert.complex_to_msg(complex_values(rng, N_TX)),
            dl_symbols=convert.complex_to_msg(complex_values(rng, K_DL)),
            ul_symbols=convert.complex_to_msg(complex_values(rng, K_UL)),
            state=ma_state(rng),
        )
    if name == 'ProbingReference':
        return M.ProbingReference(
            header=hdr,
            design_id='d-1',
            cpi=2,
            design_held=True,
            code=convert.complex_to_msg(np.exp(2j * np.pi * rng.random(L))),
            sensing_norm=np.sqrt(0.2),
            pri_s=1e-4,
        )
    if name == 'DlReference':
        return M.DlReference(
            header=hdr,
            design_id='d-1',
            cpi=2,
            design_held=True,
            symbols=convert.complex_to_msg(complex_values(rng, L, K_DL)),
        )
    if name == 'Observation':
        return M.Observation(
            header=hdr,
            cpi=2,
            pulse=7,
            n_pulses=L,
            observer='bs',
            observer_index=0,
            observer_position_m=[0.0, 0.0, 0.0],
            samples=convert.complex_to_msg(complex_values(rng, N_RX)),
            combined=convert.complex_to_msg(complex_values(rng, 1)),
            design_id='d-1',
            reference=convert.complex_to_msg(np.zeros(0, complex)),  # the BS has no reference channel
        )
    if name == 'MAStateCpi':
        return ma_state_cpi_to_msg(
            3, 'd-1', rng.uniform(-0.1, 0.1, (L, N_TX, 3)), rng.uniform(-0.1, 0.1, (L, N_RX, 3)), 0.0032, 'run-1'
        )
    if name == 'PulseCpi':
        return pulse_cpi_to_msg(
            2,
            'd-1',
            complex_values(rng, L, N_TX),
            complex_values(rng, L, K_DL),
            complex_values(rng, L, K_UL),
            rng.uniform(-0.1, 0.1, (L, N_TX, 3)),
            rng.uniform(-0.1, 0.1, (L, N_RX, 3)),
            0.0032,
            'run-1',
        )
    if name == 'ObservationCpi':
        combined = complex_values(rng, L)
        return observation_cpi_to_msg(
            2, 'eve', 5, [14.0, -2.5, 0.0], combined[:, None], combined, 'd-1', 0.0032, 'run-1',
            reference=complex_values(rng, L),
        )  # fmt: skip
    if name == 'DDMap':
        return convert.ddmap_to_msg(
            rng.random((7, 7)),
            np.arange(7),
            625.0 * np.arange(-3, 4),
            cpi=2,
            observer='eve',
            observer_index=11,
            design_id='d-1',
            complete=False,
            pulses_used=15,
            stamp_s=1.6e-3,
            reference='direct',  # the reference-channel Eve's map
        )
    if name == 'Detection':
        return M.Detection(
            header=hdr,
            cpi=2,
            detector='paper',
            observer='eve',
            outcome='dummy',
            delay_index=1,
            doppler_index=5,
            delay_lag=1,
            doppler_hz=1250.0,
            threshold=0.25,
            peak=1.5,
            detected_cells=[1, 5, 5, 3],
            complete=True,
            reference='direct',
        )
    if name == 'Design':
        return M.Design(
            header=hdr,
            design_id='d-1',
            scheme='proposed',
            rho=0.5,
            valid_from_cpi=4,
            held=True,
            w=convert.complex_to_msg(complex_values(rng, N_TX, K_DL)),
            tx_trajectory_m=convert.positions_to_seq(rng.random((L, N_TX, 3))),
            rx_trajectory_m=convert.positions_to_seq(rng.random((L, N_RX, 3))),
            n_pulses=L,
            n_tx=N_TX,
            n_rx=N_RX,
            code=convert.complex_to_msg(np.exp(2j * np.pi * rng.random(L))),
            metrics_json=json.dumps({'sinr_bs': 5.1}),
            feasible=False,
            violations=['V_DL k=1', 'd_min tx'],
            config_sha256='ab' * 32,
            seed=42,
        )
    if name == 'LinkReport':
        return M.LinkReport(
            header=hdr,
            cpi=2,
            design_id='d-1',
            sinr_dl_measured=[0.3, 0.2],
            sinr_dl_min_pulse=[0.1, 0.05],
            sinr_dl_design=[0.31, 0.19],
            complete=True,
            sinr_dl_measured_se=[0.01, 0.004],
            sinr_dl_design_mean=[0.32, 0.21],
            floor_dl_measured_w=[1.0e-3, 1.1e-3],
        )
    if name == 'CpiStatus':
        return M.CpiStatus(
            header=hdr,
            cpi=2,
            node='/bs_rx',
            pulses_expected=L,
            pulses_received=14,
            pulses_dropped_malformed=1,
            pulses_out_of_order=1,
            complete=False,
            design_held=True,
        )
    if name == 'NodeActivity':
        return M.NodeActivity(
            header=hdr,
            run_id='20261215-004312-3fa2c1',
            node='/optimizer',
            activity='replan of the design for CPI 4 (paper)',
            detail='AO iteration 1 of at most 1 (stage bcp 1, objective 8.1)',
            cpi=4,
            elapsed_s=2.5,
            cpu_s=1.25,
            done=True,
        )
    raise KeyError(name)


MESSAGE_TYPES = [
    'ComplexArray',
    'MAState',
    'Pulse',
    'MAStateCpi',
    'PulseCpi',
    'ProbingReference',
    'DlReference',
    'Observation',
    'ObservationCpi',
    'DDMap',
    'Detection',
    'Design',
    'LinkReport',
    'CpiStatus',
    'NodeActivity',
]

"""A bag in the recorder's format from the seeded emulation streams (what the node graph
publishes for the same seed), written with rclpy's serialisation of the typed messages: the input
of the league, view, bag and CLI tests (tests/wire) and of the recorder's and rerun_viz's (tests/ros)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from maisac_ros.config import load_config
from maisac_ros.detectors.base import OUTCOMES, decide
from maisac_ros.detectors.paper import bs_detection
from maisac_ros.detectors.registry import make_detector
from maisac_ros.model.ddmap import dd_map, dd_map_with_reference
from maisac_ros.model.design import initial_design
from maisac_ros.model.surrogates import map_regions
from maisac_ros.simulation.cpi import channel_cpi, transmit_cpi
from maisac_ros.simulation.dl_sinr import dl_stream_gains, measured_dl_sinr

EVE_ACTUAL = 5  # grid index of "the" Eve in the synthetic run
LIVE_DETECTORS = ('paper', 'ca_cfar')
LIVE_DIRECT = ('paper',)  # live decisions of the reference-channel Eve in the synthetic run


@dataclass
class SyntheticRun:
    bag: Path
    config: object
    design: object
    seed: int
    n_cpi: int
    eve_indices: list
    counts: dict  # topic -> messages written
    published: list  # (topic, msg_type, cdr) in order


def _detection_msg(det_name, dec, k, sc, cpi, t, observer='eve', reference='code'):
    from maisac_msgs.msg import Detection

    from maisac_ros.ros.convert import header

    n_f = sc.doppler_bins_hz.size
    cell = int(np.asarray(dec.cell).ravel()[k])
    di, fi = (cell // n_f, cell % n_f) if cell >= 0 else (-1, -1)
    cells = np.argwhere(np.asarray(dec.detected).reshape(-1, *dec.detected.shape[-2:])[k])
    return Detection(
        header=header(t),
        cpi=cpi,
        detector=det_name,
        observer=observer,
        outcome=OUTCOMES[int(np.asarray(dec.outcome).ravel()[k])],
        delay_index=di,
        doppler_index=fi,
        delay_lag=int(sc.delay_bins[di]) if di >= 0 else 0,
        doppler_hz=float(sc.doppler_bins_hz[fi]) if fi >= 0 else 0.0,
        threshold=float(np.asarray(dec.threshold).ravel()[k]),
        peak=float(np.nan_to_num(np.asarray(dec.peak).ravel()[k])),
        detected_cells=[int(v) for v in cells.ravel()],
        complete=True,
        reference=reference,
    )


def synthetic_run(
    path: Path,
    n_cpi: int = 6,
    seed: int = 11,
    eve_indices=None,
    drop: tuple[int, int, int] | None = None,
    with_reference: bool = True,
) -> SyntheticRun:
    """Write a bag like the recorder's for `n_cpi` CPIs of the seeded emulation.

    Eve observations for `eve_indices` (default: every grid point), with her direct-path reference
    samples unless ``with_reference`` is False (a bag from before the field); live Eve decisions
    (paper, ca_cfar; the reference-channel Eve's paper rule) and both Eves' maps for EVE_ACTUAL;
    the BS map and decision; UE link reports; CPI status. `drop=(cpi, eve_index, pulse)` leaves
    out one Eve observation (an incomplete CPI).
    """
    from maisac_msgs.msg import CpiStatus, LinkReport, MAState, Observation, ProbingReference
    from maisac_msgs.msg import Design as DesignMsg
    from rclpy.serialization import serialize_message

    from maisac_ros.ros.convert import complex_to_msg, ddmap_to_msg, float64_to_seq, header, positions_to_seq
    from maisac_ros.storage.writer import BagWriter

    config = load_config()
    sc = config.scenario
    L = sc.n_pulses
    design = initial_design(config, rho=1.0, seed=3)
    eve_indices = list(range(sc.n_eve)) if eve_indices is None else list(eve_indices)
    regions = map_regions(sc, config.sensing)
    detectors = {n: make_detector(n, config) for n in LIVE_DETECTORS}
    metrics = {
        'psi_eve': float(design.metrics['psi_eve']),
        'sinr_bs_true': float(design.metrics['sinr_bs_true']),
        'objective': 1.25,
    }
    out: list[tuple[str, str, object, float]] = []  # topic, type, msg, sim time [s]
    ty = 'maisac_msgs/msg/'
    out.append(
        (
            '/maisac/design',
            ty + 'Design',
            DesignMsg(
                header=header(0.0),
                design_id='d0',
                scheme=design.scheme,
                rho=design.rho,
                valid_from_cpi=0,
                w=complex_to_msg(design.w),
                tx_trajectory_m=float64_to_seq(design.p_tx),
                rx_trajectory_m=float64_to_seq(design.p_rx),
                n_pulses=L,
                n_tx=sc.n_tx,
                n_rx=sc.n_rx,
                code=complex_to_msg(design.code),
                metrics_json=json.dumps(metrics),
                feasible=True,
                config_sha256=config.sha256,
                seed=design.seed,
            ),
            0.0,
        )
    )
    for cpi in range(n_cpi):
        t0 = cpi * L * sc.pri_s
        t_end = t0 + L * sc.pri_s
        out.append(
            (
                '/maisac/probing_reference',
                ty + 'ProbingReference',
                ProbingReference(
                    header=header(t0),
                    design_id='d0',
                    cpi=cpi,
                    code=complex_to_msg(design.code),
                    sensing_norm=float(np.sqrt(sc.p_sen)),
                    pri_s=sc.pri_s,
                ),
                t0,
            )
        )
        s_dl, x = transmit_cpi(design, config, seed, cpi)
        rx = channel_cpi(x, design, config, sc.eve_grid_m, seed, cpi)
        for l in range(L):
            t = t0 + l * sc.pri_s
            out.append(
                (
                    '/maisac/ma_state',
                    ty + 'MAState',
                    MAState(
                        header=header(t),
                        cpi=cpi,
                        pulse=l,
                        design_id='d0',
                        tx_positions_m=positions_to_seq(design.p_tx[l]),
                        rx_positions_m=positions_to_seq(design.p_rx[l]),
                        n_tx=sc.n_tx,
                        n_rx=sc.n_rx,
                    ),
                    t,
                )
            )
            for r in eve_indices:
                if drop == (cpi, r, l):
                    continue
                z = complex_to_msg(rx['z_eve'][r, l])
                extra = {'reference': complex_to_msg(rx['r_eve'][r, l])} if with_reference else {}
                out.append(
                    (
                        '/maisac/obs/eve',
                        ty + 'Observation',
                        Observation(
                            header=header(t),
                            cpi=cpi,
                            pulse=l,
                            n_pulses=L,
                            observer='eve',
                            observer_index=r,
                            observer_position_m=float64_to_seq(sc.eve_grid_m[r]),
                            samples=z,
                            combined=z,
                            design_id='d0',
                            **extra,
                        ),
                        t,
                    )
                )
        eve_map = dd_map(rx['z_eve'][EVE_ACTUAL], design.code, sc)
        for name, det in detectors.items():
            dec = decide(det, eve_map[None], sc)
            out.append(
                (
                    f'/maisac/eve/{name}/dd_map',
                    ty + 'DDMap',
                    ddmap_to_msg(
                        eve_map,
                        sc.delay_bins,
                        sc.doppler_bins_hz,
                        cpi=cpi,
                        observer='eve',
                        observer_index=EVE_ACTUAL,
                        design_id='d0',
                        pulses_used=L,
                        stamp_s=t_end,
                    ),
                    t_end,
                )
            )
            out.append(
                (f'/maisac/eve/{name}/detection', ty + 'Detection', _detection_msg(name, dec, 0, sc, cpi, t_end), t_end)
            )
        direct_map = dd_map_with_reference(rx['z_eve'][EVE_ACTUAL], rx['r_eve'][EVE_ACTUAL], sc)
        for name in LIVE_DIRECT if with_reference else ():
            dec = decide(detectors[name], direct_map[None], sc)
            ns = f'/maisac/eve/{name}_direct'
            out.append(
                (
                    f'{ns}/dd_map',
                    ty + 'DDMap',
                    ddmap_to_msg(
                        direct_map,
                        sc.delay_bins,
                        sc.doppler_bins_hz,
                        cpi=cpi,
                        observer='eve',
                        observer_index=EVE_ACTUAL,
                        design_id='d0',
                        pulses_used=L,
                        stamp_s=t_end,
                        reference='direct',
                    ),
                    t_end,
                )
            )
            det_msg = _detection_msg(name, dec, 0, sc, cpi, t_end, reference='direct')
            out.append((f'{ns}/detection', ty + 'Detection', det_msg, t_end))
        bs_map = dd_map(rx['y_bs_comb'], design.code, sc)
        detected, eta = bs_detection(bs_map, regions, config.sensing.beta_th, sc.true_index)
        out.append(
            (
                '/maisac/bs/dd_map',
                ty + 'DDMap',
                ddmap_to_msg(
                    bs_map,
                    sc.delay_bins,
                    sc.doppler_bins_hz,
                    cpi=cpi,
                    observer='bs',
                    design_id='d0',
                    pulses_used=L,
                    stamp_s=t_end,
                ),
                t_end,
            )
        )
        from maisac_msgs.msg import Detection

        out.append(
            (
                '/maisac/bs/detection',
                ty + 'Detection',
                Detection(
                    header=header(t_end),
                    cpi=cpi,
                    detector='bs',
                    observer='bs',
                    outcome='true' if detected else 'none',
                    delay_index=sc.true_index[0] if detected else -1,
                    doppler_index=sc.true_index[1] if detected else -1,
                    threshold=float(eta),
                    complete=True,
                ),
                t_end,
            )
        )
        link = measured_dl_sinr(rx['y_ue'], s_dl, design.code, dl_stream_gains(design.w, design.p_tx, sc))
        design_sinr = np.asarray(design.metrics['sinr_dl'])
        out.append(
            (
                '/maisac/link_report',
                ty + 'LinkReport',
                LinkReport(
                    header=header(t_end),
                    cpi=cpi,
                    design_id='d0',
                    sinr_dl_measured=float64_to_seq(link.sinr),
                    sinr_dl_min_pulse=float64_to_seq(link.sinr_min_pulse),
                    sinr_dl_design=float64_to_seq(design_sinr.min(axis=0)),
                    complete=True,
                    sinr_dl_measured_se=float64_to_seq(link.sinr_se),
                    sinr_dl_design_mean=float64_to_seq(design_sinr.mean(axis=0)),
                    floor_dl_measured_w=float64_to_seq(link.floor_w),
                ),
                t_end,
            )
        )
        out.append(
            (
                '/maisac/cpi_status',
                ty + 'CpiStatus',
                CpiStatus(
                    header=header(t_end),
                    cpi=cpi,
                    node='/eve_detector',
                    pulses_expected=L,
                    pulses_received=L,
                    complete=True,
                ),
                t_end,
            )
        )
    published = []
    counts: dict[str, int] = {}
    base_ns = 1_700_000_000_000_000_000
    from maisac_ros.graph.description import known_topics
    from maisac_ros.ros.qos import profile, qos_to_dict

    known = known_topics()
    with BagWriter(path, chunk_size=64 * 1024) as w:
        for i, (topic, msg_type, msg, _) in enumerate(out):
            w.register_topic(topic, msg_type, qos_profiles=[qos_to_dict(profile(known[topic].qos('writer')))])
            cdr = serialize_message(msg)
            w.write(topic, cdr, base_ns + i * 100_000)  # 0.1 ms apart, in order
            published.append((topic, msg_type, cdr))
            counts[topic] = counts.get(topic, 0) + 1
    return SyntheticRun(Path(path), config, design, seed, n_cpi, eve_indices, counts, published)

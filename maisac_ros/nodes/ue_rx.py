"""ue_rx: the DL users' receivers — measured SINR per user per CPI (docs/model.md §10).

Per CPI it pairs each user's L observations y_k[l] with the DL symbols s_k[l] of the CPI's
DlReference (bs_tx publishes it once per CPI: the known reference of a data-aided measurement),
takes the per-pulse effective channels of every stream at the user from the design in force
(its W and trajectory, /maisac/design) and the user's position (its observations'), and calls
``simulation.dl_sinr.measured_dl_sinr`` on the pulses that are complete: the per-pulse SINR averaged
over the CPI, its standard error, the smallest per-pulse estimate and the measured UL
interference + noise floor. The LinkReport also carries the design's closed-form SINR (min and
mean over pulses, from the design's metrics): the mean is what the measurement estimates. The
reference fills the ``symbols`` part of all L pulses at once, so a lost or malformed one leaves
the CPI incomplete, like a lost observation; it also announces the CPI (a CPI whose every
observation was lost is still reported), so ue_rx needs no probing reference. A CPI with fewer
than 2 complete pulses, or whose design ue_rx has not received, is reported without a
measurement (empty lists). A closed CPI whose design has not come yet waits for it, up to
``cpi_timeout_s``, and the CPIs after it wait behind it (the reports go out in order): the design
is latched, and on a busy host a subscription matched late gets it moments after CPI 0's data.
"""

from __future__ import annotations

import time
from collections import deque
from typing import NamedTuple

import numpy as np
from maisac_msgs.msg import Design as DesignMsg
from maisac_msgs.msg import DlReference, LinkReport
from rclpy.serialization import deserialize_message

from maisac_ros.graph import topics
from maisac_ros.graph.cpi_assembly import ClosedCpi, CpiAssembler
from maisac_ros.graph.params import cpi_assembly_params
from maisac_ros.model.design import Design
from maisac_ros.ros.convert import header
from maisac_ros.ros.node import EmulatorNode, run_node
from maisac_ros.simulation.dl_sinr import dl_stream_gains, measured_dl_sinr
from maisac_ros.wire.cpi_batches import observation_batch_from_cpi_bytes
from maisac_ros.wire.messages import (
    OBSERVATION_CPI_TYPE,
    OBSERVATION_TYPE,
    cpi_end_stamp,
    decode_observation,
    decode_observation_scalar,
    peek_cpi,
    peek_design,
)
from maisac_ros.wire.values import MalformedMessage, complex_from_msg, design_from_msg

PARAMS = (*cpi_assembly_params('a message'),)
KEPT_DESIGNS = 64  # designs remembered by id (free timing: CPIs in flight use older ones)


class KnownDesign(NamedTuple):
    design: Design
    sinr_min: list[float]  # the design's closed-form per-pulse SINR: min over pulses, per user
    sinr_mean: list[float]  # ... and its mean over pulses (what the measurement estimates)


class UeRx(EmulatorNode):
    def __init__(self, **node_kwargs) -> None:
        super().__init__('ue_rx', PARAMS, **node_kwargs)
        sc = self.config.scenario
        self.parts = ('symbols',) + tuple(f'ue{k}' for k in range(sc.k_dl))
        self.assembler = CpiAssembler(sc.n_pulses, self.parts, self.params.max_open_cpis, self.params.cpi_timeout_s)
        self.designs: dict[str, KnownDesign] = {}  # by design_id, the last KEPT_DESIGNS
        self.positions: dict[tuple[int, int], np.ndarray] = {}  # (cpi, user) -> where its observations say it is
        self.kept_positions = 4 * sc.k_dl * (self.params.max_open_cpis + 1)
        self.gains: dict[tuple[str, bytes], np.ndarray] = {}  # (design_id, positions) -> dl_stream_gains
        self.waiting: deque[tuple[float, ClosedCpi]] = deque()  # closed CPIs, in order, with their deadline
        self.pub = self.publisher(topics.LINK_REPORT)
        sub_ref = self.subscription(topics.DL_REFERENCE, self.on_reference)
        if self.params.transport == 'cpi':  # one ObservationCpi per CPI and user (docs/ros.md "Transports")
            sub_o = self.subscription(topics.CPI_TOPICS[topics.OBS_UE], self.on_obs_cpi, raw=True)
        else:
            sub_o = self.subscription(topics.OBS_UE, self.on_obs, raw=True)
        self.subscription(topics.DESIGN, self.on_design, raw=True)
        self.create_timer(0.1, self.on_timer)
        self.announce_ready_when([sub_ref, sub_o])

    def on_design(self, buf: bytes) -> None:
        peek = peek_design(buf)
        if peek is not None and not self.admit(peek[2], topics.DESIGN):
            return
        if peek is not None and peek[0] in self.designs:
            return  # the same design again (lockstep)
        try:
            msg = deserialize_message(buf, DesignMsg)
            design = design_from_msg(msg, self.config)
            sinr = np.asarray(design.metrics.get('sinr_dl', []), float)
        except (ValueError, TypeError) as err:
            self.dropped('Design', err)
            return
        if peek is None and not self.admit(msg.run_id, topics.DESIGN):
            return
        ok = sinr.ndim == 2 and sinr.shape[1] == self.config.scenario.k_dl
        self.designs[msg.design_id] = KnownDesign(
            design, sinr.min(axis=0).tolist() if ok else [], sinr.mean(axis=0).tolist() if ok else []
        )
        if len(self.designs) > KEPT_DESIGNS:
            self.designs.pop(next(iter(self.designs)))
        self._report_waiting()

    def on_reference(self, msg: DlReference) -> None:
        if not self.admit(msg.run_id, topics.DL_REFERENCE):
            return
        sc = self.config.scenario
        try:
            s = complex_from_msg(msg.symbols, (sc.n_pulses, sc.k_dl), 'DlReference.symbols')
        except MalformedMessage as err:
            self.dropped('DlReference', err)
            self._handle(self.assembler.malformed(int(msg.cpi)))
            return
        k, design_id = int(msg.cpi), msg.design_id
        self.assembler.started(k, msg.design_held)
        self._handle(self.assembler.add_cpi(k, 'symbols', [(s[l], design_id) for l in range(sc.n_pulses)], batch=s))

    def on_obs(self, buf: bytes) -> None:
        sc = self.config.scenario
        try:
            o = decode_observation_scalar(buf, n_pulses=sc.n_pulses, n_samples=1, observer='ue')
            if o.observer_index >= sc.k_dl:
                raise MalformedMessage(
                    'Observation.observer_index', f'{o.observer_index} is not a DL user (K_dl = {sc.k_dl})'
                )
        except MalformedMessage as err:
            if self.admit_bytes(buf, OBSERVATION_TYPE, topics.OBS_UE):
                self.dropped('Observation', err)
                self._handle(self.assembler.malformed(peek_cpi(buf)))
            return
        if not self.admit(o.run_id, topics.OBS_UE):
            return
        where = (o.cpi, o.observer_index)
        if where not in self.positions:  # once per CPI and user: the hot path decodes no arrays
            self.positions[where] = decode_observation(buf, n_pulses=sc.n_pulses, n_samples=1).position_m
            if len(self.positions) > self.kept_positions:
                self.positions.pop(next(iter(self.positions)))
        self._handle(self.assembler.add(o.cpi, o.pulse, f'ue{o.observer_index}', o.combined))

    def on_obs_cpi(self, buf: bytes) -> None:
        sc = self.config.scenario
        topic = topics.CPI_TOPICS[topics.OBS_UE]
        try:
            batch = observation_batch_from_cpi_bytes(buf, n_pulses=sc.n_pulses, n_samples=1, observer='ue')
            user = batch.observer_index
            if user >= sc.k_dl:
                raise MalformedMessage('ObservationCpi.observer_index', f'{user} is not a DL user (K_dl = {sc.k_dl})')
        except MalformedMessage as err:
            if self.admit_bytes(buf, OBSERVATION_CPI_TYPE, topic):
                self.dropped('ObservationCpi', err)
                self._handle(self.assembler.malformed(peek_cpi(buf, OBSERVATION_CPI_TYPE)))
            return
        if not self.admit(batch.run_id, topic):
            return
        k = batch.cpi
        self.positions[(k, user)] = batch.position_m
        if len(self.positions) > self.kept_positions:
            self.positions.pop(next(iter(self.positions)))
        self._handle(self.assembler.add_cpi(k, f'ue{user}', batch.combined.tolist(), batch=batch.combined))

    def on_timer(self) -> None:
        self._handle(self.assembler.expire())

    def _handle(self, closed: list[ClosedCpi]) -> None:
        deadline = time.monotonic() + self.params.cpi_timeout_s
        self.waiting.extend((deadline, c) for c in closed)
        self._report_waiting()

    def _report_waiting(self, flush: bool = False) -> None:
        """Report the closed CPIs in order, each once its design is known, it cannot be measured
        anyway (fewer than 2 complete pulses), or it has waited ``cpi_timeout_s`` (or `flush`)."""
        now = time.monotonic()
        while self.waiting:
            deadline, c = self.waiting[0]
            design_id = _design_id(c)
            if not flush and now < deadline and design_id not in self.designs and c.present().sum() >= 2:
                return
            self.waiting.popleft()
            self._report(c, design_id)

    def shutdown(self) -> None:
        if self.context.ok():  # what still waits for its design goes out without a measurement
            self._report_waiting(flush=True)
        super().shutdown()

    def _report(self, c: ClosedCpi, design_id: str) -> None:
        """The CPI's LinkReport and CpiStatus."""
        sc = self.config.scenario
        known = self.designs.get(design_id)
        est = self._measure(c, design_id, known)
        for k in range(sc.k_dl):
            self.positions.pop((c.cpi, k), None)
        self.pub.publish(
            LinkReport(
                header=header(cpi_end_stamp(self.config, c.cpi)),
                run_id=self.run_gate.run_id,
                cpi=c.cpi,
                design_id=design_id,
                sinr_dl_measured=[] if est is None else est.sinr.tolist(),
                sinr_dl_min_pulse=[] if est is None else est.sinr_min_pulse.tolist(),
                sinr_dl_design=known.sinr_min if known else [],
                complete=c.complete,
                sinr_dl_measured_se=[] if est is None else est.sinr_se.tolist(),
                sinr_dl_design_mean=known.sinr_mean if known else [],
                floor_dl_measured_w=[] if est is None else est.floor_w.tolist(),
            )
        )
        self.publish_status(c)

    def _measure(self, c: ClosedCpi, design_id: str, known: KnownDesign | None):
        """The CPI's `DlSinrEstimate` on its complete pulses; None without 2 of them or the design."""
        sc = self.config.scenario
        present = c.present()
        if present.sum() < 2:
            return None
        if known is None:
            self.warn_throttled(
                'no design',
                f'CPI {c.cpi}: design not received within cpi_timeout_s = {self.params.cpi_timeout_s:g} s, '
                'no SINR measured',
            )
            return None
        where = [self.positions.get((c.cpi, k)) for k in range(sc.k_dl)]
        if any(p is None for p in where):  # forgotten: a CPI that stayed open very long
            self.warn_throttled('no position', f"CPI {c.cpi}: a DL user's position is unknown, no SINR measured")
            return None
        s = c.batches.get('symbols')
        users = [c.batches[f'ue{k}'] for k in range(sc.k_dl) if f'ue{k}' in c.batches]
        if c.complete and s is not None and len(users) == sc.k_dl:  # every part as one array
            y = np.stack(users, axis=1)
        else:
            y = np.zeros((sc.n_pulses, sc.k_dl), complex)
            s = np.zeros((sc.n_pulses, sc.k_dl), complex)
            for l in np.flatnonzero(present):
                s[l] = c.parts['symbols'][l][0]
                y[l] = [c.parts[f'ue{k}'][l] for k in range(sc.k_dl)]
        d, positions = known.design, np.array(where)
        key = (design_id, positions.tobytes())
        if key not in self.gains:  # the same design and places CPI after CPI (a static scene): computed once
            self.gains[key] = dl_stream_gains(d.w, d.p_tx, sc, positions)
            if len(self.gains) > 8:
                self.gains.pop(next(iter(self.gains)))
        return measured_dl_sinr(y, s, d.code, self.gains[key], present)


def _design_id(c: ClosedCpi) -> str:
    """The design a CPI's DlReference names ('' if it was lost)."""
    return next((s[1] for s in c.parts['symbols'] if s is not None), '')


def main(argv: list[str] | None = None) -> int:
    return run_node(UeRx, argv, 'ue_rx')


if __name__ == '__main__':
    raise SystemExit(main())

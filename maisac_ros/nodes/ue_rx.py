"""ue_rx: the DL users' receivers — measured SINR per user per CPI.

Per CPI it pairs each user's L observations y_k[l] with the DL symbols s_k[l] of the CPI's
DlReference (bs_tx publishes it once per CPI: the known reference of a data-aided measurement)
and calls ``simulation.cpi.measured_dl_sinr(y, s)`` on the pulses that are complete; the LinkReport
also carries the design's closed-form SINR (min over pulses, from the design's metrics). The
reference fills the ``symbols`` part of all L pulses at once, so a lost or malformed one leaves
the CPI incomplete, like a lost observation; it also announces the CPI (a CPI whose every
observation was lost is still reported), so ue_rx needs no probing reference.
``sinr_dl_min_pulse`` is left empty: one pulse gives no SINR estimate.
"""

from __future__ import annotations

import json

import numpy as np
from maisac_msgs.msg import Design as DesignMsg
from maisac_msgs.msg import DlReference, LinkReport, Observation
from rclpy.serialization import deserialize_message

from maisac_ros.ros import topics
from maisac_ros.ros.codec import OBSERVATION_TYPE, MalformedMessage, decode_observation_scalar, peek_cpi, peek_design
from maisac_ros.ros.convert import cpi_end_stamp, header, msg_to_complex
from maisac_ros.ros.cpi_assembly import ClosedCpi, CpiAssembler
from maisac_ros.ros.node import EmulatorNode, run_node
from maisac_ros.ros.params import cpi_assembly_params
from maisac_ros.ros.qos import LATCHED_READER_QOS, PULSE_QOS, REPORT_WRITER_QOS
from maisac_ros.simulation.cpi import measured_dl_sinr

PARAMS = (*cpi_assembly_params('a message'),)


class UeRx(EmulatorNode):
    def __init__(self, **node_kwargs) -> None:
        super().__init__('ue_rx', PARAMS, **node_kwargs)
        sc = self.config.scenario
        self.parts = ('symbols',) + tuple(f'ue{k}' for k in range(sc.k_dl))
        self.assembler = CpiAssembler(sc.n_pulses, self.parts, self.params.max_open_cpis, self.params.cpi_timeout_s)
        self.design_sinr: dict[str, list[float]] = {}  # design_id -> min over pulses, per user
        self.pub = self.create_publisher(LinkReport, topics.LINK_REPORT, REPORT_WRITER_QOS)
        sub_ref = self.create_subscription(DlReference, topics.DL_REFERENCE, self.on_reference, PULSE_QOS)
        sub_o = self.create_subscription(Observation, topics.OBS_UE, self.on_obs, PULSE_QOS, raw=True)
        self.create_subscription(DesignMsg, topics.DESIGN, self.on_design, LATCHED_READER_QOS, raw=True)
        self.create_timer(0.1, self.on_timer)
        self.announce_ready_when([sub_ref, sub_o])

    def on_design(self, buf: bytes) -> None:
        peek = peek_design(buf)
        if peek is not None and not self.admit(peek[2], topics.DESIGN):
            return
        if peek is not None and peek[0] in self.design_sinr:
            return  # the same design again (lockstep)
        try:
            msg = deserialize_message(buf, DesignMsg)
            sinr = np.asarray(json.loads(msg.metrics_json).get('sinr_dl', []), float)
        except (ValueError, TypeError):
            return
        if peek is None and not self.admit(msg.run_id, topics.DESIGN):
            return
        if sinr.ndim == 2 and sinr.shape[1] == self.config.scenario.k_dl:
            self.design_sinr[msg.design_id] = sinr.min(axis=0).tolist()
            if len(self.design_sinr) > 64:
                self.design_sinr.pop(next(iter(self.design_sinr)))

    def on_reference(self, msg: DlReference) -> None:
        if not self.admit(msg.run_id, topics.DL_REFERENCE):
            return
        sc = self.config.scenario
        try:
            s = msg_to_complex(msg.symbols, (sc.n_pulses, sc.k_dl), 'DlReference.symbols')
        except MalformedMessage as err:
            self.dropped('DlReference', err)
            self._handle(self.assembler.malformed(int(msg.cpi)))
            return
        k, design_id = int(msg.cpi), msg.design_id
        self.assembler.started(k, msg.design_held)
        for l in range(sc.n_pulses):
            self._handle(self.assembler.add(k, l, 'symbols', (s[l], design_id)))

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
        self._handle(self.assembler.add(o.cpi, o.pulse, f'ue{o.observer_index}', o.combined))

    def on_timer(self) -> None:
        self._handle(self.assembler.expire())

    def _handle(self, closed: list[ClosedCpi]) -> None:
        sc = self.config.scenario
        for c in closed:
            rows = np.flatnonzero(c.present())
            design_id = next((s[1] for s in c.parts['symbols'] if s is not None), '')
            measured: list[float] = []
            if rows.size:
                s = np.array([c.parts['symbols'][l][0] for l in rows])  # (n, K)
                y = np.array([[c.parts[f'ue{k}'][l] for k in range(sc.k_dl)] for l in rows])
                measured = measured_dl_sinr(y, s).tolist()
            self.pub.publish(
                LinkReport(
                    header=header(cpi_end_stamp(self.config, c.cpi)),
                    run_id=self.run_gate.run_id,
                    cpi=c.cpi,
                    design_id=design_id,
                    sinr_dl_measured=measured,
                    sinr_dl_min_pulse=[],
                    sinr_dl_design=self.design_sinr.get(design_id, []),
                    complete=c.complete,
                )
            )
            self.publish_status(c)


def main(argv: list[str] | None = None) -> int:
    return run_node(UeRx, argv, 'ue_rx')


if __name__ == '__main__':
    raise SystemExit(main())

"""Base node of eve_detector and bs_sensing: collect one observer's L samples and the map reference
of their design: from the probing code, or - `references_from_designs` - from the Design (the
BS's trajectory-aware receiver). A reference-channel Eve (docs/model.md §9) needs no code: her
reference rides in her Observations."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from maisac_msgs.msg import Design as DesignMsg
from maisac_msgs.msg import ProbingReference
from rclpy.publisher import Publisher
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription

from maisac_ros.graph import topics
from maisac_ros.graph.cpi_assembly import ClosedCpi, CpiAssembler
from maisac_ros.model.ddmap import SampledMapReference
from maisac_ros.model.design import Design
from maisac_ros.ros.convert import ddmap_to_msg
from maisac_ros.ros.node import EmulatorNode
from maisac_ros.wire.cpi_batches import observation_batch_from_cpi_bytes
from maisac_ros.wire.messages import (
    OBSERVATION_CPI_TYPE,
    OBSERVATION_TYPE,
    cpi_end_stamp,
    decode_observation_scalar,
    peek_cpi,
    peek_design,
    peek_reference,
)
from maisac_ros.wire.values import MalformedMessage, complex_from_msg, design_from_msg


class _Reference(NamedTuple):
    code: np.ndarray  # (L,) probing code of one design
    reference: SampledMapReference  # dd_map's reference for it, built once


class SampledMapNode(EmulatorNode):
    """Shared by eve_detector and bs_sensing: collect one observer's L samples, wait for the code."""

    pub_map: Publisher  # the subclass's DDMap publisher
    observer = 'eve'
    obs_topic = topics.OBS_EVE
    uses_code = True  # False: process() gets no code reference and nothing waits for one

    def __init__(self, name: str, params, **node_kwargs) -> None:
        super().__init__(name, params, **node_kwargs)
        sc = self.config.scenario
        self.codes: dict[str, _Reference] = {}  # design_id -> probing code and its reference
        self.design_reference: Callable[[Design], SampledMapReference] | None = None  # references_from_designs
        self.waiting: list[ClosedCpi] = []  # closed CPIs whose code has not come yet
        self.assembler = CpiAssembler(sc.n_pulses, ('obs',), self.params.max_open_cpis, self.params.cpi_timeout_s)
        if self.params.transport == 'cpi':  # one ObservationCpi per CPI (docs/ros.md "Transports")
            self.sub_obs = self.subscription(topics.CPI_TOPICS[self.obs_topic], self.on_obs_cpi, raw=True)
        else:
            self.sub_obs = self.subscription(self.obs_topic, self.on_obs, raw=True)
        self.sub_ref = self.subscription(topics.PROBING_REFERENCE, self.on_ref, raw=True)
        self.create_timer(0.1, self.on_timer)
        self.n_samples = sc.n_rx if self.observer == 'bs' else 1

    def on_ref(self, buf: bytes) -> None:
        # one per CPI, but the code changes only with the design (design ids are content hashes):
        # deserialise only a design's first reference
        peek = peek_reference(buf)
        if peek is not None and not self.admit(peek[2], topics.PROBING_REFERENCE):
            return
        build = self.design_reference is None  # else the reference comes from the Design (on_design)
        if peek is None or (build and peek[0] not in self.codes):
            try:
                msg = deserialize_message(buf, ProbingReference)
                code = complex_from_msg(msg.code, (self.config.scenario.n_pulses,), 'ProbingReference.code')
            except (MalformedMessage, RuntimeError, ValueError) as err:
                self.dropped('ProbingReference', err)
                return
            if peek is None and not self.admit(msg.run_id, topics.PROBING_REFERENCE):
                return
            if build:
                self.codes[msg.design_id] = _Reference(code, SampledMapReference.build(code, self.config.scenario))
            peek = (msg.design_id, int(msg.cpi), msg.run_id, bool(getattr(msg, 'design_held', False)))
        self.assembler.started(peek[1], peek[3])
        self._retry_waiting()

    def references_from_designs(self, build: Callable[[Design], SampledMapReference]) -> Subscription:
        """Take each design's map reference from its Design message (/maisac/design, latched) instead
        of the probing code alone: ``build(design)`` (the BS's trajectory-aware receiver needs the
        Tx trajectory). The ProbingReference still opens each CPI. Returns the subscription."""
        self.design_reference = build
        return self.subscription(topics.DESIGN, self.on_design, raw=True)

    def on_design(self, buf: bytes) -> None:
        # the optimizer re-sends an unchanged design every CPI in lockstep: deserialise a new id only
        peek = peek_design(buf)
        if peek is not None and not self.admit(peek[2], topics.DESIGN):
            return
        if peek is not None and peek[0] in self.codes:
            return
        assert self.design_reference is not None
        try:
            msg = deserialize_message(buf, DesignMsg)
            design = design_from_msg(msg, self.config)
        except (MalformedMessage, RuntimeError, ValueError) as err:
            self.dropped('Design', err)
            return
        if peek is None and not self.admit(msg.run_id, topics.DESIGN):
            return
        self.codes[msg.design_id] = _Reference(design.code, self.design_reference(design))
        self._retry_waiting()

    def _retry_waiting(self) -> None:
        if len(self.codes) > 64:
            self.codes.pop(next(iter(self.codes)))
        waiting, self.waiting = self.waiting, []
        self._handle(waiting)

    def accept(self, obs) -> bool:
        return True

    def reject(self, obs) -> str | None:
        """Why a well-formed observation cannot be used (counted as malformed), or None."""
        return None

    def on_obs(self, buf: bytes) -> None:
        try:
            o = decode_observation_scalar(
                buf, n_pulses=self.config.scenario.n_pulses, n_samples=self.n_samples, observer=self.observer
            )
        except MalformedMessage as err:
            if self.admit_bytes(buf, OBSERVATION_TYPE, self.obs_topic):
                self.dropped('Observation', err)
                self._handle(self.assembler.malformed(peek_cpi(buf)))
            return
        if self.admit(o.run_id, self.obs_topic):
            self._take(o)

    def on_obs_cpi(self, buf: bytes) -> None:
        topic = topics.CPI_TOPICS[self.obs_topic]
        try:
            batch = observation_batch_from_cpi_bytes(
                buf, n_pulses=self.config.scenario.n_pulses, n_samples=self.n_samples, observer=self.observer
            )
        except MalformedMessage as err:
            if self.admit_bytes(buf, OBSERVATION_CPI_TYPE, topic):
                self.dropped('ObservationCpi', err)
                self._handle(self.assembler.malformed(peek_cpi(buf, OBSERVATION_CPI_TYPE)))
            return
        if not self.admit(batch.run_id, topic):
            return
        observations = batch.observations()
        if all(self.reject(o) is None and self.accept(o) for o in observations):  # the usual case: at once
            self._handle(self.assembler.add_cpi(batch.cpi, 'obs', observations, batch=batch.combined))
        else:
            for o in observations:
                self._take(o)

    def _take(self, o) -> None:
        """One decoded observation of this run: checked (`reject`), filtered (`accept`), assembled."""
        problem = self.reject(o)
        if problem is not None:
            self.dropped('Observation', MalformedMessage('Observation', problem))
            self._handle(self.assembler.malformed(o.cpi))
            return
        if self.accept(o):
            self._handle(self.assembler.add(o.cpi, o.pulse, 'obs', o))

    def on_timer(self) -> None:
        self._handle(self.assembler.expire())

    def _handle(self, closed: list[ClosedCpi]) -> None:
        for c in closed:
            obs = [o for o in c.parts['obs'] if o is not None]
            if not obs:  # nothing arrived: only the status
                self.publish_status(c)
                continue
            design_id = obs[0].design_id
            ref = self.codes.get(design_id) if self.uses_code else None
            if ref is None and self.uses_code:
                self.waiting.append(c)  # the reference is on its way
                if len(self.waiting) > 8:
                    lost = self.waiting.pop(0)
                    self.get_logger().warning(f'CPI {lost.cpi}: no map reference for its design; skipped')
                    self.publish_status(lost)
                continue
            samples = c.batches.get('obs')  # the CPI transport's L samples as they came
            if samples is None:
                samples = np.array([0j if o is None else o.combined for o in c.parts['obs']])
            if ref is None:  # a node that does not use the code: its reference is in its observations
                self.process_without_code(c, samples, design_id)
            else:
                self.process(c, samples, ref.reference, design_id)
            self.publish_status(c)

    def publish_map(
        self, c: ClosedCpi, power: np.ndarray, design_id: str, observer_index: int, reference: str = 'code'
    ) -> None:
        """The CPI's DDMap, only while someone subscribes (a viewer, a recorder, a test): the map is
        the largest per-CPI message, and building and sending it costs as much as the detection."""
        if not self.pub_map.get_subscription_count():
            return
        sc = self.config.scenario
        self.pub_map.publish(
            ddmap_to_msg(
                power,
                sc.delay_bins,
                sc.doppler_bins_hz,
                cpi=c.cpi,
                observer=self.observer,
                observer_index=observer_index,
                design_id=design_id,
                complete=c.complete,
                pulses_used=c.received,
                stamp_s=cpi_end_stamp(self.config, c.cpi),
                reference=reference,
                run_id=self.run_gate.run_id,
            )
        )

    def process(self, c: ClosedCpi, samples: np.ndarray, reference: SampledMapReference, design_id: str) -> None:
        """One closed CPI: samples (L,) (0 where a pulse is missing) -> map, decision, publish."""
        raise NotImplementedError

    def process_without_code(self, c: ClosedCpi, samples: np.ndarray, design_id: str) -> None:
        """`process` of a node that does not use the code (``uses_code`` False): its reference is
        in its observations (``c.parts['obs']``)."""
        raise NotImplementedError

"""eve_detector: Eve's DD map per CPI from her observations and the public probing reference,
and one detector's decision on it.

Per CPI: ``ddmap.dd_map(samples, code, scenario)`` on her L observations (a pulse that never
came enters as 0 and the map is flagged incomplete), then
``detectors.decide(make_detector(detector, config, **detector_params), map, scenario)``.
Outputs go to /maisac/eve/<detector>/{dd_map,detection}, so several detectors (one node each,
e.g. ``-r __node:=eve_ca_cfar -p detector:=ca_cfar``) run side by side on one stream.
"""
from __future__ import annotations

import json
from typing import NamedTuple

import numpy as np
from maisac_msgs.msg import DDMap, Detection, Observation, ProbingReference
from rclpy.serialization import deserialize_message

from ..ddmap import SampledMapReference
from ..detector_registry import available_detectors, make_detector
from ..detectors import decide
from ..errors import MaisacInputError
from ..ros import topics
from ..ros.convert import MalformedMessage, cpi_end_stamp, ddmap_to_msg, detection_to_msg, msg_to_complex
from ..ros.qos import DESIGN_QOS, PULSE_QOS, REPORT_WRITER_QOS
from .common import ClosedCpi, CpiAssembler, EmulatorNode, Param, ParameterError, cpi_assembly_params, run_node
from .wire import decode_observation_scalar, peek_cpi, peek_reference

PARAMS = (
    Param('detector', 'paper', 'detector name from the registry (paper, ca_cfar, os_cfar, go_cfar, argmax, '
          'or a plug-in)'),
    Param('detector_params', '', "JSON object of the detector's keyword parameters; '' = defaults"),
    Param('observer_index', -1, "process only Eve observations with this observer_index; -1 = any", lo=-1,
          hi=10**6),
    *cpi_assembly_params('an observation'),
)


class _Reference(NamedTuple):
    code: np.ndarray                  # (L,) probing code of one design
    reference: SampledMapReference    # dd_map's reference for it, built once


class SampledMapNode(EmulatorNode):
    """Shared by eve_detector and bs_sensing: collect one observer's L samples, wait for the code."""

    observer = 'eve'
    obs_topic = topics.OBS_EVE

    def __init__(self, name: str, params, **node_kwargs) -> None:
        super().__init__(name, params, **node_kwargs)
        sc = self.config.scenario
        self.codes: dict[str, _Reference] = {}               # design_id -> probing code and its reference
        self.waiting: list[ClosedCpi] = []                   # closed CPIs whose code has not come yet
        self.assembler = CpiAssembler(sc.n_pulses, ('obs',), self.p.max_open_cpis, self.p.cpi_timeout_s)
        self.sub_obs = self.create_subscription(Observation, self.obs_topic, self.on_obs, PULSE_QOS, raw=True)
        self.sub_ref = self.create_subscription(ProbingReference, topics.PROBING_REFERENCE, self.on_ref, DESIGN_QOS,
                                                raw=True)
        self.create_timer(0.1, self.on_timer)
        self.n_samples = sc.n_rx if self.observer == 'bs' else 1

    def on_ref(self, buf: bytes) -> None:
        # one per CPI, but the code changes only with the design (design ids are content hashes):
        # deserialise only a design's first reference
        peek = peek_reference(buf)
        if peek is None or peek[0] not in self.codes:
            try:
                msg = deserialize_message(buf, ProbingReference)
                code = msg_to_complex(msg.code, (self.config.scenario.n_pulses,), 'ProbingReference.code')
            except (MalformedMessage, RuntimeError, ValueError) as err:
                self.dropped('ProbingReference', err)
                return
            self.codes[msg.design_id] = _Reference(code, SampledMapReference.build(code, self.config.scenario))
            peek = (msg.design_id, int(msg.cpi))
        self.assembler.started(peek[1])
        if len(self.codes) > 64:
            self.codes.pop(next(iter(self.codes)))
        waiting, self.waiting = self.waiting, []
        self._handle(waiting)

    def accept(self, obs) -> bool:
        return True

    def on_obs(self, buf: bytes) -> None:
        try:
            o = decode_observation_scalar(buf, n_pulses=self.config.scenario.n_pulses, n_samples=self.n_samples,
                                   observer=self.observer)
        except MalformedMessage as err:
            self.dropped('Observation', err)
            self._handle(self.assembler.malformed(peek_cpi(buf)))
            return
        if self.accept(o):
            self._handle(self.assembler.add(o.cpi, o.pulse, 'obs', o))

    def on_timer(self) -> None:
        self._handle(self.assembler.expire())

    def _handle(self, closed: list[ClosedCpi]) -> None:
        for c in closed:
            obs = [o for o in c.parts['obs'] if o is not None]
            if not obs:                                     # nothing arrived: only the status
                self.publish_status(c)
                continue
            design_id = obs[0].design_id
            ref = self.codes.get(design_id)
            if ref is None:
                self.waiting.append(c)                      # the reference is on its way
                if len(self.waiting) > 8:
                    lost = self.waiting.pop(0)
                    self.get_logger().warning(f'CPI {lost.cpi}: no probing reference for its design; skipped')
                    self.publish_status(lost)
                continue
            samples = np.array([0j if o is None else o.combined for o in c.parts['obs']])
            self.process(c, samples, ref.reference, design_id)
            self.publish_status(c)

    def publish_map(self, c: ClosedCpi, power: np.ndarray, design_id: str, observer_index: int) -> None:
        """The CPI's DDMap, only while someone subscribes (a viewer, a recorder, a test): the map is
        the largest per-CPI message, and building and sending it costs as much as the detection."""
        if not self.pub_map.get_subscription_count():
            return
        sc = self.config.scenario
        self.pub_map.publish(ddmap_to_msg(
            power, sc.delay_bins, sc.doppler_bins_hz, cpi=c.cpi, observer=self.observer, observer_index=observer_index,
            design_id=design_id, complete=c.complete, pulses_used=c.received,
            stamp_s=cpi_end_stamp(self.config, c.cpi)))

    def process(self, c: ClosedCpi, samples: np.ndarray, reference: SampledMapReference, design_id: str) -> None:
        """One closed CPI: samples (L,) (0 where a pulse is missing) -> map, decision, publish."""
        raise NotImplementedError


class EveDetector(SampledMapNode):
    def __init__(self, **node_kwargs) -> None:
        super().__init__('eve_detector', PARAMS, **node_kwargs)
        name = self.p.detector
        if name not in available_detectors():
            raise ParameterError(f'{self.get_name()}.detector', 'one of ' + ', '.join(sorted(available_detectors())),
                                 name)
        try:
            params = json.loads(self.p.detector_params) if self.p.detector_params.strip() else {}
        except json.JSONDecodeError as exc:
            raise ParameterError(f'{self.get_name()}.detector_params', 'a JSON object', str(exc)) from None
        if not isinstance(params, dict):
            raise ParameterError(f'{self.get_name()}.detector_params', 'a JSON object', self.p.detector_params)
        try:
            self.detector = make_detector(name, self.config, **params)
        except (MaisacInputError, TypeError, ValueError) as exc:
            raise ParameterError(f'{self.get_name()}.detector_params', f'valid parameters of {name}', str(exc)) \
                from None
        self.pub_map = self.create_publisher(DDMap, topics.eve_dd_map(name), REPORT_WRITER_QOS)
        self.pub_det = self.create_publisher(Detection, topics.eve_detection(name), REPORT_WRITER_QOS)
        self.announce_ready_when([self.sub_obs, self.sub_ref])
        self.get_logger().info(f'detector {name} {params or ""} -> {topics.eve_namespace(name)}')

    def accept(self, obs) -> bool:
        return self.p.observer_index < 0 or obs.observer_index == self.p.observer_index

    def process(self, c: ClosedCpi, samples: np.ndarray, reference: SampledMapReference, design_id: str) -> None:
        sc = self.config.scenario
        power = reference.map(samples)                                  # = ddmap.dd_map(samples, code, sc)
        dec = decide(self.detector, power, sc)
        self.pub_det.publish(detection_to_msg(dec, power, self.config, cpi=c.cpi, detector=self.p.detector,
                                              observer='eve', complete=c.complete))       # the latency path
        index = next(o.observer_index for o in c.parts['obs'] if o is not None)
        self.publish_map(c, power, design_id, index)


def main(argv: list[str] | None = None) -> int:
    return run_node(EveDetector, argv, 'eve_detector')


if __name__ == '__main__':
    raise SystemExit(main())

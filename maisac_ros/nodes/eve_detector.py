"""eve_detector: Eve's DD map per CPI from her observations and the public probing reference,
and one detector's decision on it.

Per CPI: ``model.ddmap.dd_map(samples, code, scenario)`` on her L observations (a pulse that never
came enters as 0 and the map is flagged incomplete), then
``detectors.decide(make_detector(detector, config, **detector_params), map, scenario)``.
Outputs go to /maisac/eve/<detector>/{dd_map,detection}, so several detectors (one node each,
e.g. ``-r __node:=eve_ca_cfar -p detector:=ca_cfar``) run side by side on one stream.
"""

from __future__ import annotations

import json

import numpy as np
from maisac_msgs.msg import DDMap, Detection

from maisac_ros.detectors.base import decide
from maisac_ros.detectors.registry import available_detectors, make_detector
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.ddmap import SampledMapReference
from maisac_ros.ros import topics
from maisac_ros.ros.convert import detection_to_msg
from maisac_ros.ros.cpi_assembly import ClosedCpi
from maisac_ros.ros.map_node import SampledMapNode
from maisac_ros.ros.node import run_node
from maisac_ros.ros.params import Param, ParameterError, cpi_assembly_params
from maisac_ros.ros.qos import REPORT_WRITER_QOS

PARAMS = (
    Param(
        'detector', 'paper', 'detector name from the registry (paper, ca_cfar, os_cfar, go_cfar, argmax, or a plug-in)'
    ),
    Param('detector_params', '', "JSON object of the detector's keyword parameters; '' = defaults"),
    Param('observer_index', -1, 'process only Eve observations with this observer_index; -1 = any', lo=-1, hi=10**6),
    *cpi_assembly_params('an observation'),
)


class EveDetector(SampledMapNode):
    def __init__(self, **node_kwargs) -> None:
        super().__init__('eve_detector', PARAMS, **node_kwargs)
        name = self.params.detector
        if name not in available_detectors():
            raise ParameterError(
                f'{self.get_name()}.detector', 'one of ' + ', '.join(sorted(available_detectors())), name
            )
        try:
            params = json.loads(self.params.detector_params) if self.params.detector_params.strip() else {}
        except json.JSONDecodeError as exc:
            raise ParameterError(f'{self.get_name()}.detector_params', 'a JSON object', str(exc)) from None
        if not isinstance(params, dict):
            raise ParameterError(f'{self.get_name()}.detector_params', 'a JSON object', self.params.detector_params)
        try:
            self.detector = make_detector(name, self.config, **params)
        except (MaisacInputError, TypeError, ValueError) as exc:
            raise ParameterError(
                f'{self.get_name()}.detector_params', f'valid parameters of {name}', str(exc)
            ) from None
        self.pub_map = self.create_publisher(DDMap, topics.eve_dd_map(name), REPORT_WRITER_QOS)
        self.pub_det = self.create_publisher(Detection, topics.eve_detection(name), REPORT_WRITER_QOS)
        self.announce_ready_when([self.sub_obs, self.sub_ref])
        self.get_logger().info(f'detector {name} {params or ""} -> {topics.eve_namespace(name)}')

    def accept(self, obs) -> bool:
        return self.params.observer_index < 0 or obs.observer_index == self.params.observer_index

    def process(self, c: ClosedCpi, samples: np.ndarray, reference: SampledMapReference, design_id: str) -> None:
        sc = self.config.scenario
        power = reference.map(samples)  # = ddmap.dd_map(samples, code, sc)
        dec = decide(self.detector, power, sc)
        self.pub_det.publish(
            detection_to_msg(
                dec, power, self.config, cpi=c.cpi, detector=self.params.detector, observer='eve', complete=c.complete
            )
        )  # the latency path
        index = next(o.observer_index for o in c.parts['obs'] if o is not None)
        self.publish_map(c, power, design_id, index)


def main(argv: list[str] | None = None) -> int:
    return run_node(EveDetector, argv, 'eve_detector')


if __name__ == '__main__':
    raise SystemExit(main())

"""bs_sensing: the BS's DD map per CPI (after the target-matched combiner) and its true-bin test.

Per CPI: ``model.bs_receiver.bs_sampled_reference(code, P_t, config).map(combined)`` and
``detectors.bs_detection`` — the BS tests its own hypothesis, D_BS(true bin) > mean + beta_th std
over Omega \\ (G_true u G_dum) (the paper's §V rule; docs/model.md §5-§6). The Detection's outcome
is ``true`` (detected) or ``none``; ``detected_cells`` lists every bin above the threshold outside
the dummy's guard.

The receiver (parameter ``bs_receiver``; ``config``, the default, is the config's
``sensing.bs_receiver`` - the one the optimizer designed for and `simulate_cpi` uses; ``matched``
or ``aware`` override it, e.g. to watch a design made for one receiver with the other):
``matched`` correlates with the probing code (``model.ddmap.dd_map``; the ProbingReference
suffices), ``aware`` with the per-pulse reference of the design's Tx trajectory (docs/model.md
§9), which it takes from the design's message on /maisac/design (latched). Its DDMap and
Detection say which: ``reference`` is ``code`` or ``aware``.
"""

from __future__ import annotations

import numpy as np

from maisac_ros.config import BS_RECEIVERS
from maisac_ros.detectors.base import NONE, TRUE, Decisions
from maisac_ros.detectors.paper import PaperDetector, bs_detection
from maisac_ros.graph import topics
from maisac_ros.graph.cpi_assembly import ClosedCpi
from maisac_ros.graph.params import Param
from maisac_ros.model.bs_receiver import bs_sampled_reference
from maisac_ros.model.ddmap import SampledMapReference
from maisac_ros.model.design import Design
from maisac_ros.model.surrogates import map_regions
from maisac_ros.nodes.eve_detector import PARAMS as EVE_PARAMS
from maisac_ros.ros.convert import detection_to_msg
from maisac_ros.ros.map_node import SampledMapNode
from maisac_ros.ros.node import run_node

PARAMS = (
    Param(
        'bs_receiver',
        'config',
        "the BS's matched filter: matched (the probing code), aware (the per-pulse reference of the "
        "design's Tx trajectory, docs/model.md §9), config (sensing.bs_receiver)",
        choices=('config', *BS_RECEIVERS),
    ),
    *(p for p in EVE_PARAMS if p.name in ('cpi_timeout_s', 'max_open_cpis')),
)


class BsSensing(SampledMapNode):
    observer = 'bs'
    obs_topic = topics.OBS_BS

    def __init__(self, **node_kwargs) -> None:
        super().__init__('bs_sensing', PARAMS, **node_kwargs)
        sc, sen = self.config.scenario, self.config.sensing
        self.regions = map_regions(sc, sen)
        self.cells = PaperDetector.for_bs(self.regions, sen.beta_th)
        self.pub_map = self.publisher(topics.BS_DD_MAP)
        self.pub_det = self.publisher(topics.BS_DETECTION)
        choice = self.params.bs_receiver
        self.receiver = sen.bs_receiver if choice == 'config' else choice
        self.reference_label = 'aware' if self.receiver == 'aware' else 'code'  # DDMap/Detection.reference
        inputs = [self.sub_obs, self.sub_ref]
        if self.receiver == 'aware':
            inputs.append(self.references_from_designs(self.aware_reference))
        self.announce_ready_when(inputs)
        self.get_logger().info(f'{self.receiver} receiver')

    def aware_reference(self, design: Design) -> SampledMapReference:
        """The trajectory-aware map reference of one design (its code and Tx trajectory)."""
        return bs_sampled_reference(design.code, design.p_tx, self.config, 'aware')

    def process(self, c: ClosedCpi, samples: np.ndarray, reference: SampledMapReference, design_id: str) -> None:
        sc, sen = self.config.scenario, self.config.sensing
        power = reference.map(samples)  # = bs_sampled_reference(code, P_t, config, receiver).map(samples)
        self.publish_map(c, power, design_id, 0, reference=self.reference_label)
        detected, eta = bs_detection(power, self.regions, sen.beta_th, sc.true_index)
        ti = sc.true_index
        n_f = sc.doppler_bins_hz.size
        cells, _ = self.cells.detect(power)
        dec = Decisions(
            cell=np.array(ti[0] * n_f + ti[1] if detected else -1),
            outcome=np.array(TRUE if detected else NONE),
            peak=np.array(power[ti]),
            threshold=np.array(eta),
            detected=cells,
        )
        self.pub_det.publish(
            detection_to_msg(
                dec,
                power,
                self.config,
                cpi=c.cpi,
                detector='paper',
                observer='bs',
                complete=c.complete,
                run_id=self.run_gate.run_id,
                reference=self.reference_label,
            )
        )


def main(argv: list[str] | None = None) -> int:
    return run_node(BsSensing, argv, 'bs_sensing')


if __name__ == '__main__':
    raise SystemExit(main())

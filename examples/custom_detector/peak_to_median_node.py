"""A custom Eve detector as its own ROS 2 node: maisac_ros's eve_detector with this example's
PeakToMedianDetector (no install needed), side by side with the built-in detector nodes.

    .venv/bin/python examples/custom_detector/peak_to_median_node.py --ros-args -p ratio_db:=8.0

Same inputs as eve_detector (/maisac/obs/eve, /maisac/probing_reference); outputs
/maisac/eve/peak_to_median/{dd_map,detection}; CpiStatus and /maisac/ready like every consumer.
"""

import sys

from example_det import PeakToMedianDetector

from maisac_ros.graph import topics
from maisac_ros.graph.params import Param
from maisac_ros.nodes.eve_detector import PARAMS, EveDetector
from maisac_ros.ros.map_node import SampledMapNode
from maisac_ros.ros.node import run_node

NAME = 'peak_to_median'


class PeakToMedianNode(EveDetector):
    """eve_detector's CPI assembly, map and decision; only the detector is ours."""

    def __init__(self) -> None:
        SampledMapNode.__init__(
            self,
            'eve_' + NAME,
            PARAMS + (Param('ratio_db', 10.0, 'detect cells above the median by this ratio [dB]', lo=0.0),),
        )
        self.params.detector = NAME  # the name on its Detection messages
        self.detector = PeakToMedianDetector(self.params.ratio_db)
        self.pub_map = self.publisher(topics.eve_dd_map(NAME))  # type and QoS from the graph's table
        self.pub_det = self.publisher(topics.eve_detection(NAME))
        self.announce_ready_when([self.sub_obs, self.sub_ref])


if __name__ == '__main__':
    sys.exit(run_node(PeakToMedianNode, sys.argv, 'eve_' + NAME))

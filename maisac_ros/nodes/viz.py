"""viz: the run in standard message types, for RViz, Foxglove and PlotJuggler (docs/ros.md).

Subscribes to the design, the BS's DD map, each Eve detector's DD map and decision (its
``detectors``, the Eve labels; the launchers set them) and the link report; publishes what
`maisac_ros.viz.standard_feed.StandardFeed` makes of them (one core, no rclpy there): per map a
``32FC1`` and an ``rgb8`` ``sensor_msgs/msg/Image``, the scene as a
``visualization_msgs/msg/MarkerArray`` (frame ``map``, metres), the DL SINR, Psi_E and each
decision as ``std_msgs``. Topic names: `maisac_ros.graph.topics` (``/maisac/viz/...``). A message
is built only while its topic has a subscriber (a viewer, the recorder), as the DD maps are.

The DD maps are the graph's largest messages, and their nodes build them only while subscribed:
the viz node subscribes a map only while someone watches its images (checked every 0.2 s: a
viewer that comes sees them from the next CPIs), so a graph nobody watches pays nothing for them.
With ``maps_from_start`` (the launchers set it when the recorder records the images) it takes
every map from the start, and its ready waits for them, so the bag has every CPI's images.

In the graph by default; ``maisac launch --no-viz`` (``maisac_launch.viz: false``, the launch
file's ``viz:=false``) leaves it out. Its motion parameters and ``eve_position_m`` describe the
scene the channel moves: the launchers give it the channel's (`maisac_ros.graph.build.SCENE_PARAMS`);
started by hand, keep them equal to the channel's. With ``n_cpis`` > 0 it exits 0 once it has
shown every CPI 0 .. n_cpis-1 (the images too with ``maps_from_start``), or ``timeout_s`` after
its last input.
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable
from typing import Any

from maisac_msgs.msg import DDMap, Detection, LinkReport
from maisac_msgs.msg import Design as DesignMsg
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription

from maisac_ros.config import Config
from maisac_ros.graph import topics
from maisac_ros.graph.description import VIZ_EVE_OUTPUTS, node_spec
from maisac_ros.graph.params import Param, eve_position_params, motion_params
from maisac_ros.model.scene import SceneMotion, eve_start
from maisac_ros.ros.node import EmulatorNode, run_node
from maisac_ros.viz.standard_feed import Outgoing, StandardFeed
from maisac_ros.wire.messages import peek_design
from maisac_ros.wire.values import MalformedMessage, ddmap_arrays, design_from_msg, float_array, seconds

__all__ = ['Viz', 'check_params', 'main']

PARAMS = (
    Param('detectors', ['paper'], 'Eve labels whose maps and decisions to show (the launchers set them)'),
    Param('n_cpis', 20, 'exit 0 once every CPI 0 .. n_cpis-1 is shown; 0 = until stopped', lo=0, hi=2**31 - 1),
    Param('timeout_s', 10.0, 'with n_cpis: stop waiting this long after the last input [s]', lo=0.1, hi=3600.0),
    Param(
        'maps_from_start',
        False,
        'subscribe the DD maps from the start (ready waits for them): every CPI has its images; '
        'false = only while someone watches an image topic',
    ),
    *eve_position_params(),  # the channel's
    *motion_params(with_eve=True),
)

#: How often the node looks whether anyone watches the images of a map [s].
WATCH_CHECK_S = 0.2


def check_params(values: Any, config: Config, name: str = 'viz') -> None:
    """The checks beyond each Param's own range (the node's and `maisac launch`'s, before it starts)."""
    eve_start(config, values.eve_grid_index, values.eve_position_m, name)


class Viz(EmulatorNode):
    """The adapter: messages in -> `StandardFeed` -> CDR bytes out."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__('viz', PARAMS, **node_kwargs)
        labels = [str(d) for d in self.params.detectors if str(d)]
        if not labels:
            raise self.invalid('detectors', 'a non-empty list of Eve labels', self.params.detectors)
        for label in labels:
            topics.eve_namespace(label)  # a bad label fails here, named
        eve0, _ = eve_start(self.config, self.params.eve_grid_index, self.params.eve_position_m, self.get_name())
        self.feed = StandardFeed(
            self.config,
            labels,
            SceneMotion.from_params(self.config, self.params, 'viz'),
            eve0,
            watched=lambda topic: self.pubs[topic].get_subscription_count() > 0,
        )
        spec = node_spec('viz')
        self.pubs = {topic: self.publisher(topic) for topic in spec.publishes if topic.startswith(topics.VIZ_PREFIX)}
        for label in labels:
            for leaf in VIZ_EVE_OUTPUTS:
                topic = f'{topics.viz_eve_namespace(label)}/{leaf}'
                self.pubs[topic] = self.publisher(topic)
        inputs = [
            self.subscription(topics.DESIGN, self.on_design, raw=True),
            self.subscription(topics.LINK_REPORT, self.on_link, side='collector', raw=True),
        ]
        for label in labels:
            inputs.append(
                self.subscription(
                    topics.eve_detection(label), functools.partial(self.on_detection, label), side='collector', raw=True
                )
            )
        #: map topic -> (its callback, the image topics that want it)
        self.map_inputs: dict[str, tuple[Callable[[bytes], None], tuple[str, ...]]] = {
            topics.BS_DD_MAP: (self.on_bs_map, (topics.VIZ_BS_MAP_DB, topics.VIZ_BS_MAP_RGB))
        }
        for label in labels:
            images = tuple(f'{topics.viz_eve_namespace(label)}/{leaf}' for leaf in ('map_db', 'map_rgb'))
            self.map_inputs[topics.eve_dd_map(label)] = (functools.partial(self.on_eve_map, label), images)
        self.map_subs: dict[str, Subscription] = {}
        if self.params.maps_from_start:
            for topic in self.map_inputs:
                inputs.append(self._subscribe_map(topic))
        self.last_input = time.monotonic()
        self.create_timer(WATCH_CHECK_S, self.on_timer)
        self.announce_ready_when(inputs)

    def _subscribe_map(self, topic: str) -> Subscription:
        self.map_subs[topic] = self.subscription(topic, self.map_inputs[topic][0], side='collector', raw=True)
        return self.map_subs[topic]

    def _follow_viewers(self) -> None:
        """Subscribe a DD map while anyone watches its images; leave it when nobody does."""
        for topic, (_, images) in self.map_inputs.items():
            watched = any(self.pubs[t].get_subscription_count() > 0 for t in images)
            if watched and topic not in self.map_subs:
                self._subscribe_map(topic)
            elif not watched and topic in self.map_subs:
                self.destroy_subscription(self.map_subs.pop(topic))

    # --- inputs -----------------------------------------------------------------------------
    def _publish(self, items: list[Outgoing]) -> None:
        for topic, _, data in items:
            self.pubs[topic].publish(data)
        self.last_input = time.monotonic()

    def _decode(self, buf: bytes, cls: type, what: str) -> Any | None:
        try:
            msg: Any = deserialize_message(buf, cls)
        except (RuntimeError, ValueError) as err:
            self.dropped(what, err)
            return None
        return msg if self.admit(msg.run_id, what) else None

    def on_design(self, buf: bytes) -> None:
        peek = peek_design(buf)  # re-sent every CPI in lockstep: decode a new id only
        if peek is not None and (peek[0] in self.feed.designs or not self.admit(peek[2], topics.DESIGN)):
            return
        msg = self._decode(buf, DesignMsg, topics.DESIGN)
        if msg is None:
            return
        try:
            design = design_from_msg(msg, self.config)
            metrics = json.loads(msg.metrics_json) if msg.metrics_json else {}
        except (MalformedMessage, ValueError) as err:
            self.dropped('Design', err)
            return
        self._publish(self.feed.design(msg.design_id, design.p_tx, design.p_rx, design.rho, metrics))

    def _map(self, buf: bytes, topic: str) -> tuple[Any, Any] | None:
        msg = self._decode(buf, DDMap, topic)
        if msg is None:
            return None
        sc = self.config.scenario
        try:
            arrays = ddmap_arrays(msg, (sc.delay_bins.size, sc.doppler_bins_hz.size))
        except MalformedMessage as err:
            self.dropped('DDMap', err)
            return None
        return msg, arrays.power

    def on_bs_map(self, buf: bytes) -> None:
        got = self._map(buf, topics.BS_DD_MAP)
        if got is not None:
            msg, power = got
            self._publish(self.feed.bs_map(int(msg.cpi), power, seconds(msg.header.stamp), msg.design_id))

    def on_eve_map(self, label: str, buf: bytes) -> None:
        got = self._map(buf, topics.eve_dd_map(label))
        if got is not None:
            msg, power = got
            stamp = seconds(msg.header.stamp)
            self._publish(self.feed.eve_map(label, int(msg.cpi), power, stamp, msg.design_id))

    def on_detection(self, label: str, buf: bytes) -> None:
        msg = self._decode(buf, Detection, topics.eve_detection(label))
        if msg is not None:
            self._publish(self.feed.detection(label, int(msg.cpi), msg.outcome))

    def on_link(self, buf: bytes) -> None:
        msg = self._decode(buf, LinkReport, topics.LINK_REPORT)
        if msg is None:
            return
        measured = msg.sinr_dl_measured
        try:  # an empty list is no estimate (LinkReport.msg), not a malformed one
            shape = (0,) if len(measured) == 0 else (self.config.scenario.k_dl,)
            sinr = float_array(measured, shape, 'LinkReport.sinr_dl_measured')
        except MalformedMessage as err:
            self.dropped('LinkReport', err)
            return
        self._publish(self.feed.link_report(int(msg.cpi), sinr, msg.design_id))

    # --- end --------------------------------------------------------------------------------
    def _counts(self) -> str:
        return ', '.join(f'{topic} {n}' for topic, n in sorted(self.feed.shown.items()))

    def on_timer(self) -> None:
        if not self.params.maps_from_start:
            self._follow_viewers()
        n = self.params.n_cpis
        if n and self.exit_code is None and self.feed.complete_through(n, images=self.params.maps_from_start):
            self.get_logger().info(f'shown every CPI 0 .. {n - 1}: {self._counts()}')
            self.exit_code = 0
        elif (
            n
            and self.exit_code is None
            and self.feed.shown
            and time.monotonic() - self.last_input > self.params.timeout_s
        ):
            self.get_logger().warning(f'no input for {self.params.timeout_s:g} s; shown: {self._counts()}')
            self.exit_code = 0

    def shutdown(self) -> None:
        if self.context.ok():
            self.get_logger().info(f'shown: {self._counts() or "nothing"}')
        super().shutdown()


def main(argv: list[str] | None = None) -> int:
    return run_node(Viz, argv, 'viz')


if __name__ == '__main__':
    raise SystemExit(main())

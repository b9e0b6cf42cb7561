"""rerun_viz: the live rerun view of the emulator (DD maps, antennas, decisions, SINRs).

    rerun_viz --ros-args -p output_file:=run.rrd [-p spawn:=true] [-p serve:=true] [-p config_file:=paper.yaml]

Subscribes to every known maisac topic (and any other under ``prefix`` found on the graph) and
hands each message to `maisac_ros.viz.rerun.RerunLogger`, the same code ``maisac view BAG`` runs on a
recorded bag, so the live and the offline views are identical. The recording is saved to
``output`` (.rrd) and/or sent to a spawned viewer or served over gRPC; SIGINT/SIGTERM flush it
and write the .rrd footer.
"""

from __future__ import annotations

import sys
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from maisac_ros.config import load_config
from maisac_ros.ros.convert import msg_class
from maisac_ros.ros.environment import prepare_node_process
from maisac_ros.ros.graph import known_topics
from maisac_ros.ros.node import make_executor
from maisac_ros.ros.qos import QOS_CLASSES, subscription_qos
from maisac_ros.viz.rerun import RerunLogger, default_blueprint, make_recording

__all__ = ['RerunVizNode', 'main']


class RerunVizNode(Node):
    """Every maisac message -> RerunLogger.log_message."""

    def __init__(self, **kwargs: Any):
        super().__init__('rerun_viz', **kwargs)
        d = self.declare_parameter
        d('output_file', '', ParameterDescriptor(description='.rrd file to save ("" = none)'))
        d('spawn', False, ParameterDescriptor(description='spawn a rerun viewer'))
        d('serve', False, ParameterDescriptor(description='serve the recording over gRPC'))
        d('config_file', '', ParameterDescriptor(description="scenario YAML; '' = config/paper.yaml"))
        d('prefix', '/maisac', ParameterDescriptor(description='namespace to show'))
        d('discovery_period_s', 0.5, ParameterDescriptor(description='graph polling period [s]'))
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        self.config = load_config(g('config_file') or None)
        self.prefix = str(g('prefix')).rstrip('/') or '/'
        self.rec = make_recording()
        blueprint = default_blueprint()
        if g('output_file'):
            self.rec.save(str(g('output_file')), default_blueprint=blueprint)
        if g('spawn'):
            import os

            from maisac_ros.commands.bags import rerun_cli_environment

            os.environ.update(rerun_cli_environment())
            self.rec.spawn(default_blueprint=blueprint)
        if g('serve'):
            url = self.rec.serve_grpc(default_blueprint=blueprint)
            self.get_logger().info(f'serving the recording at {url}')
        self.viz = RerunLogger(self.config, self.rec)
        self._subs: dict[str, Any] = {}
        for topic, (msg_type, cls) in known_topics().items():
            if self._under_prefix(topic):
                self._subscribe(topic, msg_type, subscription_qos(None, QOS_CLASSES[cls]))
        self.create_timer(float(g('discovery_period_s')), self._discover)
        self.get_logger().info(
            f'showing {len(self._subs)} topics' + (f', saving {g("output_file")}' if g('output_file') else '')
        )

    def _under_prefix(self, topic: str) -> bool:
        return self.prefix == '/' or topic.startswith(self.prefix + '/')

    def _subscribe(self, topic: str, msg_type: str, qos) -> None:
        def on_message(msg: Any, msg_type: str = msg_type) -> None:
            try:
                self.viz.log_message(msg_type, msg)
            except (ValueError, TypeError) as err:  # malformed message: count and go on
                self.get_logger().warning(f'{topic}: not shown ({err})')

        self._subs[topic] = self.create_subscription(msg_class(msg_type), topic, on_message, qos)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not types or not self._under_prefix(topic):
                continue
            if not types[0].startswith('maisac_msgs/'):
                continue
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
            if offered:
                self._subscribe(topic, types[0], subscription_qos(offered, None))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def main(argv: list[str] | None = None) -> int:
    prepare_node_process()
    args = sys.argv if argv is None else argv
    node = None
    try:
        with rclpy.init(args=args):
            node = RerunVizNode()
            executor = make_executor('events')
            executor.add_node(node)
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.close()
    return 0


if __name__ == '__main__':
    sys.exit(main())

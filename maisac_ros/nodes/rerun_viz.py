"""rerun_viz: the live rerun view of the emulator (DD maps, antennas, decisions, SINRs).

    rerun_viz --ros-args -p output_file:=run.rrd [-p spawn:=true] [-p serve:=true] [-p config_file:=paper.yaml]

Subscribes to every known maisac topic (and any other under ``prefix`` found on the graph) and
hands each message, as raw bytes decoded by `maisac_ros.wire.dynamic` like a bag's, to
`maisac_ros.viz.rerun.RerunLogger`, the same code ``maisac view BAG`` runs on a recorded bag, so
the live and the offline views are identical. It shows one run (storage/runs.py):
``run_id``, or the run of the first message it gets; another run's messages are counted and
not shown (logged at exit). The recording is saved to
``output`` (.rrd) and/or sent to a spawned viewer or served over gRPC; SIGINT/SIGTERM flush it
and write the .rrd footer.
"""

from __future__ import annotations

import os
import struct
import sys
from typing import Any

from maisac_ros.config import load_config
from maisac_ros.graph.description import known_topics
from maisac_ros.graph.params import Param
from maisac_ros.graph.topics import VIZ_PREFIX
from maisac_ros.ros.convert import msg_class
from maisac_ros.ros.node import ParamNode, run_node
from maisac_ros.ros.qos import profile, subscription_qos
from maisac_ros.storage.runs import RunGate, message_run_id
from maisac_ros.viz.rerun import RerunLogger, default_blueprint, make_recording, rerun_cli_environment
from maisac_ros.wire.dynamic import installed_types

__all__ = ['RerunVizNode', 'main']


PARAMS = (
    Param('output_file', '', ".rrd file to save ('' = none)", path='out'),
    Param('spawn', False, 'spawn a rerun viewer'),
    Param('serve', False, 'serve the recording over gRPC'),
    Param('config_file', '', "scenario YAML; '' = config/paper.yaml"),
    Param('prefix', '/maisac', 'namespace to show'),
    Param('discovery_period_s', 0.5, 'graph polling period [s]', lo=0.01, hi=3600.0),
    Param('run_id', '', "show only this run's messages; '' = the run of the first message"),
)


class RerunVizNode(ParamNode):
    """Every maisac message -> RerunLogger.log_message; `shutdown` flushes the recording."""

    def __init__(self, **kwargs: Any):
        super().__init__('rerun_viz', PARAMS, **kwargs)
        params = self.params
        self.config = load_config(params.config_file or None)
        self.prefix = params.prefix.rstrip('/') or '/'
        self.rec = make_recording()
        blueprint = default_blueprint()
        if params.output_file:
            self.rec.save(params.output_file, default_blueprint=blueprint)
        if params.spawn:
            os.environ.update(rerun_cli_environment())  # the spawned viewer inherits it
            self.rec.spawn(default_blueprint=blueprint)
        if params.serve:
            url = self.rec.serve_grpc(default_blueprint=blueprint)
            self.get_logger().info(f'serving the recording at {url}')
        self.viz = RerunLogger(self.config, self.rec)
        self.run_gate = RunGate(params.run_id)
        self._subs: dict[str, Any] = {}
        for topic, spec in known_topics().items():
            # the viz node's standard topics show what this view shows already, from the same inputs
            if self._under_prefix(topic) and not topic.startswith(VIZ_PREFIX + '/'):
                self._subscribe(topic, spec.msg_type, subscription_qos(None, profile(spec.qos('writer'))))
        self.create_timer(params.discovery_period_s, self._discover)
        self.get_logger().info(
            f'showing {len(self._subs)} topics' + (f', saving {params.output_file}' if params.output_file else '')
        )

    def _under_prefix(self, topic: str) -> bool:
        return self.prefix == '/' or topic.startswith(self.prefix + '/')

    def _subscribe(self, topic: str, msg_type: str, qos) -> None:
        def on_message(data: bytes, msg_type: str = msg_type) -> None:
            try:  # decoded as `maisac view` decodes a bag's messages: one shape for the logger
                msg = installed_types.decode(data, msg_type)
            except (ValueError, IndexError, struct.error) as err:
                self.get_logger().warning(f'{topic}: not shown (undecodable: {err})')
                return
            run_id = message_run_id(topic, msg)
            if run_id is not None and not self.run_gate.admit(run_id, topic):
                return  # another run's: counted
            try:
                self.viz.log_message(msg_type, msg, topic)
            except (ValueError, TypeError) as err:  # malformed message: count and go on
                self.get_logger().warning(f'{topic}: not shown ({err})')

        self._subs[topic] = self.create_subscription(msg_class(msg_type), topic, on_message, qos, raw=True)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not types or not self._under_prefix(topic):
                continue
            if not types[0].startswith('maisac_msgs/'):
                continue
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
            if offered:
                self._subscribe(topic, types[0], subscription_qos(offered, None))

    def shutdown(self) -> None:
        self.close()

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
        text = self.run_gate.describe_foreign()
        if text:
            print(f'rerun_viz: run {self.run_gate.run_id!r} shown; not shown: {text}', file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    return run_node(RerunVizNode, argv, 'rerun_viz')


if __name__ == '__main__':
    sys.exit(main())

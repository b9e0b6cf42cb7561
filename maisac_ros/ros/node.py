"""The base nodes and their entry point.

* `ParamNode`: declared, validated parameters (`maisac_ros.graph.params.Param`), a one-line error
  for a bad one, ``exit_code`` to leave the spin loop and a ``shutdown`` hook; its publishers and
  subscriptions of the graph's topics (`publisher`, `subscription`) get their message type and
  QoS from the graph's table (`maisac_ros.graph.description.TOPICS`) and, with
  ``MAISAC_MESSAGE_COUNTS=1``, count their messages (`maisac_ros.ros.message_counts`, logged at
  exit). The tool nodes (recorder,
  player, rerun view) are ParamNodes.
* `EmulatorNode`: a ParamNode of the graph: the shared parameters (`COMMON_PARAMS`), the
  validated scenario, the ready handshake and the per-CPI status.
* `run_node`: the ``main`` of every node: ROS environment, init, build, spin, clean exit.

No physics here: nodes call the core (`maisac_ros.simulation.cpi`, `model.ddmap`, `detectors`)
on arrays assembled by `maisac_ros.graph.cpi_assembly.CpiAssembler`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from types import SimpleNamespace
from typing import Any

import yaml
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from std_msgs.msg import String

from maisac_ros.config import Config, load_config
from maisac_ros.errors import MaisacInputError, ParameterError
from maisac_ros.graph import topics
from maisac_ros.graph.cpi_assembly import ClosedCpi
from maisac_ros.graph.description import topic_spec
from maisac_ros.graph.endpoints import parse_endpoints
from maisac_ros.graph.environment import check_domain_id, prepare_node_process
from maisac_ros.graph.params import COMMON_PARAMS, EMULATOR_PARAMS, Param
from maisac_ros.ros.activity import ActivityBeat
from maisac_ros.ros.convert import msg_class
from maisac_ros.ros.matching import unmatched_subscribers
from maisac_ros.ros.message_counts import MessageCounts, counting_enabled, counting_publisher_class
from maisac_ros.ros.params import descriptor
from maisac_ros.ros.qos import profile
from maisac_ros.storage.runs import RunGate, parse_ready, ready_text
from maisac_ros.wire.messages import FRAME_ID, cpi_end_stamp, encode_cpi_status, run_id_reader, sim_stamp
from maisac_ros.yamlio import load_yaml

#: Overrides a node may get without declaring them: rclpy's own, and the graph's shared ``/**``
#: block (`COMMON_PARAMS`), which a params file hands to every node, tool nodes included.
IGNORED_OVERRIDES = ('use_sim_time', 'start_type_description_service', *(p.name for p in COMMON_PARAMS))
#: At exit, an emulator node waits at most this long for its readers' acknowledgements
#: (`EmulatorNode.wait_for_acks`): within the launcher's SIGINT grace (3 s, graph.supervisor).
EXIT_ACK_TIMEOUT_S = 1.5
#: The same wait when the node stops on a signal: the launcher signals every process of the run at
#: once, so its readers are exiting too and most acknowledgements never come; waiting the full 1.5 s
#: then (seen beside two busy loops) pushed a node past the SIGINT grace and the launcher escalated.
#: A reader on this host acknowledges at once (shared memory), so a short wait still delivers to one.
SIGNAL_ACK_TIMEOUT_S = 0.3


# ---------------------------------------------------------------------------------------- node
class ParamNode(Node):
    """A node with declared, validated parameters.

    Subclasses call ``super().__init__(name, params)``; ``self.params`` holds the values (an invalid
    or unknown parameter raises `ParameterError`: `run_node` prints it on one line, exit 2).
    Set ``self.exit_code`` to leave the spin loop; ``running`` is false once it is set or the
    context is shut down (for nodes that loop themselves, as the player does).
    """

    #: `run_node`'s executor: 'events' (rclpy's EventsExecutor) or 'single'
    executor_kind = 'events'

    def __init__(self, name: str, params: Sequence[Param] = (), **node_kwargs: Any) -> None:
        super().__init__(name, **node_kwargs)
        self.exit_code: int | None = None
        # MAISAC_MESSAGE_COUNTS=1: the graph topics' messages counted, logged at exit (run_node)
        self.message_counts = MessageCounts() if counting_enabled() else None
        counts = self.message_counts
        self._publisher_class = Publisher if counts is None else counting_publisher_class(counts)
        self._specs = {p.name: p for p in params}
        values = {}
        for spec in self._specs.values():
            values[spec.name] = self._declare(spec)
        self._extra = self.declare_extra(SimpleNamespace(**values))  # parameters known only now
        values.update(self._extra)
        self._check_unknown_overrides()
        self.params = SimpleNamespace(**values)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._warned_at: dict[str, float] = {}

    @property
    def running(self) -> bool:
        return self.exit_code is None and self.context.ok()

    def spin_once(self, timeout_sec: float) -> None:
        """One turn of the executor `run_node` added this node to (for nodes that loop in `run`)."""
        if self.executor is None:
            raise RuntimeError(f'{self.get_name()}: not added to an executor (start it with run_node)')
        self.executor.spin_once(timeout_sec=timeout_sec)

    # --- the graph's topics -------------------------------------------------------
    def publisher(self, topic: str) -> Publisher:
        """A publisher of the graph's ``topic``: its type and writer QoS from the graph's table
        (`maisac_ros.graph.description.topic_spec`). It publishes typed messages or their CDR bytes."""
        spec = topic_spec(topic)
        return self.create_publisher(
            msg_class(spec.msg_type), topic, profile(spec.qos('writer')), publisher_class=self._publisher_class
        )

    def subscription(
        self,
        topic: str,
        callback: Callable[[Any], None],
        *,
        side: str = 'reader',
        raw: bool = False,
        name: str | None = None,
    ) -> Subscription:
        """A subscription to the graph's ``topic``: its type and the QoS of ``side`` from the graph's
        table (``reader``, or ``collector``: a deep queue for a burst of reports); ``raw``: the
        callback gets the CDR bytes (the fast path, `maisac_ros.wire.messages`); ``name``: subscribe
        under another name (a remapped topic of the same kind)."""
        spec = topic_spec(topic)
        if self.message_counts is not None:
            callback = self.message_counts.counting(name or topic, callback, raw)
        return self.create_subscription(
            msg_class(spec.msg_type), name or topic, callback, profile(spec.qos(side)), raw=raw
        )

    def invalid(self, param: str, allowed: str, got: Any) -> ParameterError:
        """The one-line error of a parameter whose value fails a check beyond its `Param` range."""
        return ParameterError(f'{self.get_name()}.{param}', allowed, got)

    def warn_throttled(self, key: str, text: str, period_s: float = 1.0) -> None:
        """A warning at most once per ``period_s`` per key. (rclpy's own throttling still inspects
        the caller's frame - ~0.5 ms a call - so hot paths check the time first.)"""
        now = time.monotonic()
        if now - self._warned_at.get(key, -math.inf) >= period_s:
            self._warned_at[key] = now
            self.get_logger().warning(text)

    # --- parameters --------------------------------------------------------------
    def _declare(self, spec: Param) -> Any:
        try:
            value = self.declare_parameter(spec.name, spec.default, descriptor(spec)).value
        except ParameterException as exc:
            override = (getattr(self, '_parameter_overrides', {}) or {}).get(spec.name)
            got = override.value if override is not None else _first_line(exc)
            raise ParameterError(f'{self.get_name()}.{spec.name}', spec.allowed(), got) from None
        except (TypeError, ValueError) as exc:
            raise ParameterError(f'{self.get_name()}.{spec.name}', spec.allowed(), _first_line(exc)) from None
        value = self.coerce(spec, value)
        problem = spec.check(value)
        if problem:
            raise ParameterError(f'{self.get_name()}.{spec.name}', spec.allowed(), value)
        return value

    def declare_extra(self, values: SimpleNamespace) -> dict[str, Any]:
        """Hook: declare parameters that depend on the declared ones' values (an Eve node: its
        detector's), read-only; returns {name: value} (they join ``self.params``)."""
        return {}

    def coerce(self, spec: Param, value: Any) -> Any:
        """rclpy value -> the spec's Python type (`Param.coerce`)."""
        return spec.coerce(value, f'{self.get_name()}.{spec.name}')

    def _check_unknown_overrides(self) -> None:
        overrides = getattr(self, '_parameter_overrides', {}) or {}
        unknown = sorted(
            k
            for k in overrides
            if k not in self._specs
            and k not in self._extra
            and k not in IGNORED_OVERRIDES
            and not k.startswith('qos_overrides.')
        )
        if unknown:
            raise ParameterError(
                f'{self.get_name()}: unknown parameter {", ".join(unknown)}',
                'one of: ' + ', '.join([*self._specs, *self._extra]),
            )

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for prm in params:
            spec = self._specs.get(prm.name)
            if spec is None:
                continue
            if not spec.dynamic:
                return SetParametersResult(successful=False, reason=f'{prm.name} is read-only')
            try:
                value = self.coerce(spec, prm.value)
            except ParameterError as err:
                return SetParametersResult(successful=False, reason=str(err))
            problem = spec.check(value)
            if problem:
                self.get_logger().warning(f'refused {prm.name}={prm.value!r}: {problem}')
                return SetParametersResult(successful=False, reason=f'{prm.name} {problem}')
        for prm in params:
            if prm.name in self._specs:
                value = self.coerce(self._specs[prm.name], prm.value)
                setattr(self.params, prm.name, value)
                self.on_parameter_changed(prm.name, value)
        return SetParametersResult(successful=True)

    def on_parameter_changed(self, name: str, value: Any) -> None:
        """Hook for dynamic parameters (already validated)."""

    def shutdown(self) -> None:
        """Called once the spin loop has ended, before the node is destroyed (hook)."""


class EmulatorNode(ParamNode):
    """A node of the emulator graph: `ParamNode` with `EMULATOR_PARAMS`, the validated scenario
    (``self.config``), the /maisac/ready handshake, the per-CPI CpiStatus and the run it belongs
    to (``self.run_gate``, a `RunGate`: every input callback calls `admit` before using a message;
    every message it publishes carries ``self.run_gate.run_id``)."""

    def __init__(self, name: str, params: Sequence[Param] = (), **node_kwargs: Any) -> None:
        super().__init__(name, (*EMULATOR_PARAMS, *params), **node_kwargs)
        self.run_gate = RunGate(self.params.run_id)
        self.ready_subscribers = parse_endpoints(self.params.ready_subscribers, f'{name}.ready_subscribers')
        self.config = self._load_config()
        self._ready_pub = self.publisher(topics.READY)
        self._status_pub = self.publisher(topics.CPI_STATUS)
        self._ready_timer: Timer | None = None
        self._ready_sent = False
        #: heartbeats of long work (`maisac_ros.ros.activity`): ``with self.activity.busy(what): ...``
        self.activity = ActivityBeat(self, lambda: self.run_gate.run_id)

    def _load_config(self) -> Config:
        overrides = {}
        if self.params.config_overrides.strip():
            try:
                overrides = load_yaml(self.params.config_overrides)
            except yaml.YAMLError as exc:
                raise ParameterError(
                    f'{self.get_name()}.config_overrides', 'a YAML mapping', str(exc).splitlines()[0]
                ) from None
            if not isinstance(overrides, dict):
                raise ParameterError(
                    f'{self.get_name()}.config_overrides', 'a YAML mapping', self.params.config_overrides
                )
        return load_config(self.params.config_file or None, overrides)

    # --- ready handshake and status ----------------------------------------------
    def unmatched_readers(self) -> list[str]:
        """What keeps this node's writers from reaching the subscribers it expects
        (``ready_subscribers``, `ros.matching.unmatched_subscribers`); [] once they all do."""
        if not self.ready_subscribers:
            return []
        return unmatched_subscribers(self, {p.topic_name: p for p in self.publishers}, self.ready_subscribers)

    def announce_ready_when(self, inputs: Iterable[Any], also: Callable[[], bool] | None = None) -> None:
        """Publish this node's name on /maisac/ready once every input subscription has a publisher
        and every writer has matched the subscribers it expects (`unmatched_readers`); until
        then say every 5 s what it waits for."""
        inputs = list(inputs)
        since = time.monotonic()
        logged = [since]

        def check() -> None:
            if self._ready_sent:
                return
            waiting = [f'{s.topic_name}: no matched publisher' for s in inputs if s.get_publisher_count() == 0]
            waiting += self.unmatched_readers()
            if not waiting and (also is None or also()):
                self._ready_pub.publish(String(data=ready_text(self.get_fully_qualified_name(), self.run_gate.run_id)))
                self._ready_sent = True
                if self._ready_timer is not None:
                    self._ready_timer.cancel()
                self.get_logger().info(
                    f'ready (inputs and outputs matched) after {time.monotonic() - since:.2f} s; '
                    f'CPU time {time.process_time():.2f} s'
                )
            elif waiting and time.monotonic() - logged[0] >= 5.0:
                logged[0] = time.monotonic()
                self.get_logger().info(f'not ready after {logged[0] - since:.0f} s: ' + '; '.join(waiting))

        self._ready_timer = self.create_timer(0.05, check)

    def publish_status(self, closed: ClosedCpi) -> None:
        self._status_pub.publish(
            encode_cpi_status(
                stamp=sim_stamp(cpi_end_stamp(self.config, closed.cpi)),
                frame_id=FRAME_ID,
                cpi=closed.cpi,
                node=self.get_fully_qualified_name(),
                pulses_expected=closed.expected,
                pulses_received=closed.received,
                pulses_dropped_malformed=closed.malformed,
                pulses_out_of_order=closed.out_of_order,
                complete=closed.complete,
                run_id=self.run_gate.run_id,
                foreign_messages=self.run_gate.foreign,
                design_held=closed.design_held,
            )
        )
        if not closed.complete:
            self.warn_throttled(
                'incomplete',
                f'CPI {closed.cpi} incomplete: {closed.received}/{closed.expected} '
                f'pulses ({closed.malformed} malformed, {closed.out_of_order} out of order; missing per part '
                f'{closed.missing()})',
            )

    def dropped(self, what: str, err: Exception) -> None:
        self.warn_throttled('malformed ' + what, f'dropped malformed {what}: {err}')

    # --- runs ----------------------------------------------------------------------
    def admit(self, run_id: str, topic: str) -> bool:
        """True if a message of run ``run_id`` (received on ``topic``) belongs to this node's run;
        else it is counted (`RunGate`, reported in every CpiStatus) and a throttled warning says so.
        An unbound node joins the run of its first message."""
        gate = self.run_gate
        if gate.bound and run_id == gate.run_id:
            return True
        if gate.admit(run_id, topic):
            self.get_logger().info(f'joined run {run_id!r} (its first message, on {topic})')
            return True
        self.warn_throttled(
            'foreign',
            f'dropped a message of run {run_id!r} on {topic} (this node is in run {gate.run_id!r}; another run '
            f'shares the ROS domain); {gate.foreign} so far',
            period_s=5.0,
        )
        return False

    def admit_bytes(self, buf: bytes, msg_type: str, topic: str) -> bool:
        """`admit` for a message that failed to decode: False (and counted as foreign) if its run id
        is readable and another run's; True otherwise (then it is this run's malformed message)."""
        read = run_id_reader(msg_type)
        found = None if read is None else read(buf)
        return found is None or self.admit(found.decode('utf-8', errors='replace'), topic)

    def admit_ready(self, text: str) -> str | None:
        """The node name of a /maisac/ready announcement of this run (or of an unbound node), else
        None (another run's: counted as foreign)."""
        node, run_id = parse_ready(text)
        if self.run_gate.admits_ready(run_id):
            return node
        self.admit(run_id, topics.READY)
        return None

    def report_foreign(self) -> None:
        """Log what this node dropped of other runs (at exit)."""
        text = self.run_gate.describe_foreign()
        if text:
            log = self.get_logger() if self.context.ok() else _plain_logger(self.get_name())
            log.warning(f'run {self.run_gate.run_id!r}: dropped {text}')

    def shutdown(self) -> None:
        self.activity.close()
        self.report_foreign()

    def wait_for_acks(self, timeout_s: float) -> bool:
        """Wait until every reader of every publisher of this node has acknowledged every sample,
        at most ``timeout_s`` in all; warn naming the topics that were not; True if all were.

        A writer that exits takes its unacknowledged samples with it: a reader on another host
        that lost a datagram (its socket buffer full) gets the repair only from a live writer
        (seen in tests/ros/test_multihost.py: a recorder short of the last CPIs' reports). On one
        host (shared memory) the acknowledgements are in at once.
        """
        deadline = time.monotonic() + timeout_s
        late = []
        for pub in self.publishers:
            left = max(0.0, deadline - time.monotonic())
            if pub.get_subscription_count() and not pub.wait_for_all_acked(Duration(seconds=left)):
                late.append(pub.topic_name)
        if late:
            self.get_logger().warning(
                f'not every reader acknowledged the last samples of {", ".join(late)} within {timeout_s:g} s'
            )
        return not late


def _plain_logger(name: str):
    """A logger that works once the context is shut down (after SIGINT/SIGTERM: no /rosout)."""
    import rclpy.logging

    return rclpy.logging.get_logger(name + '.report')


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


# ---------------------------------------------------------------------------------------- main
def _profiler(name: str) -> Callable[[], None] | None:
    """With MAISAC_NODE_PROFILE=<dir>: profile the spin loop, dump <dir>/<name>-<pid>.prof at exit.

    The clock is the spin thread's CPU time, not wall time: on a busy machine the other nodes'
    preemption would otherwise swamp the figures (and DDS's own threads are not counted).
    """
    import os

    out = os.environ.get('MAISAC_NODE_PROFILE')
    if not out:
        return None
    import cProfile

    prof = cProfile.Profile(time.thread_time)
    prof.enable()

    def stop() -> None:
        prof.disable()
        os.makedirs(out, exist_ok=True)
        prof.dump_stats(os.path.join(out, f'{name}-{os.getpid()}.prof'))

    return stop


def run_node(factory: Callable[[], ParamNode], argv: Sequence[str] | None = None, name: str = 'node') -> int:
    """Entry point body of every node: ROS env, init, build, spin, clean exit.

    The node is spun by its ``executor_kind`` until its ``exit_code`` is set, or, if it has a
    ``run()`` method (the player), that is called instead and returns the exit code. Then its
    ``shutdown()`` hook runs (the recorder finalises its bag there).
    SIGINT/SIGTERM ask the spin loop to stop (the node's ``exit_code`` becomes 0) and the node
    and context are shut down in order — no traceback, no log to a dead context; a second signal
    interrupts whatever runs. Returns 0 normally and on Ctrl-C/SIGTERM, 2 for invalid parameters
    or input (one line on stderr), or the node's own ``exit_code``.
    """
    prepare_node_process()  # LOCALHOST discovery, log dir, SCHED_BATCH: before rclpy
    try:
        check_domain_id()  # one line, not Fast DDS's port errors
    except MaisacInputError as err:
        print(f'{name}: error: {err}', file=sys.stderr)
        return 2
    import signal

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation as _impl
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    args = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(prog=name, description=f'maisac_ros node {name} (configure with --ros-args)')
    try:
        parser.parse_args(remove_ros_args(args=args)[1:])
    except _impl.RCLInvalidROSArgsError as err:  # e.g. -p x:=[1, true]: rcl cannot parse it
        print(f'{name}: error: invalid --ros-args: {_first_line(err)}', file=sys.stderr)
        return 2
    holder: dict[str, Any] = {'node': None, 'signals': 0}

    def on_signal(signum, frame) -> None:
        holder['signals'] += 1
        node = holder['node']
        if holder['signals'] > 1 or node is None:
            raise KeyboardInterrupt
        if node.exit_code is None:
            node.exit_code = 0

    saved = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO):
            try:
                node = factory()
            except MaisacInputError as err:
                print(f'{name}: error: {err}', file=sys.stderr)
                return 2
            holder['node'] = node
            executor = make_executor(node.executor_kind)
            executor.add_node(node)
            shut_down: list[bool] = []  # rclpy.ok() as a flag: it takes a lock, per message
            node.context.on_shutdown(lambda: shut_down.append(True))
            profile = _profiler(name)
            try:
                run = getattr(node, 'run', None)
                if run is not None:
                    try:
                        code = run()
                    except MaisacInputError as err:
                        print(f'{name}: error: {err}', file=sys.stderr)
                        node.exit_code = 2
                    else:
                        node.exit_code = node.exit_code if node.exit_code is not None else int(code or 0)
                # spin_once loop, not spin(): EventsExecutor.spin() can ignore SIGINT/SIGTERM (RECIPES).
                while not shut_down and node.exit_code is None:
                    executor.spin_once(timeout_sec=0.1)
            finally:
                if profile is not None:
                    profile()
            if isinstance(node, EmulatorNode):
                node.wait_for_acks(SIGNAL_ACK_TIMEOUT_S if holder['signals'] else EXIT_ACK_TIMEOUT_S)
            if node.message_counts is not None:
                node.get_logger().info(node.message_counts.log_line())
            node.get_logger().info(
                f'exiting ({"signal" if holder["signals"] else "done"}); CPU time {time.process_time():.2f} s'
            )
            node.shutdown()  # may still fail (the recorder's last chunk on a full disk: exit_code 1)
            code = int(node.exit_code or 0)
            executor.remove_node(node)
            node.destroy_node()
            return code
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


def make_executor(kind: str, context=None):
    """``'events'`` (rclpy's EventsExecutor, ~5x faster) or ``'single'`` (SingleThreadedExecutor)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)

"""What every emulator node shares: declared parameters, the ready handshake, per-CPI assembly
with loss accounting, the message forms of designs and detections, and ``run_node``.

No physics here: nodes call the core (`maisac_ros.emulation`, `ddmap`, `detectors`) on arrays
assembled by :class:`CpiAssembler`.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
import yaml
from maisac_msgs.msg import CpiStatus
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from ..config import Config, load_config
from ..errors import MaisacInputError
from ..ros import topics
from ..ros.convert import FRAME_ID, cpi_end_stamp
from ..ros.qos import READY_QOS, REPORT_WRITER_QOS
from ..rosenv import prepare_node_process
from .wire import encode_cpi_status, sim_stamp

__all__ = ['Param', 'ParameterError', 'EmulatorNode', 'CpiAssembler', 'ClosedCpi', 'run_node',
           'cpi_assembly_params', 'COMMON_PARAMS', 'TIMING_MODES']

TIMING_MODES = ('lockstep', 'free')

#: Parameters every emulator node declares (so one ``/**`` block of a params file fits all).
#: ``seed`` drives the per-CPI streams of bs_tx (DL symbols) and channel (UL symbols, noise).
class ParameterError(MaisacInputError):
    """An invalid node parameter (wrong type, out of range, unknown name)."""


@dataclass(frozen=True)
class Param:
    """A node parameter: default, description, optional range/choices; read-only unless dynamic."""
    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    dynamic: bool = False

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(description=self.description, read_only=not self.dynamic)
        if isinstance(self.default, float) or self._float_list:
            d.dynamic_typing = True           # accept `-p x:=1` / `[0, 1, 0]` (integers) for floats; coerced
        if self.choices:
            d.additional_constraints = 'one of: ' + ', '.join(self.choices)
        if self.lo is not None or self.hi is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.lo if self.lo is not None else -2**63),
                                                to_value=int(self.hi if self.hi is not None else 2**63 - 1), step=0)]
            else:
                d.floating_point_range = [FloatingPointRange(
                    from_value=float(self.lo if self.lo is not None else -math.inf),
                    to_value=float(self.hi if self.hi is not None else math.inf), step=0.0)]
        return d

    @property
    def _float_list(self) -> bool:
        return isinstance(self.default, list) and bool(self.default) and isinstance(self.default[0], float)

    def allowed(self) -> str:
        if self.choices:
            return 'one of ' + '|'.join(self.choices)
        kind = {bool: 'a bool', int: 'an integer', float: 'a number', str: 'a string'}.get(
            type(self.default), f'a {type(self.default).__name__}')
        if isinstance(self.default, list):
            kind = 'a list of ' + ('strings' if self.default and isinstance(self.default[0], str) else 'numbers')
        def num(v: float) -> str:
            return str(int(v)) if isinstance(self.default, int) else f'{v:g}'
        if self.lo is not None and self.hi is not None:
            return f'{kind} in [{num(self.lo)}, {num(self.hi)}]'
        if self.lo is not None:
            return f'{kind} >= {num(self.lo)}'
        if self.hi is not None:
            return f'{kind} <= {num(self.hi)}'
        return kind

    def check(self, value: Any) -> str | None:
        """None if ``value`` is allowed, else the reason (rclpy checks types and ranges too)."""
        if self.choices and value not in self.choices:
            return f'must be {self.allowed()} (got {value!r})'
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                return f'must be finite (got {value!r})'
            if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
                return f'must be {self.allowed()} (got {value!r})'
        if isinstance(value, (list, tuple)) and any(isinstance(v, float) and not math.isfinite(v) for v in value):
            return f'must hold finite values (got {list(value)!r})'
        return None


#: Parameters every emulator node declares (so one ``/**`` block of a params file fits all).
COMMON_PARAMS = (
    Param('config_file', '', "scenario YAML; '' = config/paper.yaml"),
    Param('config_overrides', '', "YAML mapping of dotted config keys, e.g. '{scenario.p_sen: 0.3}'; '' = none"),
    Param('timing', 'lockstep', 'lockstep: CPI k starts after every consumer finished CPI k-1 and design k '
          'exists (deterministic); free: as fast as possible / at rate_factor, latest design', choices=TIMING_MODES),
    Param('seed', 2026, 'run seed of the per-CPI DL/UL symbol and noise streams (bs_tx, channel)', lo=0, hi=2**63 - 1),
)

_IGNORED_OVERRIDES = ('use_sim_time', 'start_type_description_service')


def cpi_assembly_params(what: str) -> tuple[Param, Param]:
    """The two parameters of every node that assembles CPIs from per-pulse `what` messages."""
    return (Param('cpi_timeout_s', 2.0, f'close a CPI as incomplete after this long without {what} for it [s]',
                  lo=0.01, hi=3600.0),
            Param('max_open_cpis', 3, f'close CPI k as incomplete once {what}s of CPI k + this arrive',
                  lo=1, hi=1000))


# ---------------------------------------------------------------------------------------- node
class EmulatorNode(Node):
    """A node of the emulator: declared parameters, config, status publisher, ready handshake.

    Subclasses call ``super().__init__(name, params)``; ``self.p`` holds the values,
    ``self.config`` the validated scenario. Set ``self.exit_code`` to leave the spin loop.
    """

    def __init__(self, name: str, params: Sequence[Param] = (), **node_kwargs: Any) -> None:
        super().__init__(name, **node_kwargs)
        self.exit_code: int | None = None
        self._specs = {p.name: p for p in (*COMMON_PARAMS, *params)}
        values = {}
        for spec in self._specs.values():
            values[spec.name] = self._declare(spec)
        self._check_unknown_overrides()
        self.p = SimpleNamespace(**values)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.config = self._load_config()
        self._ready_pub = self.create_publisher(String, topics.READY, READY_QOS)
        self._status_pub = self.create_publisher(CpiStatus, topics.CPI_STATUS, REPORT_WRITER_QOS)
        self._ready_timer = None
        self._ready_sent = False
        self._warned_at: dict[str, float] = {}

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
            value = self.declare_parameter(spec.name, spec.default, spec.descriptor()).value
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

    def coerce(self, spec: Param, value: Any) -> Any:
        """rclpy value -> the spec's Python type (int -> float for float params; arrays -> lists)."""
        if isinstance(spec.default, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f'{self.get_name()}.{spec.name}', spec.allowed(), value)
            return float(value)
        if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
            value = list(value)
        if spec._float_list:
            if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                                  for v in value):
                raise ParameterError(f'{self.get_name()}.{spec.name}', spec.allowed(), value)
            value = [float(v) for v in value]
        return value

    def _check_unknown_overrides(self) -> None:
        overrides = getattr(self, '_parameter_overrides', {}) or {}
        unknown = sorted(k for k in overrides if k not in self._specs and k not in _IGNORED_OVERRIDES
                         and not k.startswith('qos_overrides.'))
        if unknown:
            raise ParameterError(f'{self.get_name()}: unknown parameter {", ".join(unknown)}',
                                 'one of: ' + ', '.join(self._specs))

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
                setattr(self.p, prm.name, value)
                self.on_parameter_changed(prm.name, value)
        return SetParametersResult(successful=True)

    def on_parameter_changed(self, name: str, value: Any) -> None:
        """Hook for dynamic parameters (already validated)."""

    def _load_config(self) -> Config:
        overrides = {}
        if self.p.config_overrides.strip():
            try:
                overrides = yaml.safe_load(self.p.config_overrides)
            except yaml.YAMLError as exc:
                raise ParameterError(f'{self.get_name()}.config_overrides', 'a YAML mapping',
                                     str(exc).splitlines()[0]) from None
            if not isinstance(overrides, dict):
                raise ParameterError(f'{self.get_name()}.config_overrides', 'a YAML mapping',
                                     self.p.config_overrides)
        return load_config(self.p.config_file or None, overrides)

    # --- ready handshake and status ----------------------------------------------
    def announce_ready_when(self, inputs: Iterable[Any], also: Callable[[], bool] | None = None) -> None:
        """Publish this node's name on /maisac/ready once every input subscription has a publisher."""
        inputs = list(inputs)

        def check() -> None:
            if self._ready_sent:
                return
            if all(s.get_publisher_count() > 0 for s in inputs) and (also is None or also()):
                self._ready_pub.publish(String(data=self.get_fully_qualified_name()))
                self._ready_sent = True
                self._ready_timer.cancel()
                self.get_logger().info(f'ready (inputs matched); CPU time {time.process_time():.2f} s')

        self._ready_timer = self.create_timer(0.05, check)

    def publish_status(self, closed: 'ClosedCpi') -> None:
        self._status_pub.publish(encode_cpi_status(
            stamp=sim_stamp(cpi_end_stamp(self.config, closed.cpi)), frame_id=FRAME_ID, cpi=closed.cpi,
            node=self.get_fully_qualified_name(), pulses_expected=closed.expected,
            pulses_received=closed.received, pulses_dropped_malformed=closed.malformed,
            pulses_out_of_order=closed.out_of_order, complete=closed.complete))
        if not closed.complete:
            self.warn_throttled('incomplete', f'CPI {closed.cpi} incomplete: {closed.received}/{closed.expected} '
                                f'pulses ({closed.malformed} malformed, {closed.out_of_order} out of order; missing per part '
                                f'{closed.missing()})')

    def shutdown(self) -> None:
        """Called once the spin loop has ended, before the node is destroyed (hook)."""

    def dropped(self, what: str, err: Exception) -> None:
        self.warn_throttled('malformed ' + what, f'dropped malformed {what}: {err}')


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


# ---------------------------------------------------------------------------------------- CPIs
@dataclass
class _OpenCpi:
    cpi: int
    parts: dict[str, list]                  # part -> L slots (None = missing)
    filled: int = 0                         # slots not None, over every part
    malformed: int = 0
    out_of_order: int = 0
    last_index: dict[str, int] = field(default_factory=dict)
    touched: float = field(default_factory=time.monotonic)


@dataclass(frozen=True)
class ClosedCpi:
    """A CPI handed to the node: per part, the L slots (None where the message never came)."""
    cpi: int
    parts: dict[str, list]
    expected: int
    received: int              # pulses with every part present
    malformed: int
    out_of_order: int

    @property
    def complete(self) -> bool:
        return self.received == self.expected

    def missing(self) -> dict[str, int]:
        """Per part, how many of the L pulses never came (parts with none missing left out)."""
        gaps = {p: sum(v is None for v in slots) for p, slots in self.parts.items()}
        return {p: n for p, n in gaps.items() if n}

    def present(self) -> np.ndarray:
        """(L,) bool: pulses with every part."""
        slots = list(self.parts.values())
        return np.array([all(s[i] is not None for s in slots) for i in range(self.expected)], bool)


class CpiAssembler:
    """Collects per-pulse messages (one or more parts per pulse) into CPIs and accounts for losses.

    * A CPI closes as soon as every part of every pulse is in (the normal, lockstep case).
    * It closes incomplete once every part's stream has moved ``max_open`` CPIs past it (each
      stream is in order: reliable DDS keeps one writer's order), or when nothing arrived for
      it for ``timeout_s``, or when more than ``max_held`` CPIs are open.
    * CPIs skipped entirely (no message at all, but a later one came, or ``started`` announced
      them) are reported as closed with 0 pulses.
    * A message for a closed CPI, or a duplicate, counts as out of order; malformed messages are
      counted against their CPI when it can be read (else the next CPI to close).
    """

    def __init__(self, n_pulses: int, parts: Sequence[str], max_open: int = 3, timeout_s: float = 2.0,
                 max_held: int = 1024):
        self.n_pulses = int(n_pulses)
        self.part_names = tuple(parts)
        self.n_slots = self.n_pulses * len(self.part_names)
        self.max_open = int(max_open)
        self.timeout_s = float(timeout_s)
        self.max_held = int(max_held)
        self.open: dict[int, _OpenCpi] = {}
        self.next_new = 0                   # every CPI below this was opened (or skipped) already
        self.highest = {p: -1 for p in self.part_names}
        self.closed: set[int] = set()
        self._pending_malformed = 0
        self._pending_late = 0

    def _new(self, cpi: int) -> _OpenCpi:
        return _OpenCpi(cpi, {p: [None] * self.n_pulses for p in self.part_names})

    def _close(self, oc: _OpenCpi) -> ClosedCpi:
        del self.open[oc.cpi]
        self.closed.add(oc.cpi)
        if len(self.closed) > 4096:
            self.closed = {c for c in self.closed if c > oc.cpi - 1024}
        slots = list(oc.parts.values())
        received = sum(1 for i in range(self.n_pulses) if all(s[i] is not None for s in slots))
        malformed, late = oc.malformed + self._pending_malformed, oc.out_of_order + self._pending_late
        self._pending_malformed = self._pending_late = 0
        return ClosedCpi(oc.cpi, oc.parts, self.n_pulses, received, malformed, late)

    def _open_through(self, cpi: int) -> _OpenCpi | None:
        if cpi in self.closed or (cpi < self.next_new and cpi not in self.open):
            return None
        while self.next_new <= cpi:
            self.open[self.next_new] = self._new(self.next_new)
            self.next_new += 1
        return self.open.get(cpi)

    def _moved_on(self, out: list[ClosedCpi]) -> None:
        horizon = min(self.highest.values()) - self.max_open
        for k in sorted(self.open):
            if k <= horizon or len(self.open) > self.max_held:
                out.append(self._close(self.open[k]))
            else:
                break

    def add(self, cpi: int, pulse: int, part: str, value: Any) -> list[ClosedCpi]:
        """Store one message; returns the CPIs this closed (usually none, or the completed one)."""
        out: list[ClosedCpi] = []
        n_open = len(self.open)
        oc = self._open_through(cpi)
        # CPIs close for falling behind only when a stream moved on or a CPI was opened
        moved = len(self.open) > n_open
        if cpi > self.highest[part]:
            self.highest[part] = cpi
            moved = True
        if oc is None:
            self._pending_late += 1
            if moved:
                self._moved_on(out)
            return out
        slots = oc.parts[part]
        if slots[pulse] is not None:
            oc.out_of_order += 1              # duplicate
        else:
            if pulse < oc.last_index.get(part, -1):
                oc.out_of_order += 1          # accepted, but counted: the stream reordered
            oc.last_index[part] = pulse
            slots[pulse] = value
            oc.filled += 1
            oc.touched = time.monotonic()
            if oc.filled == self.n_slots:
                out.append(self._close(oc))
        if moved:
            self._moved_on(out)
        return out

    def started(self, cpi: int) -> list[ClosedCpi]:
        """bs_tx announced CPI ``cpi`` (its probing reference): CPIs up to it are expected, so
        one whose every message was lost is still reported (closed by the timeout)."""
        if cpi < self.next_new + 2 * self.max_held:
            self._open_through(cpi)
        return []

    def malformed(self, cpi: int | None) -> list[ClosedCpi]:
        """Count one malformed message (against ``cpi`` if readable)."""
        oc = self._open_through(cpi) if cpi is not None and cpi <= self.next_new + 2 * self.max_held else None
        if oc is None:
            self._pending_malformed += 1
        else:
            oc.malformed += 1
            oc.touched = time.monotonic()
        return []

    def expire(self, now: float | None = None) -> list[ClosedCpi]:
        """Close CPIs that received nothing for ``timeout_s`` (call from a timer)."""
        now = time.monotonic() if now is None else now
        return [self._close(oc) for oc in sorted(list(self.open.values()), key=lambda o: o.cpi)
                if now - oc.touched > self.timeout_s]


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


def run_node(factory: Callable[[], Any], argv: Sequence[str] | None = None, name: str = 'node') -> int:
    """Entry point body of every node: ROS env, init, build, spin (EventsExecutor), clean exit.

    SIGINT/SIGTERM ask the spin loop to stop (the node's ``exit_code`` becomes 0) and the node
    and context are shut down in order — no traceback, no log to a dead context; a second signal
    interrupts whatever runs. Returns 0 normally and on Ctrl-C/SIGTERM, 2 for invalid parameters
    (one line on stderr), or the node's own ``exit_code``.
    """
    prepare_node_process()                 # LOCALHOST discovery, log dir, SCHED_BATCH: before rclpy
    import signal

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    from rclpy.impl.implementation_singleton import rclpy_implementation as _impl

    args = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(prog=name, description=f'maisac_ros node {name} (configure with --ros-args)')
    try:
        parser.parse_args(remove_ros_args(args=args)[1:])
    except _impl.RCLInvalidROSArgsError as err:          # e.g. -p x:=[1, true]: rcl cannot parse it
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
            executor = EventsExecutor()
            executor.add_node(node)
            shut_down: list[bool] = []           # rclpy.ok() as a flag: it takes a lock, per message
            node.context.on_shutdown(lambda: shut_down.append(True))
            profile = _profiler(name)
            try:
                # spin_once loop, not spin(): EventsExecutor.spin() can ignore SIGINT/SIGTERM (RECIPES).
                while not shut_down and node.exit_code is None:
                    executor.spin_once(timeout_sec=0.1)
            finally:
                if profile is not None:
                    profile()
            code = int(node.exit_code or 0)
            node.get_logger().info(f'exiting ({"signal" if holder["signals"] else "done"}); '
                                   f'CPU time {time.process_time():.2f} s')
            node.shutdown()
            executor.remove_node(node)
            node.destroy_node()
            return code
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)

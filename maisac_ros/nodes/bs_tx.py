"""bs_tx: the BS transmitter — x[l] and the MA state of every pulse of every CPI.

For CPI k it takes the design in force, calls ``simulation.cpi.transmit_cpi(design, config, seed, k)``
(seeded DL symbols, x[l] = W s[l] + s_sen c[l]) and publishes the probing reference and the DL
reference (the CPI's DL symbols, for ue_rx), then per pulse the MAState and the Pulse (x, DL
symbols, state; the UL symbols are the channel's, so ``ul_symbols`` is empty).

Timing (parameter ``timing``):

* ``lockstep`` — CPI k is sent only when a design with ``valid_from_cpi == k`` has arrived and
  every node in ``consumers`` has published its CpiStatus for CPI k-1. Deterministic for a seed.
* ``free`` — CPIs back to back with the latest design, as fast as possible (``rate_factor`` 0)
  or paced at ``rate_factor`` x real time (CPI k due at k L T_r / rate_factor, its pulses back
  to back). Flow control: CPI k goes out only once every consumer has reported some CPI
  >= k - ``max_cpis_in_flight`` (its highest CpiStatus, so one lost status cannot stall the
  run), which keeps the per-pulse queues far below their QoS depth: "as fast as possible" is
  as fast as the slowest consumer, without loss. ``max_cpis_in_flight: 0`` turns it off — a
  flood, in which consumers that fall behind lose pulses (and report them).

The MAState topic repeats the state carried inside every Pulse, for tools that want only the
antenna positions (rerun, bags); it is published only while it has a subscriber. With
``transport: cpi`` the CPI's pulses go as one PulseCpi on /maisac/cpi/pulse and its states as one
MAStateCpi on /maisac/cpi/ma_state: the same values (docs/ros.md "Transports").

Before CPI 0 it waits until every node in ``ready_nodes`` has announced itself on
/maisac/ready (its inputs and outputs are matched) and its own writers reach the subscribers
of ``ready_subscribers`` (`maisac_ros.ros.matching`), then ``settle_s``. After ``n_cpis`` CPIs (0 = forever)
it waits for the consumers' last statuses (at most ``drain_timeout_s``) and exits 0.
"""

from __future__ import annotations

import json
import time

import numpy as np
from maisac_msgs.msg import Design as DesignMsg
from maisac_msgs.msg import DlReference, NodeActivity, ProbingReference
from rclpy._rclpy_pybind11 import RCLError
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from maisac_ros.graph import topics
from maisac_ros.graph.description import consumers
from maisac_ros.graph.params import Param
from maisac_ros.ros.activity import BEAT_PERIOD_S
from maisac_ros.ros.convert import complex_to_msg, header
from maisac_ros.ros.node import EmulatorNode, run_node
from maisac_ros.simulation.cpi import transmit_cpi
from maisac_ros.storage.runs import parse_ready
from maisac_ros.wire.messages import (
    CPI_STATUS_TYPE,
    FRAME_ID,
    decode_cpi_status,
    encode_ma_state_cpi,
    encode_ma_states,
    encode_pulse_cpi,
    encode_pulses,
    peek_design,
    sim_stamps,
)
from maisac_ros.wire.values import MalformedMessage, design_from_msg

#: Free mode at full speed: CPIs are sent back to back for this long per executor turn.
FULL_SPEED_SLICE_S = 0.005
#: At the end: how long to wait for the readers' acknowledgements, per publisher.
ACK_TIMEOUT_S = 3.0
#: A node whose heartbeat showed its CPU time advancing this recently is computing: bs_tx's
#: timeouts do not count the time in which what they wait for is being computed (4 beats).
WORKING_FRESH_S = 4 * BEAT_PERIOD_S

#: The consumers of a graph started by hand (`maisac launch` names the actual instances).
DEFAULT_CONSUMERS = consumers()

PARAMS = (
    Param('n_cpis', 20, 'CPIs to send, then exit 0; 0 = until stopped', lo=0, hi=2**31 - 1),
    Param(
        'rate_factor',
        0.0,
        'free mode: x real time (pulse every T_r / rate_factor); 0 = as fast as possible',
        lo=0.0,
        hi=1e6,
        dynamic=True,
    ),
    Param('consumers', DEFAULT_CONSUMERS, 'node names whose CpiStatus for CPI k-1 lockstep waits for'),
    Param(
        'ready_nodes',
        ['*consumers'],
        "node names that must announce /maisac/ready before CPI 0; '*consumers' stands for the consumers list",
    ),
    Param(
        'ready_timeout_s',
        60.0,
        'give up (exit 1) if the ready nodes or design 0 do not appear in time (the time in which the optimizer '
        'computes design 0, its heartbeats advancing, is not counted)',
        lo=0.1,
        hi=3600.0,
    ),
    Param(
        'lockstep_timeout_s',
        60.0,
        'lockstep: give up (exit 1) if CPI k-1 or design k does not come in time; '
        'free with flow control: if no consumer status opens the window in time '
        '(time in which what it waits for computes, its heartbeats advancing, is not counted)',
        lo=0.1,
        hi=3600.0,
    ),
    Param(
        'max_cpis_in_flight',
        4,
        'free mode: send CPI k only when every consumer has reported a CPI >= k - '
        'this; 0 = no flow control (consumers that fall behind lose pulses)',
        lo=0,
        hi=2**31 - 1,
    ),
    Param('settle_s', 0.25, 'pause after everyone is ready, for the last DDS matches', lo=0.0, hi=60.0),
    Param(
        'drain_timeout_s', 5.0, 'after the last CPI: wait at most this long for the final statuses', lo=0.0, hi=3600.0
    ),
    Param(
        'timing_log', '', "JSON-lines file of per-CPI send times (CLOCK_MONOTONIC) for benchmarks; '' = off", path='out'
    ),
)


def _name(n: str) -> str:
    return n.lstrip('/')


class BsTx(EmulatorNode):
    def __init__(self, **node_kwargs) -> None:
        super().__init__('bs_tx', PARAMS, **node_kwargs)
        sc = self.config.scenario
        self.consumers = sorted({_name(c) for c in self.params.consumers if c})
        ready = []
        for n in self.params.ready_nodes:
            ready.extend(self.consumers if n == '*consumers' else [_name(n)])
        self.ready_nodes = sorted(set(r for r in ready if r))
        self.ready_seen: set[str] = set()
        #: ready nodes heard announcing in another run only (a part of a split graph launched
        #: with another --run-id): node -> that run
        self.ready_elsewhere: dict[str, str] = {}
        #: valid_from_cpi -> (Design, design_id, held: the design in force re-sent for a late replan)
        self.designs: dict[int, tuple[object, str, bool]] = {}
        self.latest: tuple[object, str, bool] | None = None
        self.busy_seen: dict[str, tuple[float, float]] = {}  # node -> (last beat's cpu_s, when it advanced)
        self.done: dict[int, set[str]] = {}  # cpi -> consumers that reported it
        self.reported = {c: -1 for c in self.consumers}  # consumer -> highest CPI it reported
        self.incomplete: list[tuple[int, str]] = []
        self.next_cpi = 0
        self.started_at: float | None = None  # wall time when CPI 0 may start
        self.waiting_since = time.monotonic()
        self.t0: float | None = None  # free mode pacing origin
        self.finished_sending_at: float | None = None
        self.sqrt_p_sen = float(np.sqrt(sc.p_sen))
        self.empty_ul = np.zeros((sc.n_pulses, 0), complex)
        self.timing_file = open(self.params.timing_log, 'a') if self.params.timing_log else None
        self.publish_failures = 0
        self.pub_ref = self.publisher(topics.PROBING_REFERENCE)
        self.pub_dl_ref = self.publisher(topics.DL_REFERENCE)
        self.per_cpi = self.params.transport == 'cpi'  # one PulseCpi (and MAStateCpi) per CPI
        self.pub_pulse = self.publisher(topics.transported(topics.PULSE, self.params.transport))
        self.pub_state = self.publisher(topics.transported(topics.MA_STATE, self.params.transport))
        self.subscription(topics.DESIGN, self.on_design, raw=True)
        self.subscription(topics.CPI_STATUS, self.on_status, side='collector', raw=True)
        self.subscription(topics.READY, self.on_ready)
        self.subscription(topics.ACTIVITY, self.on_activity)
        self.timer = self.create_timer(self._period(), self.on_timer)
        self.get_logger().info(
            f'{self.params.timing} mode, {self.params.n_cpis or "unbounded"} CPIs; consumers '
            f'{self.consumers}; waiting for {self.ready_nodes} and design 0'
        )

    def _period(self) -> float:
        if self.params.timing == 'free' and self.params.rate_factor == 0:
            if self.params.max_cpis_in_flight == 0:
                return 0.0  # a flood: every spin, a burst of CPIs (FULL_SPEED_SLICE_S)
            # the consumers' statuses open the window and send (try_send); the timer only restarts
            # a slice that ended with the window open (a window of CPIs takes ~2 ms, a slice 5 ms)
            # and checks for a stall. (Not every ms: rclpy inspects a timer callback's signature
            # on every call, ~50 µs.)
            return 0.02
        if self.params.timing == 'free':
            return 1e-3  # every ms: the CPIs that are due
        return 0.02

    def on_parameter_changed(self, name: str, value) -> None:
        if name == 'rate_factor':
            self.t0 = None  # re-anchor the pacing at the next CPI
            self.timer.cancel()
            self.timer = self.create_timer(self._period(), self.on_timer)

    # --- inputs ----------------------------------------------------------------------
    def on_design(self, buf: bytes) -> None:
        peek = peek_design(buf)
        if peek is not None and not self.admit(peek[2], topics.DESIGN):
            return
        if peek is not None and self.latest is not None and peek[0] == self.latest[1]:
            entry, valid = (*self.latest[:2], peek[3]), peek[1]  # the same design again (lockstep, held)
        else:
            try:
                msg = deserialize_message(buf, DesignMsg)
                design = design_from_msg(msg, self.config)
            except MalformedMessage as err:
                self.dropped('Design', err)
                return
            entry, valid = (design, msg.design_id, bool(msg.held)), int(msg.valid_from_cpi)
        self.designs[valid] = entry
        self.latest = entry
        for k in [k for k in self.designs if k < self.next_cpi - 1]:
            del self.designs[k]
        self.try_send()

    def on_status(self, buf: bytes) -> None:
        try:
            msg = decode_cpi_status(buf)
        except MalformedMessage as err:
            if self.admit_bytes(buf, CPI_STATUS_TYPE, topics.CPI_STATUS):
                self.dropped('CpiStatus', err)
            return
        if not self.admit(msg.run_id, topics.CPI_STATUS):
            return
        node = _name(msg.node)
        if node not in self.consumers:
            return
        self.done.setdefault(int(msg.cpi), set()).add(node)
        self.reported[node] = max(self.reported[node], int(msg.cpi))
        if not msg.complete:
            self.incomplete.append((int(msg.cpi), node))
        self.try_send()

    def on_ready(self, msg: String) -> None:
        node = self.admit_ready(msg.data)
        if node is not None:
            self.ready_seen.add(node)
            self.try_send()
            return
        name, run_id = parse_ready(msg.data)
        if name in self.ready_nodes and name not in self.ready_seen and name not in self.ready_elsewhere:
            self.ready_elsewhere[name] = run_id
            self.get_logger().warning(
                f"'{name}' announced ready in run {run_id!r}, not in this run {self.run_gate.run_id!r}: its "
                'messages are not used (a part of the graph started with another --run-id?)'
            )

    def on_activity(self, msg: NodeActivity) -> None:
        """A heartbeat of a node's long computation (`maisac_ros.ros.activity`): note when its CPU
        time last advanced (the waits below do not count time in which what they wait for computes)."""
        if not self.admit(msg.run_id, topics.ACTIVITY):
            return
        node = _name(msg.node)
        if msg.done:
            self.busy_seen.pop(node, None)
            return
        last = self.busy_seen.get(node)
        if last is None or msg.cpu_s > last[0]:
            self.busy_seen[node] = (msg.cpu_s, time.monotonic())

    def _working(self, nodes: set[str] | None) -> bool:
        """Whether one of ``nodes`` (None: any node of the run) computed within the last
        `WORKING_FRESH_S` (its heartbeats' CPU time advanced)."""
        now = time.monotonic()
        return any(
            now - advanced < WORKING_FRESH_S
            for node, (_, advanced) in self.busy_seen.items()
            if nodes is None or node in nodes
        )

    # --- sending ---------------------------------------------------------------------
    def _started(self) -> bool:
        if self.started_at is not None:
            return time.monotonic() >= self.started_at
        if not set(self.ready_nodes) <= self.ready_seen or self.latest is None or self.unmatched_readers():
            return False
        self.started_at = time.monotonic() + self.params.settle_s
        self.get_logger().info(f'all ready; starting in {self.params.settle_s:g} s')
        return False

    def _design_for(self, k: int):
        if self.params.timing == 'lockstep':
            return self.designs.get(k)
        return self.latest

    def _previous_done(self, k: int) -> bool:
        return k == 0 or self.done.get(k - 1, set()) >= set(self.consumers)

    def _window_open(self, k: int) -> bool:
        """Free-mode flow control: every consumer has reported a CPI >= k - max_cpis_in_flight."""
        window = self.params.max_cpis_in_flight
        return window == 0 or not self.consumers or k - window <= min(self.reported.values())

    def try_send(self) -> None:
        if self.exit_code is not None or self.finished_sending_at is not None or not self._started():
            return
        if self.params.timing != 'lockstep':
            if self.params.rate_factor == 0 and self.params.max_cpis_in_flight:
                self._send_free()  # a status opened the window
            elif self.params.rate_factor > 0 and self.latest is not None:
                self._send_due()  # a status opened the window on CPIs that are due (behind the pace)
            return  # else the timer paces free mode
        while self.exit_code is None and self.finished_sending_at is None:
            k = self.next_cpi
            entry = self._design_for(k)
            if entry is None or not self._previous_done(k):
                return
            self.send_cpi(k, *entry)

    def _publish(self, publisher, data) -> None:
        """Publish one per-pulse message (or the DL reference). In free mode at full speed a
        reliable reader that falls far behind makes Fast DDS refuse the write ('cannot publish
        data'); that pulse is lost - the consumers count it - and the run goes on instead of stopping."""
        try:
            publisher.publish(data)
        except RCLError as err:
            if self.params.timing != 'free':
                raise
            self.publish_failures += 1
            self.get_logger().warning(
                f'pulse not sent ({err}); {self.publish_failures} so far', throttle_duration_sec=2.0
            )

    def _send_pulse_by_pulse(self, k: int, design, design_id: str, x, s_dl, run_id: str) -> float:
        """The CPI's L Pulses (and MAStates while anyone listens), as CDR bytes; returns when the
        first Pulse went out (monotonic [s])."""
        sc = self.config.scenario
        L = sc.n_pulses
        pulses = np.arange(L)
        common = dict(
            stamps=sim_stamps((k * L + pulses) * sc.pri_s),
            frame_id=FRAME_ID,
            cpi=k,
            pulses=pulses,
            design_id=design_id,
            tx=design.p_tx,
            rx=design.p_rx,
            run_id=run_id,
        )
        if self.pub_state.get_subscription_count():  # the states first: then bs_tx is idle
            for data in encode_ma_states(**common):
                self._publish(self.pub_state, data)
        pulse_bytes = encode_pulses(n_pulses=L, x=x, dl_symbols=s_dl, ul_symbols=self.empty_ul, **common)
        t_first = time.monotonic()
        for data in pulse_bytes:
            self._publish(self.pub_pulse, data)
        return t_first

    def _send_cpi_at_once(self, k: int, design, design_id: str, x, s_dl, run_id: str) -> float:
        """The transport ``cpi``: the CPI's pulses as one PulseCpi (its states as one MAStateCpi
        while anyone listens); returns when the PulseCpi went out (monotonic [s])."""
        t0 = k * self.config.scenario.n_pulses * self.config.scenario.pri_s
        if self.pub_state.get_subscription_count():
            self._publish(self.pub_state, encode_ma_state_cpi(k, design_id, design.p_tx, design.p_rx, t0, run_id))
        msg = encode_pulse_cpi(k, design_id, x, s_dl, self.empty_ul, design.p_tx, design.p_rx, t0, run_id)
        t_first = time.monotonic()
        self._publish(self.pub_pulse, msg)
        return t_first

    def send_cpi(self, k: int, design, design_id: str, held: bool = False) -> None:
        sc = self.config.scenario
        L = sc.n_pulses
        s_dl, x = transmit_cpi(design, self.config, self.params.seed, k)
        start = header(k * L * sc.pri_s)
        run_id = self.run_gate.run_id
        self.pub_ref.publish(
            ProbingReference(
                header=start,
                run_id=run_id,
                design_id=design_id,
                cpi=k,
                design_held=held,
                code=complex_to_msg(design.code),
                sensing_norm=self.sqrt_p_sen,
                pri_s=sc.pri_s,
            )
        )
        self._publish(
            self.pub_dl_ref,
            DlReference(
                header=start,
                run_id=run_id,
                design_id=design_id,
                cpi=k,
                design_held=held,
                symbols=complex_to_msg(s_dl),
            ),
        )
        send = self._send_cpi_at_once if self.per_cpi else self._send_pulse_by_pulse
        t_first = send(k, design, design_id, x, s_dl, run_id)
        t_last = time.monotonic()
        if self.timing_file is not None:
            self.timing_file.write(
                json.dumps(
                    {
                        'cpi': k,
                        'first_sent': t_first,
                        'last_sent': t_last,
                        'design_id': design_id,
                        'slowest_reported': min(self.reported.values(), default=-1),
                    }
                )
                + '\n'
            )
            self.timing_file.flush()
        self.next_cpi = k + 1
        self.waiting_since = t_last
        if self.params.n_cpis and self.next_cpi >= self.params.n_cpis:
            self.finished_sending_at = t_last
            self.get_logger().info(f'sent {self.next_cpi} CPIs; waiting for the last statuses')

    def on_timer(self) -> None:
        now = time.monotonic()
        if self.finished_sending_at is not None:
            last = self.next_cpi - 1
            if (
                self.done.get(last, set()) >= set(self.consumers)
                or now - self.finished_sending_at > self.params.drain_timeout_s
            ):
                missing = sorted(set(self.consumers) - self.done.get(last, set()))
                if missing:
                    self.get_logger().warning(f'no status for the last CPI {last} from {missing}')
                if self.incomplete:
                    self.get_logger().warning(
                        f'{len(self.incomplete)} incomplete CPI reports, first: {self.incomplete[:5]}'
                    )
                self._wait_for_acks()
                self.get_logger().info('done')
                self.exit_code = 0
            return
        if not self._started():
            missing = sorted(set(self.ready_nodes) - self.ready_seen)
            if self.started_at is None and not missing and self.latest is None and self._working(None):
                self.waiting_since = now  # design 0 is being computed (a full AO): busy, not stalled
            if now - self.waiting_since > self.params.ready_timeout_s:
                unreached = self.unmatched_readers()
                what = (
                    f'nodes {missing} never announced ready'
                    if missing
                    else f'its writers never reached every subscriber ({"; ".join(unreached)})'
                    if unreached
                    else 'no design arrived'
                )
                elsewhere = {n: r for n, r in self.ready_elsewhere.items() if n in missing}
                if elsewhere:
                    runs = ', '.join(f'{n} in run {r!r}' for n, r in sorted(elsewhere.items()))
                    what += f' in this run {self.run_gate.run_id!r} ({runs} instead)'
                self.get_logger().error(f'giving up after {self.params.ready_timeout_s:g} s: {what}')
                self.exit_code = 1
            return
        if self.params.timing == 'lockstep':
            self.try_send()
            k = self.next_cpi
            missing = sorted(set(self.consumers) - self.done.get(k - 1, set())) if k else []
            if self._working(set(missing) if missing else None):
                self.waiting_since = now  # the node it waits for is computing (a replan, a slow map)
            if (
                self.exit_code is None
                and self.finished_sending_at is None
                and now - self.waiting_since > self.params.lockstep_timeout_s
            ):
                what = (
                    f'no CpiStatus for CPI {k - 1} from {missing}' if missing else f'no design with valid_from_cpi={k}'
                )
                self.get_logger().error(f'lockstep stalled for {self.params.lockstep_timeout_s:g} s: {what}')
                self.exit_code = 1
            return
        # free mode: send every CPI that is due (at full speed: all that the window allows)
        if self.latest is None:
            return
        if self.params.rate_factor == 0:
            self._send_free()
        else:
            self._send_due()
        if self.finished_sending_at is None and not self._window_open(self.next_cpi):
            behind = sorted(c for c, k in self.reported.items() if k < self.next_cpi - self.params.max_cpis_in_flight)
            if self._working(set(behind)):
                self.waiting_since = now
        if (
            self.finished_sending_at is None
            and not self._window_open(self.next_cpi)
            and now - self.waiting_since > self.params.lockstep_timeout_s
        ):
            self.get_logger().error(
                f'flow control stalled for {self.params.lockstep_timeout_s:g} s: no CpiStatus for '
                f'CPI {self.next_cpi - self.params.max_cpis_in_flight} or later from {behind}'
            )
            self.exit_code = 1

    def _send_due(self) -> None:
        """Paced free mode: every CPI that is due (CPI k at t0 + k L T_r / rate_factor) while the
        flow-control window is open."""
        sc = self.config.scenario
        now = time.monotonic()
        if self.latest is None:
            return
        period = sc.n_pulses * sc.pri_s / self.params.rate_factor  # between CPI starts [s]
        if self.t0 is None:
            self.t0 = now - self.next_cpi * period
        while self.finished_sending_at is None and self._window_open(self.next_cpi):
            if self.t0 + self.next_cpi * period > now:  # not due yet
                break
            self.send_cpi(self.next_cpi, *self.latest)

    def _send_free(self) -> None:
        """Full speed: CPIs back to back while the flow-control window is open, for at most
        FULL_SPEED_SLICE_S per call (then the executor serves the subscriptions)."""
        end = time.monotonic() + FULL_SPEED_SLICE_S
        while (
            self.finished_sending_at is None
            and self.latest is not None
            and self._window_open(self.next_cpi)
            and time.monotonic() < end
        ):
            self.send_cpi(self.next_cpi, *self.latest)

    def _wait_for_acks(self) -> None:
        """Before exiting: every reader (a recorder that is behind, too) has acknowledged every
        pulse, state and reference. The consumers' statuses prove only that *they* are done; a
        writer that exits takes its unacknowledged samples with it (seen: a bag 16 pulses short
        under load). At most ACK_TIMEOUT_S; Fast DDS answers within a heartbeat."""
        self.wait_for_acks(ACK_TIMEOUT_S)

    def destroy_node(self) -> None:
        if self.timing_file is not None:
            self.timing_file.close()
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    return run_node(BsTx, argv, 'bs_tx')


if __name__ == '__main__':
    raise SystemExit(main())

"""monitor: collects the graph's per-CPI results into one summary (``maisac demo``, benchmarks).

Subscribes to every Eve detector's detections, the BS detection, the link reports and the CPI
statuses; keeps per CPI the Eve outcome of each detector, whether the BS detected the target,
the measured DL SINR (with its standard error, and the design's closed form of the same
quantity: docs/model.md §10), each consumer's pulse accounting and the wall-clock (CLOCK_MONOTONIC)
arrival of the Eve detections. With ``n_cpis`` > 0 it exits 0 once every result of CPIs
0 .. n_cpis-1 is in (or ``timeout_s`` after the last one arrived). The summary JSON
(``summary_file``) is rewritten every ``summary_period_s``, at the end and when the node is
stopped (Ctrl-C, the launcher stopping a failed run).

Runs (storage/runs.py): only this run's messages are used; the others are counted. The summary
says, per node, how many messages of other runs it dropped (the consumers' CpiStatus
``foreign_messages``, the monitor's own) and which other runs announced nodes on the domain
(their latched /maisac/ready).

Progress (``progress_file``, for `maisac launch`'s progress line and stall watch,
`maisac_ros.graph.watch`): a small JSON rewritten every ``progress_period_s`` with what each node
last did and when (CLOCK_MONOTONIC): each consumer's last CpiStatus, the ready announcements,
each node's last heartbeat of a long computation (/maisac/activity: busy, not stalled), in
lockstep the last CPI bs_tx started and the last design; the latest decisions; the losses.
"""

from __future__ import annotations

import functools
import itertools
import json
import time
from pathlib import Path

import numpy as np
from maisac_msgs.msg import Detection, LinkReport, NodeActivity
from std_msgs.msg import String

from maisac_ros.detectors.base import OUTCOMES
from maisac_ros.graph import topics
from maisac_ros.graph.params import Param
from maisac_ros.ros.node import EmulatorNode, run_node
from maisac_ros.simulation.dl_sinr import link_summary
from maisac_ros.storage.runs import parse_ready
from maisac_ros.wire.messages import CPI_STATUS_TYPE, decode_cpi_status, peek_design, peek_reference
from maisac_ros.wire.values import MalformedMessage

PARAMS = (
    Param('detectors', ['paper'], 'Eve detectors whose /maisac/eve/<detector>/detection to collect'),
    Param('n_cpis', 20, 'exit 0 once all results of CPIs 0 .. n_cpis-1 arrived; 0 = until stopped', lo=0, hi=2**31 - 1),
    Param('summary_file', '', "write the summary JSON here; '' = only log it", path='out'),
    Param(
        'summary_period_s',
        1.0,
        'rewrite summary_file this often while running [s]; 0 = only at the end',
        lo=0.0,
        hi=3600.0,
    ),
    Param(
        'timeout_s', 10.0, 'with n_cpis: stop waiting this long after the last result arrived [s]', lo=0.1, hi=3600.0
    ),
    Param('consumers', [''], 'node names that report a CpiStatus per CPI (the launchers set them); [] = those heard'),
    Param('progress_file', '', "write the progress JSON here (maisac launch's progress line); '' = none", path='out'),
    Param('progress_period_s', 0.5, 'rewrite progress_file this often [s]', lo=0.05, hi=3600.0),
)


def summarise(
    per_cpi: dict[int, dict],
    statuses: dict[str, dict[int, dict]],
    detectors: list[str],
    runs: dict | None = None,
) -> dict:
    """The summary table: Eve outcome counts per detector, BS P_D, UE SINR, pulse accounting, the
    CPIs that went out with a held design (a late replan: any consumer's CpiStatus ``design_held``),
    the designs in force (the link reports' design ids) and how often the design changed between CPIs;
    ``runs`` (the run id, foreign messages per node, other runs seen) is added as it is."""
    cpis = sorted(per_cpi)
    eve = {}
    for d in detectors:
        outs = [per_cpi[k]['eve'][d] for k in cpis if d in per_cpi[k]['eve']]
        counts = {o: sum(1 for r in outs if r['outcome'] == o) for o in OUTCOMES}
        eve[d] = {'cpis': len(outs), **counts, 'incomplete': sum(1 for r in outs if not r['complete'])}
    bs = [per_cpi[k]['bs'] for k in cpis if 'bs' in per_cpi[k]]
    design = [per_cpi[k]['sinr_dl_design'] for k in cpis if per_cpi[k].get('sinr_dl_design')]
    nodes = {}
    for node, per in sorted(statuses.items()):
        rows = list(per.values())
        nodes[node] = {
            'cpis': len(rows),
            'incomplete': sum(1 for r in rows if not r['complete']),
            'pulses_expected': sum(r['expected'] for r in rows),
            'pulses_received': sum(r['received'] for r in rows),
            'pulses_lost': sum(r['expected'] - r['received'] for r in rows),
            'malformed': sum(r['malformed'] for r in rows),
            'out_of_order': sum(r['out_of_order'] for r in rows),
        }
    held = sorted({k for per in statuses.values() for k, r in per.items() if r.get('design_held')})
    in_force = [per_cpi[k]['design_id'] for k in cpis if per_cpi[k].get('design_id')]  # the link reports'
    changes = sum(1 for a, b in itertools.pairwise(in_force) if a != b)
    return {
        'cpis': len(cpis),
        'designs': {'held': len(held), 'held_cpis': held, 'in_force': len(set(in_force)), 'changes': changes},
        'detectors': detectors,
        'eve': eve,
        'bs': {
            'cpis': len(bs),
            'detected': int(sum(b['detected'] for b in bs)),
            'p_d': float(np.mean([b['detected'] for b in bs])) if bs else None,
        },
        'ue': {
            **_ue_summary([per_cpi[k] for k in cpis]),
            'sinr_dl_design_min': np.min(design, axis=0).tolist() if design else [],
        },
        'nodes': nodes,
        **({'runs': runs} if runs is not None else {}),
        'per_cpi': [{'cpi': k, **per_cpi[k]} for k in cpis],
    }


def _ue_summary(rows: list[dict]) -> dict:
    """The DL users' measured SINR over the CPIs that have one, beside the design's closed form of
    the same quantity (`simulation.dl_sinr.link_summary`; without it in every CPI - reports of
    older nodes - the measured figures alone)."""
    rows = [r for r in rows if r.get('sinr_dl')]
    if not rows:
        keys = ('sinr_dl_mean', 'sinr_dl_mean_db', 'sinr_dl_se', 'sinr_dl_design_mean', 'sinr_dl_z')
        return {'cpis': 0, **{key: [] for key in keys}, 'sinr_dl_min_pulse_mean': []}
    k = len(rows[0]['sinr_dl'])
    measured = np.array([r['sinr_dl'] for r in rows], float)
    se = np.array([r.get('sinr_dl_se') or [np.nan] * k for r in rows], float)
    paired = all(len(r.get('sinr_dl_design_mean') or []) == k for r in rows)
    design = np.array([r['sinr_dl_design_mean'] for r in rows], float) if paired else None
    s = link_summary(measured, se, design)
    min_pulse = [r['sinr_dl_min_pulse'] for r in rows if len(r.get('sinr_dl_min_pulse') or []) == k]
    return {
        'cpis': len(rows),
        'sinr_dl_mean': s['measured'],
        'sinr_dl_mean_db': (10 * np.log10(s['measured'])).tolist(),
        'sinr_dl_se': s['se'],
        'sinr_dl_design_mean': s['design'],
        'sinr_dl_z': s['z'],
        'sinr_dl_min_pulse_mean': np.mean(min_pulse, axis=0).tolist() if min_pulse else [],
    }


class Monitor(EmulatorNode):
    def __init__(self, **node_kwargs) -> None:
        super().__init__('monitor', PARAMS, **node_kwargs)
        self.detectors = [d for d in self.params.detectors if d]
        self.per_cpi: dict[int, dict] = {}
        self.statuses: dict[str, dict[int, dict]] = {}
        self.results_through = 0  # CPIs 0 .. results_through-1 have every result
        self.last_arrival = time.monotonic()
        self.dirty = False
        self.finished = False
        # progress: what each node last did, CLOCK_MONOTONIC
        self.consumers = sorted({c.lstrip('/') for c in self.params.consumers if c})
        self.reported: dict[str, dict] = {}  # consumer -> last CpiStatus: cpi, t, totals
        self.ready_seen: dict[str, float] = {}  # node of this run -> when it announced
        self.other_runs: dict[str, set[str]] = {}  # run id -> its nodes that announced
        self.foreign_reported: dict[str, int] = {}  # consumer -> foreign_messages of its last status
        self.started: dict | None = None  # lockstep: last CPI bs_tx started {'cpi', 't'}
        self.design: dict | None = None  # lockstep: last design {'valid_from', 't'}
        self.latest_eve = -1  # the latest CPI with an Eve decision
        #: node -> its last heartbeat (/maisac/activity): what it computes, cpu_s, and when (monotonic)
        #: the beat arrived and its CPU time last advanced (the stall watch's "busy")
        self.beats: dict[str, dict] = {}
        self.held: set[int] = set()  # CPIs a consumer reported as sent with a held design
        self.started_at = time.monotonic()
        subs = [
            self.subscription(topics.eve_detection(d), functools.partial(self.on_eve, d), side='collector')
            for d in self.detectors
        ]
        subs.append(self.subscription(topics.BS_DETECTION, self.on_bs, side='collector'))
        subs.append(self.subscription(topics.LINK_REPORT, self.on_link, side='collector'))
        # CDR bytes, read by the fast decoder: every consumer sends one per CPI
        subs.append(self.subscription(topics.CPI_STATUS, self.on_status, side='collector', raw=True))
        self.subscription(topics.READY, self.on_ready)
        self.subscription(topics.ACTIVITY, self.on_activity)
        if self.params.progress_file and self.params.timing == 'lockstep':
            # which of bs_tx and the optimizer a lockstep stall waits for: one lone message per CPI
            # each (not in free timing, where they would cost throughput and the consumers'
            # statuses say who is behind)
            self.subscription(topics.PROBING_REFERENCE, self.on_ref, raw=True)
            self.subscription(topics.DESIGN, self.on_design, raw=True)
        self.last_write = time.monotonic()
        self.last_progress = 0.0
        self.create_timer(0.5, self.on_timer)
        if self.params.progress_file:
            self.create_timer(self.params.progress_period_s, self.write_progress)
        self.announce_ready_when(subs)

    def _row(self, cpi: int) -> dict:
        self.last_arrival = time.monotonic()
        self.dirty = True
        return self.per_cpi.setdefault(int(cpi), {'eve': {}})

    def on_eve(self, detector: str, m: Detection) -> None:
        if not self.admit(m.run_id, topics.eve_detection(detector)):
            return
        self.latest_eve = max(self.latest_eve, int(m.cpi))
        row = self._row(m.cpi)
        row['eve'][detector] = {
            'outcome': m.outcome,
            'delay_lag': m.delay_lag,
            'doppler_hz': m.doppler_hz,
            'complete': m.complete,
            'received_monotonic': time.monotonic(),
        }
        self.check_done()

    def on_bs(self, m: Detection) -> None:
        if not self.admit(m.run_id, topics.BS_DETECTION):
            return
        self._row(m.cpi)['bs'] = {'detected': m.outcome == 'true', 'threshold': m.threshold, 'complete': m.complete}
        self.check_done()

    def on_link(self, m: LinkReport) -> None:
        if not self.admit(m.run_id, topics.LINK_REPORT):
            return
        row = self._row(m.cpi)
        row['sinr_dl'] = list(m.sinr_dl_measured)
        row['sinr_dl_se'] = list(m.sinr_dl_measured_se)
        row['sinr_dl_min_pulse'] = list(m.sinr_dl_min_pulse)
        row['sinr_dl_design'] = list(m.sinr_dl_design)
        row['sinr_dl_design_mean'] = list(m.sinr_dl_design_mean)
        row['floor_dl_w'] = list(m.floor_dl_measured_w)
        row['design_id'] = m.design_id
        row['link_complete'] = m.complete
        self.check_done()

    def on_status(self, buf: bytes) -> None:
        try:
            m = decode_cpi_status(buf)
        except MalformedMessage as err:
            if self.admit_bytes(buf, CPI_STATUS_TYPE, topics.CPI_STATUS):
                self.dropped('CpiStatus', err)
            return
        if not self.admit(m.run_id, topics.CPI_STATUS):
            return
        node, cpi = m.node.lstrip('/'), int(m.cpi)
        per = self.statuses.setdefault(node, {})
        row = {
            'expected': m.pulses_expected,
            'received': m.pulses_received,
            'malformed': m.pulses_dropped_malformed,
            'out_of_order': m.pulses_out_of_order,
            'complete': m.complete,
            'design_held': m.design_held,
        }
        old = per.get(cpi)
        per[cpi] = row
        last = self.reported.setdefault(node, {'cpi': -1, 't': 0.0, 'cpis': 0, 'lost': 0, 'malformed': 0})
        if old is not None:  # a CPI reported again: its counts replace the first report's
            last['lost'] -= old['expected'] - old['received']
            last['malformed'] -= old['malformed']
            last['cpis'] -= 1
        last['cpis'] += 1
        last['lost'] += row['expected'] - row['received']
        last['malformed'] += row['malformed']
        last['cpi'], last['t'] = max(last['cpi'], cpi), time.monotonic()
        self.foreign_reported[node] = max(self.foreign_reported.get(node, 0), int(m.foreign_messages))
        if m.design_held:
            self.held.add(cpi)
        self.dirty = True

    def on_ready(self, m: String) -> None:
        node, run_id = parse_ready(m.data)
        if self.run_gate.admits_ready(run_id):
            self.ready_seen.setdefault(node, time.monotonic())
            return
        if run_id not in self.other_runs:
            self.get_logger().warning(
                f'another maisac run ({run_id}) is on this ROS domain: its messages are counted and dropped'
            )
        self.other_runs.setdefault(run_id, set()).add(node)
        self.admit(run_id, topics.READY)  # counted

    def on_activity(self, m: NodeActivity) -> None:
        if not self.admit(m.run_id, topics.ACTIVITY):
            return
        node, now = m.node.lstrip('/'), time.monotonic()
        last = self.beats.get(node)
        advanced = now if last is None or last['done'] or m.cpu_s > last['cpu_s'] else last['advanced']
        self.beats[node] = {
            'what': m.activity,
            'detail': m.detail,
            'cpi': m.cpi,
            'elapsed_s': m.elapsed_s,
            'cpu_s': m.cpu_s,
            'done': m.done,
            't': now,
            'advanced': advanced,
        }

    def on_ref(self, buf: bytes) -> None:
        peek = peek_reference(buf)
        if peek is not None and self.admit(peek[2], topics.PROBING_REFERENCE):
            self.started = {'cpi': peek[1], 't': time.monotonic()}

    def on_design(self, buf: bytes) -> None:
        peek = peek_design(buf)
        if peek is not None and self.admit(peek[2], topics.DESIGN):
            self.design = {'valid_from': peek[1], 't': time.monotonic()}

    # --- runs and progress ---------------------------------------------------------------
    def runs(self) -> dict:
        """This run's id, the messages of other runs each node dropped, the other runs seen."""
        foreign = dict(self.foreign_reported)
        if self.run_gate.foreign:
            foreign[self.get_name()] = self.run_gate.foreign
        return {
            'run_id': self.run_gate.run_id,
            'foreign': dict(sorted(foreign.items())),
            'foreign_total': sum(foreign.values()),
            'other_runs': {r: sorted(n) for r, n in sorted(self.other_runs.items())},
        }

    def progress(self) -> dict:
        """What `maisac launch` shows and watches (`maisac_ros.graph.watch`)."""
        now = time.monotonic()
        consumers = self.consumers or sorted(self.reported)
        done = min((self.reported.get(c, {'cpi': -1})['cpi'] for c in consumers), default=-1) + 1
        latest = self.per_cpi.get(self.latest_eve, {})
        return {
            'run_id': self.run_gate.run_id,
            'written': now,
            'monitor_started': self.started_at,
            'n_cpis': self.params.n_cpis,
            'timing': self.params.timing,
            'detectors': self.detectors,
            'consumers': consumers,
            'cpis_done': done,
            'results_through': self.results_through,
            'last_result': self.last_arrival if self.per_cpi else None,
            'reported': self.reported,
            'ready': self.ready_seen,
            'started': self.started,
            'design': self.design,
            'activity': self.beats,
            'held': len(self.held),
            'latest': {
                'cpi': self.latest_eve,
                'eve': {d: r['outcome'] for d, r in latest.get('eve', {}).items()},
                'bs': latest['bs']['detected'] if 'bs' in latest else None,
                'sinr_dl': latest.get('sinr_dl', []),
            }
            if latest
            else None,
            **self.runs(),
            'finished': self.finished,
        }

    def write_progress(self) -> None:
        _write_json(Path(self.params.progress_file), self.progress())

    def _complete(self, k: int) -> bool:
        row = self.per_cpi.get(k)
        return (
            row is not None
            and bool(row)
            and 'bs' in row
            and 'sinr_dl' in row
            and all(d in row['eve'] for d in self.detectors)
        )

    def check_done(self) -> None:
        n = self.params.n_cpis
        while (not n or self.results_through < n) and self._complete(self.results_through):
            self.results_through += 1  # a watermark: each CPI is checked once it is in
        if n and self.exit_code is None and self.results_through == n:
            self.finish('all results in')

    def summary(self) -> dict:
        return summarise(self.per_cpi, self.statuses, self.detectors, self.runs())

    def write(self) -> None:
        if self.params.summary_file:
            _write_json(Path(self.params.summary_file), self.summary())
        self.dirty = False

    def finish(self, why: str) -> None:
        self.finished = True
        self.write()
        if self.params.progress_file:
            self.write_progress()
        s = self.summary()
        eve = ', '.join(f'{d}: ' + '/'.join(f'{o} {s["eve"][d][o]}' for o in OUTCOMES) for d in self.detectors)
        self.get_logger().info(
            f'{why}: {s["cpis"]} CPIs; Eve {eve}; BS P_D {s["bs"]["p_d"]}; UE SINR {s["ue"]["sinr_dl_mean"]}'
        )
        self.exit_code = 0

    def on_timer(self) -> None:
        now = time.monotonic()
        if self.dirty and self.params.summary_period_s > 0 and now - self.last_write >= self.params.summary_period_s:
            self.write()
            self.last_write = now
        if self.params.n_cpis and self.per_cpi and time.monotonic() - self.last_arrival > self.params.timeout_s:
            self.finish(f'no result for {self.params.timeout_s:g} s')

    def shutdown(self) -> None:
        """Stopped before the end (Ctrl-C, a failed run): the summary of what came in."""
        if not self.finished:
            self.write()
            if self.params.progress_file:
                self.write_progress()
        super().shutdown()


def _write_json(path: Path, data: dict) -> None:
    """Replace ``path`` with ``data`` as JSON (written beside it and renamed: readers never see half)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + '.part')
    tmp.write_text(json.dumps(data))  # no indent: the C encoder, ~10x faster
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    return run_node(Monitor, argv, 'monitor')


if __name__ == '__main__':
    raise SystemExit(main())

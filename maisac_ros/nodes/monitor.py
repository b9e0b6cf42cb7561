"""monitor: collects the graph's per-CPI results into one summary (``maisac demo``, benchmarks).

Subscribes to every Eve detector's detections, the BS detection, the link reports and the CPI
statuses; keeps per CPI the Eve outcome of each detector, whether the BS detected the target,
the measured DL SINR, each consumer's pulse accounting and the wall-clock (CLOCK_MONOTONIC)
arrival of the Eve detections. With ``n_cpis`` > 0 it exits 0 once every result of CPIs
0 .. n_cpis-1 is in (or ``timeout_s`` after the last one arrived). The summary JSON
(``summary_file``) is rewritten every ``summary_period_s`` and at the end.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from maisac_msgs.msg import CpiStatus, Detection, LinkReport

from maisac_ros.detectors.base import OUTCOMES
from maisac_ros.ros import topics
from maisac_ros.ros.node import EmulatorNode, run_node
from maisac_ros.ros.params import Param
from maisac_ros.ros.qos import COLLECTOR_QOS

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
)


def summarise(per_cpi: dict[int, dict], statuses: dict[str, dict[int, dict]], detectors: list[str]) -> dict:
    """The summary table: Eve outcome counts per detector, BS P_D, UE SINR, pulse accounting."""
    cpis = sorted(per_cpi)
    eve = {}
    for d in detectors:
        outs = [per_cpi[k]['eve'][d] for k in cpis if d in per_cpi[k]['eve']]
        counts = {o: sum(1 for r in outs if r['outcome'] == o) for o in OUTCOMES}
        eve[d] = {'cpis': len(outs), **counts, 'incomplete': sum(1 for r in outs if not r['complete'])}
    bs = [per_cpi[k]['bs'] for k in cpis if 'bs' in per_cpi[k]]
    sinr = np.array([per_cpi[k]['sinr_dl'] for k in cpis if per_cpi[k].get('sinr_dl')], float)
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
    return {
        'cpis': len(cpis),
        'detectors': detectors,
        'eve': eve,
        'bs': {
            'cpis': len(bs),
            'detected': int(sum(b['detected'] for b in bs)),
            'p_d': float(np.mean([b['detected'] for b in bs])) if bs else None,
        },
        'ue': {
            'cpis': int(sinr.shape[0]) if sinr.size else 0,
            'sinr_dl_mean': sinr.mean(axis=0).tolist() if sinr.size else [],
            'sinr_dl_mean_db': (10 * np.log10(sinr.mean(axis=0))).tolist() if sinr.size else [],
            'sinr_dl_design_min': np.min(design, axis=0).tolist() if design else [],
        },
        'nodes': nodes,
        'per_cpi': [{'cpi': k, **per_cpi[k]} for k in cpis],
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
        subs = [
            self.create_subscription(
                Detection, topics.eve_detection(d), lambda m, d=d: self.on_eve(d, m), COLLECTOR_QOS
            )
            for d in self.detectors
        ]
        subs.append(self.create_subscription(Detection, topics.BS_DETECTION, self.on_bs, COLLECTOR_QOS))
        subs.append(self.create_subscription(LinkReport, topics.LINK_REPORT, self.on_link, COLLECTOR_QOS))
        subs.append(self.create_subscription(CpiStatus, topics.CPI_STATUS, self.on_status, COLLECTOR_QOS))
        self.last_write = time.monotonic()
        self.create_timer(0.5, self.on_timer)
        self.announce_ready_when(subs)

    def _row(self, cpi: int) -> dict:
        self.last_arrival = time.monotonic()
        self.dirty = True
        return self.per_cpi.setdefault(int(cpi), {'eve': {}})

    def on_eve(self, detector: str, m: Detection) -> None:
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
        self._row(m.cpi)['bs'] = {'detected': m.outcome == 'true', 'threshold': m.threshold, 'complete': m.complete}
        self.check_done()

    def on_link(self, m: LinkReport) -> None:
        row = self._row(m.cpi)
        row['sinr_dl'] = list(m.sinr_dl_measured)
        row['sinr_dl_design'] = list(m.sinr_dl_design)
        row['design_id'] = m.design_id
        row['link_complete'] = m.complete
        self.check_done()

    def on_status(self, m: CpiStatus) -> None:
        self.statuses.setdefault(m.node.lstrip('/'), {})[int(m.cpi)] = {
            'expected': m.pulses_expected,
            'received': m.pulses_received,
            'malformed': m.pulses_dropped_malformed,
            'out_of_order': m.pulses_out_of_order,
            'complete': m.complete,
        }
        self.dirty = True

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
        while self.results_through < n and self._complete(self.results_through):
            self.results_through += 1  # a watermark: each CPI is checked once it is in
        if n and self.exit_code is None and self.results_through == n:
            self.finish('all results in')

    def summary(self) -> dict:
        return summarise(self.per_cpi, self.statuses, self.detectors)

    def write(self) -> None:
        if self.params.summary_file:
            path = Path(self.params.summary_file)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + '.part')
            tmp.write_text(json.dumps(self.summary()))  # no indent: the C encoder, ~10x faster
            tmp.replace(path)
        self.dirty = False

    def finish(self, why: str) -> None:
        self.write()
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


def main(argv: list[str] | None = None) -> int:
    return run_node(Monitor, argv, 'monitor')


if __name__ == '__main__':
    raise SystemExit(main())

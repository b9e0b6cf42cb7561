"""Detector league: replay one recorded bag through every registered Eve detector (no rclpy).

Eve's DD maps are rebuilt from the bag itself, as the eve_detector node builds them: the Eve
`Observation` messages (``observer == 'eve'``) of each (CPI, Eve grid index) give ``combined[l]``
for l = 0..L-1, the CPI's probing code comes from its `ProbingReference` (or, failing that, the
`Design` in force), and `model.ddmap.dd_map` forms the map. Every detector then decides on the same
maps (`detectors.decide`), and the outcomes (true / dummy / other / none, docs/model.md §6) are counted:
P(outcome) = count / trials, one trial per complete (CPI, Eve index) map. CPIs with missing
pulses are skipped and counted.

Both Eves (docs/model.md §9): the code-aware Eve above, and - when the Eve Observations carry her
direct-path reference samples (``reference``, as the channel node publishes them) - the
reference-channel Eve, whose maps are ``ddmap.dd_map_with_reference(combined, reference)`` of the
same CPIs. Every detector decides on both; each row says which Eve (``reference``: code |
direct).

If the bag also holds live decisions (``Detection`` with ``observer == 'eve'``, e.g. from
``/maisac/eve/<detector>/detection``), the league reports for each such detector how often its
offline decision equals the live one (same decided cell).
"""

from __future__ import annotations

import csv
import logging
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from maisac_ros.config import Config
from maisac_ros.detectors.base import OUTCOMES, decide
from maisac_ros.detectors.registry import available_detectors, make_detector
from maisac_ros.errors import MaisacInputError
from maisac_ros.graph import topics
from maisac_ros.model.ddmap import dd_map, dd_map_with_reference
from maisac_ros.storage.atomic import atomic_output, write_json_atomic
from maisac_ros.wire.cpi_batches import per_pulse_messages

__all__ = [
    'EveMaps',
    'LeagueEntry',
    'LeagueResult',
    'eve_maps_from_bag',
    'eve_maps_from_messages',
    'league_table',
    'plot_league',
    'run_league',
    'save_league',
]

_log = logging.getLogger(__name__)


def _arr(values: Any, dtype=float) -> np.ndarray:
    return np.asarray(list(values) if isinstance(values, (list, tuple)) else values, dtype=dtype)


def _complex(msg: Any) -> np.ndarray:
    return _arr(msg.re) + 1j * _arr(msg.im)


@dataclass
class EveMaps:
    """Eve's DD maps rebuilt from a bag: one per complete (CPI, Eve grid index)."""

    maps: np.ndarray  # (M, D, F) linear power
    cpis: np.ndarray  # (M,) int
    eve_index: np.ndarray  # (M,) int, Eve grid index of each map
    skipped_incomplete: int = 0  # (CPI, Eve index) groups with missing/duplicate pulses
    skipped_no_code: int = 0  # groups whose CPI had no ProbingReference nor Design
    live: dict[tuple[str, str], dict[tuple[int, int], int]] = field(default_factory=dict)
    """Live Eve decisions in the bag: (detector, reference) -> {(cpi, eve_index): flat cell or -1}."""
    config_sha256: set[str] = field(default_factory=set)  # of the bag's designs
    run_id: str | None = None  # the run used (storage/runs.py; '' = a bag from before run ids)
    other_runs: dict[str, int] = field(default_factory=dict)  # runs skipped -> messages
    # the reference-channel Eve's maps: complete groups whose every pulse carries her reference
    direct_maps: np.ndarray | None = None  # (M', D, F) linear power
    direct_cpis: np.ndarray | None = None  # (M',) int
    direct_eve_index: np.ndarray | None = None  # (M',) int
    skipped_no_reference: int = 0  # complete groups with a pulse without a reference sample
    #: the live decisions' thresholds at their decided cells (at the map maximum for none), as `live`
    live_threshold: dict[tuple[str, str], dict[tuple[int, int], float]] = field(default_factory=dict)

    def by_reference(self) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """{'code': (maps, cpis, eve_index), 'direct': ... when the bag has the reference samples}."""
        out = {'code': (self.maps, self.cpis, self.eve_index)}
        if self.direct_maps is not None and self.direct_maps.shape[0]:
            assert self.direct_cpis is not None and self.direct_eve_index is not None
            out['direct'] = (self.direct_maps, self.direct_cpis, self.direct_eve_index)
        return out


def eve_maps_from_messages(
    messages: Iterable[tuple[str, str, Any]], config: Config, eve_index: int | None = None
) -> EveMaps:
    """Rebuild Eve's maps from decoded (topic, msg_type, msg) triples (e.g. `bag.decode_bag`).

    Live decisions (Detection, observer 'eve') are matched to an Eve grid index through the DD
    map their node published under the same namespace (``<ns>/dd_map`` beside
    ``<ns>/detection``), or, without one, when the CPI has a single Eve index.

    Parameters
    ----------
    messages : iterable of (topic, msg_type, message)   'maisac_msgs/msg/Observation', ...;
                                                         other types are ignored
    config : Config                               grid, L, T_r, P_sen
    eve_index : int, optional                     keep only this Eve grid index
    """
    sc = config.scenario
    L = sc.n_pulses
    samples: dict[tuple[int, int], dict[int, complex]] = {}
    references: dict[tuple[int, int], dict[int, complex]] = {}  # Eve's direct-path samples
    duplicates: set[tuple[int, int]] = set()
    codes: dict[int, np.ndarray] = {}
    designs: list[tuple[int, np.ndarray]] = []
    live_raw: list[tuple[tuple[str, str], str, int, int, float]] = []  # (detector, ref), namespace, cpi, cell, eta
    map_index: dict[tuple[str, int], int] = {}  # (namespace, cpi) -> Eve index
    shas: set[str] = set()
    n_f = sc.doppler_bins_hz.size
    for topic, msg_type, msg in _per_pulse(messages, sc.pri_s):
        name = msg_type.rsplit('/', 1)[-1]
        if name == 'Observation':
            if str(msg.observer) != 'eve':
                continue
            observer = int(msg.observer_index)
            if eve_index is not None and observer != eve_index:
                continue
            key = (int(msg.cpi), observer)
            pulses = samples.setdefault(key, {})
            l = int(msg.pulse)
            if l in pulses:
                duplicates.add(key)
            combined = _complex(msg.combined)
            pulses[l] = complex(combined[0]) if combined.size else complex('nan')
            ref = getattr(msg, 'reference', None)  # absent in bags recorded before the field existed
            ref_values = _complex(ref) if ref is not None else np.zeros(0)
            if ref_values.size == 1:
                references.setdefault(key, {})[l] = complex(ref_values[0])
        elif name == 'ProbingReference':
            codes[int(msg.cpi)] = _complex(msg.code)
        elif name == 'Design':
            designs.append((int(msg.valid_from_cpi), _complex(msg.code)))
            if msg.config_sha256:
                shas.add(str(msg.config_sha256))
        elif name == 'Detection' and str(msg.observer) == 'eve':
            di, fi = int(msg.delay_index), int(msg.doppler_index)
            cell = di * n_f + fi if di >= 0 and fi >= 0 else -1
            eve = (str(msg.detector), 'direct' if str(getattr(msg, 'reference', '')) == 'direct' else 'code')
            live_raw.append((eve, topic.rsplit('/', 1)[0], int(msg.cpi), cell, float(msg.threshold)))
        elif name == 'DDMap' and str(msg.observer) == 'eve':
            map_index[(topic.rsplit('/', 1)[0], int(msg.cpi))] = int(msg.observer_index)
    designs.sort(key=lambda d: d[0])

    def code_for(cpi: int) -> np.ndarray | None:
        if cpi in codes:
            return codes[cpi]
        in_force = [c for start, c in designs if start <= cpi]
        return in_force[-1] if in_force else None

    keys, rows, skipped_incomplete, skipped_no_code = [], [], 0, 0
    direct_keys, direct_rows, skipped_no_reference = [], [], 0
    for key in sorted(samples):
        pulses = samples[key]
        if key in duplicates or sorted(pulses) != list(range(L)):
            skipped_incomplete += 1
            continue
        y_all = np.array([pulses[l] for l in range(L)])
        ref = references.get(key, {})
        if sorted(ref) == list(range(L)) and np.all(np.isfinite(y_all)):
            r_e = np.array([ref[l] for l in range(L)])
            if np.all(np.isfinite(r_e)):
                direct_keys.append(key)
                direct_rows.append((y_all, r_e))
        else:
            skipped_no_reference += 1
        code = code_for(key[0])
        if code is None or code.size != L:
            skipped_no_code += 1
            continue
        y = np.array([pulses[l] for l in range(L)])
        if not np.all(np.isfinite(y)):
            skipped_incomplete += 1
            continue
        keys.append(key)
        rows.append((y, code))
    empty = np.zeros((0, sc.delay_bins.size, n_f))
    maps = np.stack([dd_map(y, code, sc) for y, code in rows]) if rows else empty
    direct = np.stack([dd_map_with_reference(y, r, sc) for y, r in direct_rows]) if direct_rows else empty
    cpis = np.array([k[0] for k in keys], int)
    idx = np.array([k[1] for k in keys], int)
    per_cpi: dict[int, list[int]] = {}
    for c, k in sorted(set(keys) | set(direct_keys)):
        per_cpi.setdefault(c, []).append(k)
    live: dict[tuple[str, str], dict[tuple[int, int], int]] = {}
    live_threshold: dict[tuple[str, str], dict[tuple[int, int], float]] = {}
    for det, ns, c, cell, eta in live_raw:
        found = map_index.get((ns, c))
        if found is None and len(per_cpi.get(c, [])) == 1:
            found = per_cpi[c][0]
        if found is not None:
            live.setdefault(det, {})[(c, found)] = cell
            live_threshold.setdefault(det, {})[(c, found)] = eta
    return EveMaps(
        maps,
        cpis,
        idx,
        skipped_incomplete,
        skipped_no_code,
        live,
        shas,
        direct_maps=direct,
        direct_cpis=np.array([k[0] for k in direct_keys], int),
        direct_eve_index=np.array([k[1] for k in direct_keys], int),
        skipped_no_reference=skipped_no_reference,
        live_threshold=live_threshold,
    )


def _per_pulse(messages: Iterable[tuple[str, str, Any]], pri_s: float) -> Iterator[tuple[str, str, Any]]:
    """The messages with a CPI transport's batches as the per-pulse messages they stand for."""
    for topic, msg_type, msg in messages:
        for name, m in per_pulse_messages(msg_type, msg, pri_s):
            yield topics.PULSE_TOPICS.get(topic, topic), name, m


def eve_maps_from_bag(bag: str | Path, config: Config, eve_index: int | None = None, recover: bool = False) -> EveMaps:
    """`eve_maps_from_messages` over one run of a bag (the first run in it: a bag recorded with
    every run, by a recorder started by hand, may hold several; the others are skipped and
    counted in ``other_runs``). ``recover=True`` reads an unfinalised bag."""
    from maisac_ros.storage.reader import decode_bag
    from maisac_ros.storage.recovery import recover_bag
    from maisac_ros.storage.runs import RunSelection, one_run

    if not (Path(bag).is_file() or (Path(bag).is_dir() and not recover)):
        raise MaisacInputError('bag', 'an existing .mcap file or rosbag2 bag folder', str(bag))
    selection = RunSelection()

    def maps_of(path: str | Path) -> EveMaps:
        messages = one_run(((m.topic, m.msg_type, m.data) for m in decode_bag(path)), selection)
        maps = eve_maps_from_messages(messages, config, eve_index)
        maps.run_id, maps.other_runs = selection.run_id, dict(selection.skipped)
        return maps

    if recover:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            fixed = Path(tmp) / 'recovered.mcap'
            recover_bag(bag, out_path=fixed)
            return maps_of(fixed)
    return maps_of(bag)


@dataclass
class LeagueEntry:
    detector: str
    counts: dict[str, int]  # outcome -> count
    trials: int
    live_compared: int = 0  # maps that also have a live decision in the bag
    live_agree: int = 0  # ... with the same decided cell
    reference: str = 'code'  # the Eve: 'code' (knows the probing code) | 'direct' (reference channel)
    #: of the live_compared maps: those whose live threshold (at the live decided cell) is not the
    #: league's there - the live node ran with other settings than the league's
    live_threshold_differs: int = 0
    params: dict[str, Any] = field(default_factory=dict)  # the league's parameters of this detector

    @property
    def label(self) -> str:
        """The row's name in tables and charts: the detector, marked for the reference-channel Eve."""
        return self.detector if self.reference == 'code' else f'{self.detector} (direct)'

    @property
    def probabilities(self) -> dict[str, float]:
        n = max(self.trials, 1)
        return {o: self.counts[o] / n for o in OUTCOMES}

    def standard_errors(self) -> dict[str, float]:
        n = max(self.trials, 1)
        return {o: math.sqrt(p * (1 - p) / n) for o, p in self.probabilities.items()}

    def to_json(self) -> dict[str, Any]:
        p, se = self.probabilities, self.standard_errors()
        out: dict[str, Any] = {
            'detector': self.detector,
            'reference': self.reference,
            'trials': self.trials,
            'counts': dict(self.counts),
        }
        out.update({f'p_{o}': p[o] for o in OUTCOMES})
        out.update({f'p_{o}_se': se[o] for o in OUTCOMES})
        out['live_compared'], out['live_agree'] = self.live_compared, self.live_agree
        out['live_threshold_differs'] = self.live_threshold_differs
        out['params'] = {k: list(v) if isinstance(v, tuple) else v for k, v in self.params.items()}
        return out

    def settings_note(self) -> str | None:
        """The one line that says the live run used other settings than the league's, or None."""
        if not self.live_threshold_differs:
            return None
        given = ', '.join(f'{k}={v}' for k, v in self.params.items()) or 'its defaults'
        return (
            f"the live {self.label} ran with other settings than the league's ({given}): its threshold differs "
            f"in {self.live_threshold_differs} of the {self.live_compared} CPIs compared; give the live run's "
            f'with --param {self.detector}.<param>=VALUE (its params.yaml, node eve_{self.detector})'
        )


@dataclass
class LeagueResult:
    entries: list[LeagueEntry]
    trials: int
    cpis: int
    eve_indices: list[int]
    skipped_incomplete: int
    skipped_no_code: int
    bag: str = ''
    trials_direct: int = 0  # the reference-channel Eve's maps (0: the bag has no reference samples)
    skipped_no_reference: int = 0
    run_id: str | None = None  # the bag's run the maps come from
    other_runs: dict[str, int] = field(default_factory=dict)  # runs of the bag skipped -> messages

    def to_json(self) -> dict[str, Any]:
        return {
            'bag': self.bag,
            'run_id': self.run_id,
            'other_runs': self.other_runs,
            'trials': self.trials,
            'trials_direct': self.trials_direct,
            'cpis': self.cpis,
            'eve_indices': self.eve_indices,
            'skipped_incomplete': self.skipped_incomplete,
            'skipped_no_code': self.skipped_no_code,
            'skipped_no_reference': self.skipped_no_reference,
            'detectors': [e.to_json() for e in self.entries],
        }


def check_league(
    config: Config,
    detectors: Sequence[str] | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """The league's detectors, built: {name: detector}. MaisacInputError for an unknown or
    repeated name, parameters of a detector not in the league, or a parameter a detector refuses.

    detectors : names (default: all of `available_detectors()`)
    params : {detector: {param: value}}   passed to `make_detector`
    """
    known = sorted(available_detectors())
    names = known if detectors is None else list(detectors)
    for name in names:
        if name not in known:
            raise MaisacInputError('--detectors', 'one of the registered detectors: ' + ', '.join(known), name)
    if len(set(names)) != len(names):
        raise MaisacInputError('--detectors', 'distinct detector names', ' '.join(names))
    params = dict(params or {})
    unknown = sorted(set(params) - set(names))
    if unknown:
        raise MaisacInputError(
            '--param', f'DETECTOR.KEY=VALUE for a detector of the league ({", ".join(names)})', unknown
        )
    return {name: make_detector(name, config, **dict(params.get(name, {}))) for name in names}


def run_league(
    maps: EveMaps,
    config: Config,
    detectors: Sequence[str] | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
) -> LeagueResult:
    """Every detector (default: all of `available_detectors()`) on the same maps, for each Eve the
    bag has maps of (the code-aware Eve's rows first, then the reference-channel Eve's).

    params : {detector: {param: value}}   passed to `make_detector` (the same for both Eves;
                                          checked by `check_league`)
    """
    built = check_league(config, detectors, params)
    eves = maps.by_reference()
    entries = []
    for reference, (eve_maps, cpis, eve_index) in eves.items():
        for name, det in built.items():
            counts = {o: 0 for o in OUTCOMES}
            entry = LeagueEntry(
                name, counts, int(eve_maps.shape[0]), reference=reference, params=dict((params or {}).get(name, {}))
            )
            if eve_maps.shape[0]:
                dec = decide(det, eve_maps, config.scenario)
                for code in np.asarray(dec.outcome).ravel():
                    counts[OUTCOMES[int(code)]] += 1
                live = maps.live.get((name, reference), {})
                live_eta = maps.live_threshold.get((name, reference), {})
                eta = None
                for k, (c, i) in enumerate(zip(cpis, eve_index, strict=True)):
                    key = (int(c), int(i))
                    if key in live:
                        entry.live_compared += 1
                        entry.live_agree += int(live[key] == int(dec.cell[k]))
                        if key in live_eta:
                            if eta is None:
                                eta = det.detect(eve_maps)[1].reshape(eve_maps.shape[0], -1)
                            # the node's threshold at its decided cell (at the map maximum for none)
                            cell = live[key] if live[key] >= 0 else int(np.argmax(eve_maps[k]))
                            ours = float(eta[k, cell])
                            if not math.isclose(ours, live_eta[key], rel_tol=1e-6, abs_tol=1e-300):
                                entry.live_threshold_differs += 1
            entries.append(entry)
    all_cpis = np.concatenate([c for _, c, _ in eves.values()])
    all_points = np.concatenate([i for _, _, i in eves.values()])
    return LeagueResult(
        entries,
        int(maps.maps.shape[0]),
        int(np.unique(all_cpis).size),
        sorted({int(i) for i in all_points}),
        maps.skipped_incomplete,
        maps.skipped_no_code,
        trials_direct=int(eves['direct'][0].shape[0]) if 'direct' in eves else 0,
        skipped_no_reference=maps.skipped_no_reference,
        run_id=maps.run_id,
        other_runs=dict(maps.other_runs),
    )


def league_table(result: LeagueResult) -> str:
    """Plain-text table: one row per (Eve, detector), P(outcome) with standard errors."""
    head = f'{"detector":<20}{"Eve":>10}' + ''.join(f'{"P(" + o + ")":>16}' for o in OUTCOMES) + f'{"live agree":>14}'
    lines = [head, '-' * len(head)]
    for e in result.entries:
        p, se = e.probabilities, e.standard_errors()
        live = f'{e.live_agree}/{e.live_compared}' if e.live_compared else '-'
        lines.append(
            f'{e.label:<20}{e.reference:>10}' + ''.join(f'{p[o]:>9.3f} ±{se[o]:.3f}' for o in OUTCOMES) + f'{live:>14}'
        )
    direct = (
        f'; reference-channel Eve (direct): {result.trials_direct} trials'
        if result.trials_direct
        else '; no reference-channel Eve (the bag has no direct-path reference samples)'
    )
    lines.append(
        f'code-aware Eve (code): {result.trials} trials = {result.cpis} CPIs x Eve indices {result.eve_indices}'
        + direct
        + f'; skipped: {result.skipped_incomplete} incomplete, '
        f'{result.skipped_no_code} without a code, {result.skipped_no_reference} without reference samples'
    )
    if result.other_runs:
        from maisac_ros.storage.runs import RunSelection

        lines.append(RunSelection(result.run_id, 0, result.other_runs).describe())
    return '\n'.join(lines)


def plot_league(result: LeagueResult, path: str | Path, title: str = '') -> Path:
    """Grouped bar chart: P(true), P(dummy), P(other), P(none) per detector and Eve, with ±1 SE
    (the reference-channel Eve's bars after a gap, labelled ``<detector>_direct``)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = [e.label for e in result.entries]
    # a gap of one group between the code-aware Eve's detectors and the reference-channel Eve's
    x = np.arange(len(names)) + np.cumsum(
        [0] + [int(a.reference != b.reference) for a, b in zip(result.entries, result.entries[1:], strict=False)]
    )
    width = 0.8 / len(OUTCOMES)
    colours = {'true': '#d62728', 'dummy': '#1f77b4', 'other': '#7f7f7f', 'none': '#2ca02c'}
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(names) + 3), 3.6), constrained_layout=True)
    for j, o in enumerate(OUTCOMES):
        p = [e.probabilities[o] for e in result.entries]
        se = [e.standard_errors()[o] for e in result.entries]
        ax.bar(x + (j - 1.5) * width, p, width, yerr=se, capsize=2, label=f'P({o})', color=colours[o])
    ax.set_xticks(x, names, rotation=30 if result.trials_direct else 0, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel('probability')
    ax.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.01, 1.0), frameon=False)
    eves = f'; reference-channel Eve: {result.trials_direct}' if result.trials_direct else ''
    ax.set_title(title or f'Detector league: {result.trials} trials ({result.cpis} CPIs){eves}', fontsize=10)
    ax.grid(axis='y', alpha=0.3)
    path = Path(path)
    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=130)
    finally:
        plt.close(fig)
    return path


def save_league(result: LeagueResult, out_dir: str | Path, stem: str = 'league') -> dict[str, Path]:
    """Write <stem>.json, <stem>.csv and <stem>.png into out_dir; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {'json': out / f'{stem}.json', 'csv': out / f'{stem}.csv', 'png': out / f'{stem}.png'}
    write_json_atomic(paths['json'], result.to_json())
    with atomic_output(paths['csv']) as tmp, open(tmp, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(
            ['detector', 'trials']
            + [f'p_{o}' for o in OUTCOMES]
            + [f'p_{o}_se' for o in OUTCOMES]
            + ['live_compared', 'live_agree', 'reference']
        )
        for e in result.entries:
            p, se = e.probabilities, e.standard_errors()
            w.writerow(
                [e.detector, e.trials]
                + [f'{p[o]:.6g}' for o in OUTCOMES]
                + [f'{se[o]:.6g}' for o in OUTCOMES]
                + [e.live_compared, e.live_agree, e.reference]
            )
    plot_league(result, paths['png'])
    return paths

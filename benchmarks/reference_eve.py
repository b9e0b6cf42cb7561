"""The paper's Eve (she knows the probing code) against a reference-channel Eve (docs/model.md §9:
she correlates with the direct-path signal she receives from the BS), on the designs of
`maisac reproduce all`.

Runs `reproduce all` twice into one directory - the paper's Eve, then the reference-channel Eve
(`sensing.eve_reference: direct`; it changes no design, so the second run reuses every design
and re-runs only the Monte Carlo: 50 CPIs at each of the 16 grid points, 800 trials, the same
CPIs for both Eves) - and prints:

1. for every scheme and rho, P(true), P(dummy), P(other), P(none) with standard errors for both
   Eves, side by side;
2. at rho = 0.5, what the maps look like: for each Eve the Monte-Carlo mean map over Eve's grid
   (400 CPIs per point), its strongest bin, and the true and dummy bins against the map's median
   (dB), with each design's antenna motion (RMS pulse-to-pulse step and RMS excursion from the
   pulse-mean position, in wavelengths);
3. at rho = 0.5, the proposed design with its antennas frozen at the pulse-mean positions (the
   same W): which part of the design does what against each Eve.

The tables are also written to OUT/reference_eve.md (and the numbers to OUT/reference_eve.json).
Run: .venv/bin/python benchmarks/reference_eve.py [--out out/paper] [--jobs 2]
(about 1 min when the designs exist, plus `reproduce all`'s design time otherwise)
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from maisac_ros.config import Config, load_config
from maisac_ros.model.design import SCHEMES, Design
from maisac_ros.simulation.monte_carlo import mean_eve_maps, monte_carlo
from maisac_ros.storage.design_file import load_design
from maisac_ros.studies.reproduce import FIG2_RHO, design_path, reproduce

EVES = (('code', 'code-aware Eve (paper)'), ('direct', 'reference-channel Eve'))
OUTCOMES = ('true', 'dummy', 'other', 'none')
MAP_REALISATIONS = 400


def with_reference(config: Config, reference: str) -> Config:
    return replace(config, sensing=replace(config.sensing, eve_reference=reference))


def _p(rec: dict, outcome: str) -> str:
    return f'{rec[f"p_eve_{outcome}"]:.3f} ± {rec[f"p_eve_{outcome}_se"]:.3f}'


def probability_table(records: dict[str, list[dict]]) -> str:
    head = (
        '| scheme | rho | ' + ' | '.join(f'{eve[0]} P({o})' for eve in EVES for o in OUTCOMES) + ' |\n'
        '|---|---|' + '---|' * (len(EVES) * len(OUTCOMES)) + '\n'
    )
    by_key = {eve: {(r['scheme'], r['rho']): r for r in recs} for eve, recs in records.items()}
    rows = []
    for scheme, rho in sorted(by_key['code'], key=lambda k: (k[1], SCHEMES.index(k[0]))):
        cells = [_p(by_key[eve][(scheme, rho)], o) for eve, _ in EVES for o in OUTCOMES]
        rows.append(f'| {scheme} | {rho:.1f} | ' + ' | '.join(cells) + ' |')
    return head + '\n'.join(rows) + '\n'


def motion_wavelengths(design: Design, wavelength_m: float) -> tuple[float, float]:
    """(RMS pulse-to-pulse step, RMS excursion from the pulse-mean position) of the Tx antennas, in lambda."""
    step = np.linalg.norm(np.diff(design.p_tx, axis=0), axis=-1)
    excursion = np.linalg.norm(design.p_tx - design.p_tx.mean(axis=0), axis=-1)
    return float(np.sqrt(np.mean(step**2)) / wavelength_m), float(np.sqrt(np.mean(excursion**2)) / wavelength_m)


def map_summary(design: Design, config: Config) -> dict:
    """The Monte-Carlo mean map over Eve's grid: strongest bin, true and dummy bins vs the median [dB]."""
    sc = config.scenario
    maps = mean_eve_maps(design, config, np.arange(sc.n_eve), n_real=MAP_REALISATIONS)
    maps = maps / np.median(maps.reshape(sc.n_eve, -1), axis=1)[:, None, None]  # each point vs its median
    mean = maps.mean(axis=0)
    peak = np.unravel_index(int(np.argmax(mean)), mean.shape)
    return {
        'peak': (int(sc.delay_bins[peak[0]]), float(sc.doppler_bins_hz[peak[1]])),
        'true_db': float(10 * np.log10(mean[sc.true_index])),
        'dummy_db': float(10 * np.log10(mean[sc.dummy_index])),
        'peak_db': float(10 * np.log10(mean[peak])),
    }


def _bin(b: tuple[int, float], config: Config) -> str:
    sc = config.scenario
    name = 'true' if b == tuple(sc.true_bin) else 'dummy' if b == tuple(sc.dummy_bin) else 'other'
    return f'({b[0]}, {b[1]:g} Hz) {name}'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default='out/paper', help='reproduce directory (designs reused if present)')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    out = Path(args.out)
    config = load_config()
    started = time.perf_counter()
    records = {}
    for eve, _ in EVES:
        records[eve] = reproduce(with_reference(config, eve), 'all', out, jobs=args.jobs, quiet=True)
    text = ['## Both Eves on the designs of `maisac reproduce all` (800 trials each, the same CPIs)\n']
    text.append(probability_table(records))

    rows, summary = [], {}
    for scheme in SCHEMES:
        d = load_design(design_path(out, scheme, FIG2_RHO), config)
        step, excursion = motion_wavelengths(d, config.scenario.wavelength_m)
        for eve, label in EVES:
            s = map_summary(d, with_reference(config, eve))
            summary[f'{scheme}/{eve}'] = {**s, 'step_lambda': step, 'excursion_lambda': excursion}
            rows.append(
                f'| {scheme} | {step:.2f} / {excursion:.2f} | {label} | {_bin(s["peak"], config)} | '
                f'{s["peak_db"]:.1f} | {s["true_db"]:.1f} | {s["dummy_db"]:.1f} |'
            )
    text.append(
        f'\n## Mean maps at rho = {FIG2_RHO} ({MAP_REALISATIONS} CPIs per grid point, averaged over the grid)\n'
    )
    text.append(
        '| scheme | Tx motion RMS step / excursion [lambda] | Eve | strongest bin | its level | '
        'true bin | dummy bin |\n|---|---|---|---|---|---|---|'
    )
    text.append('\n'.join(rows) + '\n\n(levels in dB above the map median)\n')

    prop = load_design(design_path(out, 'proposed', FIG2_RHO), config)
    frozen = replace(prop, p_tx=np.broadcast_to(prop.p_tx.mean(axis=0), prop.p_tx.shape).copy(), scheme='frozen')
    text.append(f'\n## The proposed design at rho = {FIG2_RHO}, moving and frozen at its pulse-mean positions\n')
    text.append('| design | Eve | P(true) | P(dummy) | P(other) | P(none) |\n|---|---|---|---|---|---|')
    frozen_rows = []
    for name, d in (('proposed', prop), ('proposed, Tx frozen', frozen)):
        for eve, label in EVES:
            p = monte_carlo(d, with_reference(config, eve)).probabilities()
            summary[f'{name}/{eve}/mc'] = p
            frozen_rows.append(f'| {name} | {label} | ' + ' | '.join(_p(p, o) for o in OUTCOMES) + ' |')
    text.append('\n'.join(frozen_rows) + '\n')
    report = '\n'.join(text)
    print(report)
    (out / 'reference_eve.md').write_text(report)
    (out / 'reference_eve.json').write_text(json.dumps({'records': records, 'maps': summary}, indent=1))
    print(f'{time.perf_counter() - started:.1f} s; wrote {out / "reference_eve.md"} and {out / "reference_eve.json"}')


if __name__ == '__main__':
    main()

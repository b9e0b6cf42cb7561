"""What each impairment of the world (docs/model.md §11) does to one design: the README table.

Makes the proposed design at rho = 0.5 (`optimize`, the config's budgets: ~15-20 s) and benchmark 1
(`initial_design`), or takes them from --proposed / --b1, then runs the Monte Carlo
(`evaluation.trials_per_point` trials at each Eve point; 4 per point for `uniform:200`) in the ideal
world and in a list of worlds, one impairment at a time, and prints a markdown table of Eve's
P(dummy) and P(true) and the BS's P_D with standard errors.

Run: .venv/bin/python benchmarks/world_effects.py [--proposed D.npz] [--b1 D.npz] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

from maisac_ros.config import load_config
from maisac_ros.model.design import initial_design
from maisac_ros.optim.optimizer import optimize
from maisac_ros.resources import require_shipped_config
from maisac_ros.simulation.monte_carlo import monte_carlo
from maisac_ros.storage.design_file import load_design

#: (label, config file or None for config/paper.yaml, overrides)
WORLDS = [
    ('ideal (the paper)', None, {}),
    ('position_jitter_m = 0.5 mm (0.05 λ)', None, {'world.position_jitter_m': 0.0005}),
    ('position_jitter_m = 1 mm (0.1 λ)', None, {'world.position_jitter_m': 0.001}),
    ('position_jitter_m = 2 mm (0.2 λ)', None, {'world.position_jitter_m': 0.002}),
    ('position_bias_m = 1 mm', None, {'world.position_bias_m': 0.001}),
    ('port_pitch_m = 2 mm', None, {'world.port_pitch_m': 0.002}),
    ('csi_error = 0.1', None, {'world.csi_error': 0.1}),
    ('csi_error = 0.3', None, {'world.csi_error': 0.3}),
    ('target_offset_m = [0.5, 0, 0]', None, {'world.target_offset_m': [0.5, 0.0, 0.0]}),
    ('rician_k_db = 3', None, {'world.rician_k_db': 3}),
    ('swerling = 1', None, {'world.swerling': 1}),
    ('swerling = 2', None, {'world.swerling': 2}),
    ('eve_cfo_hz = 625 (one Doppler bin)', None, {'world.eve_cfo_hz': 625.0}),
    ('eve_phase_noise_rad = 0.2', None, {'world.eve_phase_noise_rad': 0.2}),
    ('rho_si = 0.02 (10x)', None, {'world.rho_si': 0.02}),
    ('clutter: config/world_clutter.yaml', 'world_clutter.yaml', {}),
    ('eve_positions = uniform:200', None, {'world.eve_positions': 'uniform:200'}),
]


def _cell(p: dict, key: str) -> str:
    return f'{p[key]:.3f} ± {p[key + "_se"]:.3f}'


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--proposed', default=None, help='a proposed design file (default: optimize one)')
    parser.add_argument('--b1', default=None, help='a benchmark-1 design file (default: init-design)')
    parser.add_argument('--json', default=None, help='also write the rows to this JSON file')
    args = parser.parse_args()
    base = load_config()
    proposed = load_design(args.proposed, base) if args.proposed else optimize(base, 'proposed', 0.5)
    b1 = load_design(args.b1, base) if args.b1 else initial_design(base, 0.5, base.optimizer.seed)
    print(f'proposed: Psi_E = {proposed.metrics["psi_eve"]:.4f}; b1: Psi_E = {b1.metrics["psi_eve"]:.4f}')
    print('| world | proposed Eve P(dummy) | proposed Eve P(true) | proposed BS P_D | b1 Eve P(true) | b1 BS P_D |')
    print('|---|---|---|---|---|---|')
    rows = []
    for label, path, overrides in WORLDS:
        config = load_config(require_shipped_config(path) if path else None, overrides)
        trials = None if config.world.eve_positions.kind == 'grid' else 4
        started = time.perf_counter()
        p = monte_carlo(proposed, config, trials_per_point=trials).probabilities()
        q = monte_carlo(b1, config, trials_per_point=trials).probabilities()
        seconds = time.perf_counter() - started
        rows.append({'world': label, 'proposed': p, 'b1': q, 'seconds': seconds})
        cells = [_cell(p, 'p_eve_dummy'), _cell(p, 'p_eve_true'), _cell(p, 'p_bs_detect')]
        cells += [_cell(q, 'p_eve_true'), _cell(q, 'p_bs_detect')]
        print(f'| {label} | ' + ' | '.join(cells) + ' |', flush=True)
    if args.json:
        with open(args.json, 'w') as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

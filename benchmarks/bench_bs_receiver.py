"""What the trajectory-aware BS receiver costs the optimiser's hot path: the position sweep.

Three evaluators score the same sweep (every feasible +-x/+-y move of every antenna at every
pulse, 6 mm) of the same design, interleaved, --repeats times each:

* ``old``     : ``maisac_ros/optim/evaluator.py`` at --old-rev (default d015a3f, before
                ``sensing.bs_receiver`` existed), loaded from git into a temporary module;
* ``matched`` : this checkout, ``sensing.bs_receiver: matched`` (the default);
* ``aware``   : this checkout, ``sensing.bs_receiver: aware`` (each Tx move also changes the BS's
                reference at the receive pulse using that state, and its normalisation).

Designs: the B1 initialisation (static arrays) and the same layout on a seeded random Tx walk
(moving arrays, 'tx' and 'rx' echo states alike in cost). old and matched are checked equal
(rtol 1e-9 on every surrogate) before timing. CPU time of this process (time.process_time: the
shared host's other load moves it less than wall time), BLAS on one thread as in the optimiser;
the median and the least ms per sweep, and the ratios to old, are printed.
Run: .venv/bin/python benchmarks/bench_bs_receiver.py [--repeats 40] [--old-rev REV]
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import fields
from pathlib import Path
from types import ModuleType

import numpy as np

from maisac_ros.config import load_config
from maisac_ros.model.design import initial_design
from maisac_ros.optim.evaluator import Evaluator, single_threaded_blas
from maisac_ros.optim.positions import all_moves
from maisac_ros.optim.stages import make_state, stage_spec

ROOT = Path(__file__).resolve().parents[1]


def load_old(rev: str, tmp: Path) -> ModuleType:
    """``maisac_ros/optim/evaluator.py`` at ``rev`` as a module of its own (on today's model code)."""
    source = subprocess.run(
        ['git', '-C', str(ROOT), 'show', f'{rev}:maisac_ros/optim/evaluator.py'],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    path = tmp / 'evaluator_old.py'
    path.write_text(source)
    spec = importlib.util.spec_from_file_location('evaluator_old', path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules['evaluator_old'] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def walk(p_tx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A gentle random walk of every Tx antenna from its static position (1 mm steps at most)."""
    return p_tx + np.cumsum(rng.uniform(-1e-3, 1e-3, p_tx.shape) * [1, 1, 0], axis=0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=40)
    parser.add_argument('--old-rev', default='d015a3f', help='git revision of the evaluator before the option')
    args = parser.parse_args()
    configs = {r: load_config(overrides={'sensing.bs_receiver': r}) for r in ('matched', 'aware')}
    b1 = initial_design(configs['matched'], 0.5, 42)
    layouts = {'static (B1)': b1.p_tx, 'moving Tx': walk(b1.p_tx, np.random.default_rng(3))}
    with tempfile.TemporaryDirectory() as tmp, single_threaded_blas():
        old = load_old(args.old_rev, Path(tmp))
        print(f'position sweep of one design (6 mm moves), CPU ms per sweep; old = evaluator.py at {args.old_rev}')
        print(f'{"design":>12} {"moves":>6} | {"old":>13} | {"matched":>13} | {"aware":>13} | matched/old aware/old')
        for label, p_tx in layouts.items():
            runs = {}
            for name, cls, cfg in (
                ('old', old.Evaluator, configs['matched']),
                ('matched', Evaluator, configs['matched']),
                ('aware', Evaluator, configs['aware']),
            ):
                ev = cls(cfg, b1.code, 0.5)
                state = make_state(ev, stage_spec('hc'), b1.w, p_tx, b1.p_rx)
                moves = all_moves(state, 0.006)
                moves = moves.take(ev.move_feasible(state.p_tx, state.p_rx, moves))
                runs[name] = (ev, state, moves)
            want = runs['old'][0].sweep(runs['old'][1].pc, b1.w, p_tx, b1.p_rx, runs['old'][2])
            got = runs['matched'][0].sweep(runs['matched'][1].pc, b1.w, p_tx, b1.p_rx, runs['matched'][2])
            for f in fields(want):
                np.testing.assert_allclose(getattr(got, f.name), getattr(want, f.name), rtol=1e-9, err_msg=f.name)
            times: dict[str, list[float]] = {name: [] for name in runs}
            for _ in range(args.repeats):
                for name, (ev, state, moves) in runs.items():
                    start = time.process_time()
                    ev.sweep(state.pc, b1.w, p_tx, b1.p_rx, moves)
                    times[name].append(1e3 * (time.process_time() - start))
            med = {k: statistics.median(v) for k, v in times.items()}
            least = {k: min(v) for k, v in times.items()}
            cells = ' | '.join(f'{med[k]:5.2f} ({least[k]:5.2f})' for k in ('old', 'matched', 'aware'))
            print(
                f'{label:>12} {len(runs["old"][2]):>6} | {cells} | '
                f'{med["matched"] / med["old"]:11.2f} {med["aware"] / med["old"]:9.2f}   (median (least))'
            )


if __name__ == '__main__':
    main()

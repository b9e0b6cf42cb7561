"""The trajectory-aware BS receiver study of docs/aware_receiver.md, re-runnable end to end.

1. ``maisac reproduce all`` with the config as given (the paper's matched BS receiver by default)
   into OUT/matched;
2. the same with ``sensing.bs_receiver: aware`` into OUT/aware (designs made *for* the aware
   receiver). Designs already on disk with the same config hash are reused, so a re-run only
   evaluates;
3. `studies.aware_receiver`: the designs of 1 under both receivers (same trials), and the designs
   of 1 vs 2 each under its own receiver -> OUT/aware_receiver.md, OUT/aware_receiver.json, stdout.

Run: .venv/bin/python benchmarks/aware_receiver_study.py --out out/aware_study   (two `reproduce all`
runs, ~3 min each on 2 idle cores, then ~1 min of Monte Carlo)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from maisac_ros.commands.options import config_from_args
from maisac_ros.studies.aware_receiver import design_comparison, markdown_tables, receiver_comparison, with_bs_receiver
from maisac_ros.studies.reproduce import reproduce


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', required=True, type=Path, help='output directory (two reproduce runs and the tables)')
    parser.add_argument('--config', help='scenario YAML (default: config/paper.yaml)')
    parser.add_argument('--set', action='append', metavar='KEY=VALUE', help='config override (repeatable)')
    parser.add_argument('--jobs', type=int, default=2, help='parallel design processes')
    parser.add_argument('--trials', type=int, default=None, help='realisations per Eve grid point (default 50)')
    args = parser.parse_args()
    config = with_bs_receiver(config_from_args(args), 'matched')
    aware = with_bs_receiver(config, 'aware')
    seconds = {}
    for name, cfg in (('matched', config), ('aware', aware)):
        started = time.perf_counter()
        reproduce(cfg, 'all', args.out / name, jobs=args.jobs, trials=args.trials, quiet=True)
        seconds[name] = time.perf_counter() - started
    started = time.perf_counter()
    same = receiver_comparison(config, args.out / 'matched', trials=args.trials)
    designed = design_comparison(config, args.out / 'matched', args.out / 'aware', trials=args.trials)
    seconds['evaluation'] = time.perf_counter() - started
    text = markdown_tables(same, designed)
    (args.out / 'aware_receiver.md').write_text(text)
    (args.out / 'aware_receiver.json').write_text(
        json.dumps({'same_designs': same, 'designed': designed, 'seconds': seconds}, indent=1)
    )
    print(text)
    print(
        f'reproduce all: {seconds["matched"]:.0f} s (matched), {seconds["aware"]:.0f} s (aware) - designs on disk '
        f'reused; study Monte Carlo {seconds["evaluation"]:.0f} s; tables in {args.out / "aware_receiver.md"}'
    )


if __name__ == '__main__':
    main()

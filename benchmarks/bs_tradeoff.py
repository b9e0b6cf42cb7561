"""Eve deception vs the BS's own detection test: the proposed design under changed BCP settings.

With Table I's weights the proposed design meets SINR_BS >= 4 with almost no margin and its BS
detection probability (the paper's §V detector) sits near 0.9. This prints, for rho = 0.5, one
design per setting of the BCP stage and the BS constraint, and the same 800-trial Monte Carlo for
each: Psi_E, SINR_BS, Eve's P(true) / P(dummy), BS P_D — how much deception each step of BS margin
costs (README, "Reproducing the paper").
Run: .venv/bin/python benchmarks/bs_tradeoff.py   (about 1.5 min)
"""

from __future__ import annotations

from maisac_ros.config import load_config
from maisac_ros.optim.optimizer import OptimizerOptions, optimize
from maisac_ros.simulation.monte_carlo import monte_carlo

RELAXED = {f'optimizer.preserve.{k}': 0.3 for k in ('margin', 'dominance', 'threshold', 'peak')}
NONE = {f'optimizer.preserve.{k}': 0.0 for k in ('margin', 'dominance', 'threshold', 'peak')}
SETTINGS = [
    ('none (Table I)', {}),
    ('lambda_BS,thr 0.05 -> 1', {'optimizer.weights.lambda_bs_thr': 1.0}),
    ('lambda_BS,thr -> 5 (config/bs_margin.yaml)', {'optimizer.weights.lambda_bs_thr': 5.0}),
    (
        'lambda_BS,thr -> 5, preserve -> 0.3 each',
        {'optimizer.weights.lambda_bs_thr': 5.0, **RELAXED},
    ),
    ('lambda_BS,thr -> 20, no preserve', {'optimizer.weights.lambda_bs_thr': 20.0, **NONE}),
    ('Gamma_BS 4 -> 8 (constraint)', {'sensing.sinr_bs_min': 8.0}),
]


def main(rho: float = 0.5) -> None:
    print("| change to the optimiser's settings | Psi_E | SINR_BS | Eve P(true) | Eve P(dummy) | BS P_D |")
    print('|---|---|---|---|---|---|')
    for label, overrides in SETTINGS:
        config = load_config(overrides=overrides)
        design = optimize(config, 'proposed', rho, opts=OptimizerOptions(workers=2))
        p = monte_carlo(design, config).probabilities()
        m = design.metrics
        print(
            f'| {label} | {m["psi_eve"]:.2f} | {m["sinr_bs_true"]:.2f} | {p["p_eve_true"]:.3f} | '
            f'{p["p_eve_dummy"]:.3f} | {p["p_bs_detect"]:.3f} |',
            flush=True,
        )


if __name__ == '__main__':
    main()

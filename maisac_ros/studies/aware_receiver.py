"""The trajectory-aware BS receiver against the paper's matched one (docs/aware_receiver.md).

Two questions, on the designs `maisac reproduce all` writes:

1. *Same designs, other receiver*: every scheme at rho = 0.5 and the proposed design over the rho
   sweep, evaluated by the same seeded Monte Carlo under ``sensing.bs_receiver: matched`` and
   ``aware``. The draws do not depend on the BS's processing, so Eve's outcomes are the same
   trials in both columns (a paired comparison) and only the BS's numbers move.
2. *Designed with the aware receiver*: the designs of ``maisac --set sensing.bs_receiver=aware
   reproduce all`` (the optimiser's BS constraint and terms use the aware map) against those of
   the default run, at the same constraints: how much further the Eve terms go.

`receiver_comparison` and `design_comparison` return records; `markdown_tables` formats them.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from maisac_ros.config import BS_RECEIVERS, Config, config_from_dict
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.design import SCHEMES, Design, design_report
from maisac_ros.simulation.monte_carlo import PROBABILITIES, monte_carlo
from maisac_ros.storage.design_file import load_design
from maisac_ros.studies.reproduce import FIG2_RHO, design_path

__all__ = [
    'design_comparison',
    'markdown_tables',
    'receiver_comparison',
    'study_designs',
    'with_bs_receiver',
]

#: What each record keeps of a design's surrogates (design_report under the record's receiver).
SURROGATE_KEYS = ('sinr_bs_true', 'xi_bs', 'pi_bs', 'theta_bs', 'psi_eve', 'delta_dom', 'delta_thr', 'delta_pk')


def with_bs_receiver(config: Config, receiver: str) -> Config:
    """The same settings with ``sensing.bs_receiver`` set (validated like a `--set`)."""
    raw = dict(config.raw)
    raw['sensing'] = {**raw['sensing'], 'bs_receiver': receiver}
    return config_from_dict(raw)


def study_designs(config: Config, out: str | Path) -> list[tuple[str, float]]:
    """(scheme, rho) of the study: every scheme at rho = 0.5, the proposed design at every rho."""
    rhos = sorted(set(config.optimizer.rho_list) | {FIG2_RHO})
    keys = [(s, FIG2_RHO) for s in SCHEMES] + [('proposed', r) for r in rhos if not np.isclose(r, FIG2_RHO)]
    missing = [str(design_path(Path(out), s, r)) for s, r in keys if not design_path(Path(out), s, r).is_file()]
    if missing:
        raise MaisacInputError('designs', f'the files of `maisac reproduce all --out {out}`', f'missing {missing[0]}')
    return keys


def _record(design: Design, config: Config, trials: int | None, seed: int | None) -> dict:
    metrics = design_report(design, config)
    p = monte_carlo(design, config, trials_per_point=trials, seed=seed).probabilities()
    rec: dict = {k: float(metrics[k]) for k in SURROGATE_KEYS}
    for key in PROBABILITIES:  # each with its standard error
        rec[key], rec[key + '_se'] = p[key], p[key + '_se']
    rec['trials'] = p['trials']
    rec['feasible'] = bool(metrics['feasible'])
    return rec


def receiver_comparison(
    config: Config,
    out: str | Path,
    trials: int | None = None,
    seed: int | None = None,
    quiet: bool = False,
) -> list[dict]:
    """Question 1: the designs in `out` under each BS receiver.

    One record per (scheme, rho, receiver): the design's surrogates and Monte-Carlo probabilities
    (same seed for both receivers: the same trials).
    """
    configs = {r: with_bs_receiver(config, r) for r in BS_RECEIVERS}
    records = []
    keys = study_designs(config, out)
    for scheme, rho in tqdm(keys, desc='matched vs aware', unit='design', disable=quiet):
        design = load_design(design_path(Path(out), scheme, rho), config)
        for receiver, cfg in configs.items():
            records.append({'scheme': scheme, 'rho': rho, 'receiver': receiver, **_record(design, cfg, trials, seed)})
    return records


def design_comparison(
    config: Config,
    matched_out: str | Path,
    aware_out: str | Path,
    trials: int | None = None,
    seed: int | None = None,
    quiet: bool = False,
) -> list[dict]:
    """Question 2: designs made for each receiver, each evaluated under the receiver it was made for.

    `matched_out` / `aware_out` hold `reproduce all` runs under ``sensing.bs_receiver: matched`` /
    ``aware`` (otherwise the same settings). One record per (scheme, rho, designed_for).
    """
    records = []
    for receiver, out in (('matched', matched_out), ('aware', aware_out)):
        cfg = with_bs_receiver(config, receiver)
        keys = study_designs(cfg, out)
        for scheme, rho in tqdm(keys, desc=f'designed for {receiver}', unit='design', disable=quiet):
            design = load_design(design_path(Path(out), scheme, rho), cfg)
            if design.config_sha256 != cfg.sha256:
                raise MaisacInputError(
                    f'designs in {out}', f'made with sensing.bs_receiver: {receiver}', design.config_sha256[:12]
                )
            records.append(
                {'scheme': scheme, 'rho': rho, 'designed_for': receiver, **_record(design, cfg, trials, seed)}
            )
    return records


def _pm(rec: dict, key: str) -> str:
    return f'{rec[key]:.3f} ± {rec[key + "_se"]:.3f}'


def _order(records: Iterable[dict]) -> list[dict]:
    """Every scheme at rho = 0.5 first (b1, b2, b3, proposed), then the proposed design by rho;
    matched before aware."""
    schemes = ('b1', 'b2', 'b3', 'proposed')

    def key(r: dict) -> tuple:
        receiver = r['receiver'] if 'receiver' in r else r['designed_for']
        return (not np.isclose(r['rho'], FIG2_RHO), r['rho'], schemes.index(r['scheme']), BS_RECEIVERS.index(receiver))

    return sorted(records, key=key)


def markdown_tables(same_designs: list[dict], designed: list[dict]) -> str:
    """The study's two tables as Markdown."""
    out = [
        '### Same designs, two BS receivers',
        '',
        '| scheme | rho | BS P_D matched | BS P_D aware | P(BS strongest = true) matched | ... aware | '
        'SINR_BS matched / aware | Xi_BS matched / aware | Theta_BS matched / aware | Eve P(true) | Eve P(dummy) |',
        '|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    by = {(r['scheme'], r['rho'], r['receiver']): r for r in same_designs}
    for m in _order(r for r in same_designs if r['receiver'] == 'matched'):
        a = by[(m['scheme'], m['rho'], 'aware')]
        assert (a['p_eve_true'], a['p_eve_dummy']) == (m['p_eve_true'], m['p_eve_dummy'])  # the same trials
        out.append(
            f'| {m["scheme"]} | {m["rho"]:.1f} | {_pm(m, "p_bs_detect")} | {_pm(a, "p_bs_detect")} | '
            f'{_pm(m, "p_bs_strongest_true")} | {_pm(a, "p_bs_strongest_true")} | '
            f'{m["sinr_bs_true"]:.2f} / {a["sinr_bs_true"]:.2f} | {m["xi_bs"]:.2f} / {a["xi_bs"]:.2f} | '
            f'{m["theta_bs"]:.2f} / {a["theta_bs"]:.2f} | {_pm(m, "p_eve_true")} | {_pm(m, "p_eve_dummy")} |'
        )
    out += [
        '',
        '### Designed for the matched vs for the aware receiver (each evaluated with its own receiver)',
        '',
        '| scheme | rho | designed for | Psi_E | Delta_dom | Delta_thr | Delta_pk | Eve P(true) | Eve P(dummy) | '
        'BS P_D | P(BS strongest = true) | SINR_BS | feasible |',
        '|---|---|---|---|---|---|---|---|---|---|---|---|---|',
    ]
    for r in _order(designed):
        out.append(
            f'| {r["scheme"]} | {r["rho"]:.1f} | {r["designed_for"]} | {r["psi_eve"]:.2f} | {r["delta_dom"]:.3f} | '
            f'{r["delta_thr"]:.2f} | {r["delta_pk"]:.3f} | {_pm(r, "p_eve_true")} | {_pm(r, "p_eve_dummy")} | '
            f'{_pm(r, "p_bs_detect")} | {_pm(r, "p_bs_strongest_true")} | {r["sinr_bs_true"]:.2f} | '
            f'{"yes" if r["feasible"] else "NO"} |'
        )
    return '\n'.join(out) + '\n'

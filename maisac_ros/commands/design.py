"""`maisac init-design | evaluate | plot-maps`: make, score and draw design files."""

from __future__ import annotations

import argparse

import numpy as np

from maisac_ros.commands.options import (
    config_from_args,
    existing_file,
    image_file,
    output_file,
    positive_int,
    rho_value,
    seed_int,
    shown,
    warn,
)
from maisac_ros.config import Config
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.design import (
    Design,
    analyse,
    design_matches,
    design_mismatch,
    design_report,
    initial_design,
)
from maisac_ros.simulation.monte_carlo import monte_carlo
from maisac_ros.storage.atomic import write_json_atomic
from maisac_ros.storage.design_file import load_design, save_design
from maisac_ros.storage.host_facts import host_facts
from maisac_ros.viz.figures import plot_map_panels


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('init-design', help='seeded static random feasible layout + matched W (benchmark 1)')
    p.add_argument('--rho', type=rho_value, required=True, help='area ratio A_r / A_t, in (0, 100]')
    p.add_argument('--seed', type=seed_int, default=None, help='layout seed (default: optimizer.seed)')
    p.add_argument('-o', '--output', type=output_file('.npz'), required=True, metavar='D.npz')
    p.set_defaults(func=cmd_init_design)

    p = sub.add_parser('evaluate', help='surrogates, constraints and (with --trials) Monte-Carlo detection')
    p.add_argument('design', type=existing_file, metavar='D.npz')
    p.add_argument('--trials', type=positive_int, default=None, help='noise realisations per Eve grid point')
    p.add_argument(
        '--seed', type=seed_int, default=None, help='Monte-Carlo seed, with --trials (default: evaluation.seed)'
    )
    p.add_argument('--json', type=output_file('.json'), metavar='OUT.json', help='write the full report as JSON')
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser('plot-maps', help='BS and Eve (worst-case grid point) DD maps in dB to a PNG')
    p.add_argument('design', type=existing_file, metavar='D.npz')
    p.add_argument(
        '-o', '--output', type=image_file, required=True, metavar='maps.png', help='.png, .pdf, .svg, ... (matplotlib)'
    )
    p.set_defaults(func=cmd_plot_maps)


def cmd_init_design(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    seed = config.optimizer.seed if args.seed is None else args.seed
    design = initial_design(config, args.rho, seed)
    save_design(args.output, design)
    m = design.metrics
    print(
        f'wrote {shown(args.output)}: scheme b1, rho={args.rho:g}, seed={seed}, '
        f'SINR_BS={m["sinr_bs_true"]:.3f}, Psi_E={m["psi_eve"]:.3f}, feasible={m["feasible"]}'
    )
    return 0


def evaluation_report(design: Design, config: Config, trials: int | None = None, seed: int | None = None) -> dict:
    """The `evaluate` JSON: expected maps, surrogates, violations, optional Monte-Carlo probabilities."""
    kernel = DDKernel.build(design.code, config.scenario)
    a = analyse(design.w, design.p_tx, design.p_rx, config, kernel)
    metrics = design_report(design, config)
    report = {
        'scheme': design.scheme,
        'rho': design.rho,
        'seed': design.seed,
        'config_sha256': design.config_sha256,
        'config_matches': design.config_sha256 == config.sha256,  # every setting, the optimiser's too
        'problem_sha256': design.problem_sha256,
        'problem_matches': design_matches(design, config),  # what the design means (docs/model.md §8)
        'host': host_facts(),  # the facts that change the last digits (storage.host_facts)
        'design_host': design.metrics.get('host', ''),  # the fingerprint of the host that computed the design
        'delays': config.scenario.delay_bins.tolist(),
        'dopplers_hz': config.scenario.doppler_bins_hz.tolist(),
        'expected_map_bs': a.bs_map.tolist(),
        'expected_map_eve': a.eve_maps.tolist(),
        **{
            k: metrics[k]
            for k in (
                'sinr_bs_true',
                'sinr_eve_true',
                'sinr_eve_dummy',
                'psi_eve',
                'delta_dom',
                'delta_thr',
                'delta_pk',
                'xi_bs',
                'pi_bs',
                'theta_bs',
                'sinr_dl',
                'violations',
                'feasible',
                'power',
            )
        },
        'min_sinr_dl': float(np.min(a.surrogates.sinr_dl)),
    }
    if trials is not None:
        if trials < 1:
            raise MaisacInputError('--trials', 'an integer >= 1', trials)
        # the Monte-Carlo Eve is sensing.eve_reference's; the surrogates above are the paper's
        report['eve_reference'] = config.sensing.eve_reference
        mc = monte_carlo(design, config, trials_per_point=trials, seed=seed)
        report.update(mc.probabilities())
        report['per_point'] = mc.per_point()
        world = config.world
        if not world.ideal or world.eve_positions.kind != 'grid':  # the paper's world: the report as before
            report['world'] = world.to_json()
            if mc.world_violations is not None:
                report['world_violations'] = mc.world_violations
    return report


def cmd_evaluate(args: argparse.Namespace) -> int:
    if args.seed is not None and args.trials is None:
        raise MaisacInputError('--seed', 'given with --trials (it seeds the Monte Carlo)', args.seed)
    config = config_from_args(args)
    design = load_design(args.design, config)
    if not design_matches(design, config):
        warn('evaluate', config_mismatch(args.design, design, config) + '; evaluating it under the loaded config')
    r = evaluation_report(design, config, args.trials, args.seed)
    n_bad = {k: len(v) for k, v in r['violations'].items() if v}
    print(
        f'design {shown(args.design)}: scheme {r["scheme"]}, rho={r["rho"]:g}, seed={r["seed"]}'
        + ('' if r['problem_matches'] else '  (made with a different config)')
    )
    print(
        f'  SINR_BS (true bin)   {r["sinr_bs_true"]:9.4f}   (>= {config.sensing.sinr_bs_min:g}; '
        f'{config.sensing.bs_receiver} BS receiver)'
    )
    print(f'  min SINR_DL          {r["min_sinr_dl"]:9.4f}   (>= {np.min(config.sensing.sinr_dl_min):g})')
    print(f'  ||W||^2 + P_sen      {r["power"]:9.4f}   (<= {config.scenario.p_max:g})')
    print(f'  Psi_E (worst margin) {r["psi_eve"]:9.4f}')
    print(f'  Delta dom/thr/pk     {r["delta_dom"]:.4f} / {r["delta_thr"]:.4f} / {r["delta_pk"]:.4f}')
    print(f'  Xi/Pi/Theta (BS)     {r["xi_bs"]:.4f} / {r["pi_bs"]:.4f} / {r["theta_bs"]:.4f}')
    print(
        '  constraints          '
        + ('all satisfied' if not n_bad else 'VIOLATED ' + ', '.join(f'{k}: {v}' for k, v in n_bad.items()))
    )
    if args.trials is not None:
        if 'world' in r:
            print(f'  world                {config.world.describe()}')
            if 'world_violations' in r:
                v = r['world_violations']
                print(
                    '  world positions      '
                    + ', '.join(f'({k}) {v[k]}/{n}' for k, n in v['checked'].items())
                    + ' break'
                )
        print(
            f'  Monte Carlo ({r["trials"]} trials = {args.trials} x {config.scenario.n_eve} Eve grid points'
            f'{EVE_LABELS[r["eve_reference"]]}): '
            f'Eve P(true)={r["p_eve_true"]:.3f}±{r["p_eve_true_se"]:.3f} '
            f'P(dummy)={r["p_eve_dummy"]:.3f}±{r["p_eve_dummy_se"]:.3f} P(other)={r["p_eve_other"]:.3f} '
            f'P(none)={r["p_eve_none"]:.3f}; BS P_D={r["p_bs_detect"]:.3f}±{r["p_bs_detect_se"]:.3f}'
        )
    if args.json:
        write_json_atomic(args.json, r)
        print(f'  wrote {shown(args.json)}')
    return 0


def config_mismatch(path, design: Design, config: Config) -> str:
    """The warning/error text of a design made for another problem than the loaded config's."""
    return design_mismatch(f'design {shown(path)}', design, config)


# how `evaluate` names the Monte-Carlo Eve (the paper's needs no label)
EVE_LABELS = {'code': '', 'direct': ', reference-channel Eve'}


def worst_eve_point(design: Design, config: Config) -> int:
    """Grid index where SINR_dum - SINR_true is smallest (the one that sets Psi_E)."""
    m = design_report(design, config)
    return int(np.argmin(np.asarray(m['sinr_eve_dummy']) - np.asarray(m['sinr_eve_true'])))


def cmd_plot_maps(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    design = load_design(args.design, config)
    if not design_matches(design, config):
        warn('plot-maps', config_mismatch(args.design, design, config) + '; its maps under the loaded config')
    kernel = DDKernel.build(design.code, config.scenario)
    a = analyse(design.w, design.p_tx, design.p_rx, config, kernel)
    r = worst_eve_point(design, config)
    p = config.scenario.eve_grid_m[r]
    plot_map_panels(
        [a.bs_map, a.eve_maps[r]],
        ['BS', f'Eve at ({p[0]:.2f}, {p[1]:.2f}) m (worst case)'],
        config.scenario,
        args.output,
        suptitle=f'{design.scheme}, rho={design.rho:g}: expected noise-free DD maps',
    )
    print(f'wrote {shown(args.output)}')
    return 0

"""Stage-wise alternating optimisation of the paper's §IV (docs/model.md §7) and the benchmark schemes.

The design alternates a beam block (W = B(P) C, Powell over the stacked real/imaginary parts
of C) and a position block (feasible +-x/+-y single-antenna moves with step halving). Stages
differ in objective and accept rule:

* MWS: Psi_E + lambda_BS,MWS log(1 + SINR_BS) - mu_DL V_DL, soft (penalised) constraints,
  R random starts, the best kept;
* HC: Psi_E; EDD: Psi_E + lambda_dom Delta_dom + lambda_thr Delta_thr + lambda_pk Delta_pk
  - 0.02 (true-bin crossing); BCP: lambda_wc Psi_E + lambda_BS,dom Xi - lambda_BS,peak Pi
  + lambda_BS,thr Theta with the EDD levels preserved.  From HC on a candidate is accepted only
  if it meets the BS and DL constraints (feasibility first when the start is infeasible).

Inside every search the soft penalties mu_BS V_BS + mu_DL V_DL steer Powell toward feasibility.
Every candidate position satisfies (1a)-(1e) by construction; ||W||^2 <= P_max - P_sen by
rescaling.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from maisac_ros.config import Config
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.design import Design, design_report, initial_design
from maisac_ros.optim.beam import beam_update
from maisac_ros.optim.evaluator import Evaluator, single_threaded_blas
from maisac_ros.optim.gradient_method import Point, optimize_gradient
from maisac_ros.optim.positions import position_update
from maisac_ros.optim.robust import evaluator_for, robust_report
from maisac_ros.optim.stages import (
    SCHEME_STAGES,
    StageSpec,
    State,
    better,
    make_state,
    preserve_floors,
    rescore,
    stage_spec,
)

ProgressFn = Callable[[str, int, float], None]


# ----------------------------------------------------------------------------- stages and schemes
@dataclass(frozen=True)
class OptimizerOptions:
    max_sweeps: int = 8  # position sweeps per AO iteration (N_sw)
    move_positions: bool = True  # False: W only (benchmark 3)
    # how a sweep's candidates are scored: 'incremental' (batched, only the moved pulse's
    # contribution recomputed), 'batched' (batched full recomputation) or 'loop' (one candidate
    # at a time, full recomputation) - the same numbers, for benchmarks
    evaluation: str = 'incremental'
    workers: int = 1  # processes for the R independent warm starts


@dataclass
class RunLog:
    history: list = field(default_factory=list)
    evaluations: int = 0
    started: float = field(default_factory=time.perf_counter)


def run_stage(
    ev: Evaluator,
    spec: StageSpec,
    state: State,
    iterations: int,
    rng: np.random.Generator,
    opts: OptimizerOptions,
    runlog: RunLog,
    progress: ProgressFn | None,
    start: int = 0,
) -> State:
    """AO iterations of one stage until the budget or a relative improvement < convergence_rtol."""
    state = rescore(ev, spec, state)
    rtol = ev.config.optimizer.convergence_rtol
    for it in range(iterations):
        before = state.search
        before_feasible = state.violation <= 0
        state, n = beam_update(ev, spec, state, rng)
        runlog.evaluations += n
        if opts.move_positions:
            state, n = position_update(ev, spec, state, opts.max_sweeps, how=opts.evaluation)
            runlog.evaluations += n
        s = state.surrogates
        runlog.history.append(
            {
                'stage': spec.name,
                'start': start,
                'iteration': it + 1,
                'objective': state.phi,
                'search': state.search,
                'feasible': bool(state.violation <= 0),
                'psi_eve': float(s.psi_eve),
                'sinr_bs': float(s.sinr_bs_true),
                'min_sinr_dl': float(np.min(s.sinr_dl)),
                'evaluations': runlog.evaluations,
                'seconds': time.perf_counter() - runlog.started,
            }
        )
        if progress:
            progress(spec.name, it + 1, state.phi)
        converged = before_feasible == (state.violation <= 0) and state.search - before < rtol * max(abs(before), 1e-12)
        if converged:
            break
    return state


def _warm_start(job: tuple, progress: ProgressFn | None = None) -> tuple[State, list, int]:
    """One MWS start (its own seeded stream, so the result does not depend on how starts are run)."""
    config, stage, rho, seed, start, design, opts = job
    with single_threaded_blas():
        ev = evaluator_for(config, design.code, rho)
        spec = stage_spec(stage)
        runlog = RunLog()
        state = make_state(ev, spec, design.w, design.p_tx, design.p_rx)
        state = run_stage(
            ev,
            spec,
            state,
            config.optimizer.stage_iterations['mws'],
            np.random.default_rng([seed, 7919, start]),
            opts,
            runlog,
            progress,
            start=start,
        )
    return state, runlog.history, runlog.evaluations


def optimize(
    config: Config,
    scheme: str,
    rho: float,
    seed: int | None = None,
    progress: ProgressFn | None = None,
    opts: OptimizerOptions | None = None,
    init: Design | None = None,
) -> Design:
    """Design for a scheme (proposed | b1 | b2 | b3) at area ratio rho (docs/model.md §7).

    All schemes start from the same seeded initialisation (`initial_design(config, rho, seed)`),
    which is benchmark 1 as is. Returns the design with every surrogate, its constraint status
    and the optimisation history in `metrics`.
    """
    if scheme not in SCHEME_STAGES:
        raise MaisacInputError('scheme', 'one of ' + '|'.join(SCHEME_STAGES), scheme)
    with single_threaded_blas():
        return _optimize(config, scheme, rho, seed, progress, opts, init)


def _optimize(
    config: Config,
    scheme: str,
    rho: float,
    seed: int | None,
    progress: ProgressFn | None,
    opts: OptimizerOptions | None,
    init: Design | None,
) -> Design:
    opt = config.optimizer
    seed = opt.seed if seed is None else int(seed)
    opts = opts or OptimizerOptions()
    init = init if init is not None else initial_design(config, rho, seed)
    runlog = RunLog()
    if scheme == 'b1':
        return replace(init, scheme='b1')
    if opt.method == 'gradient':
        point, runlog.history, runlog.evaluations = optimize_gradient(
            config, scheme, rho, init, _starts(config, scheme, rho, seed, init), progress
        )
        return _finish(config, scheme, rho, seed, init, point, runlog)
    rng = np.random.default_rng([seed, 7919])  # stages after the warm starts
    ev = evaluator_for(config, init.code, rho)  # the sampled worlds' with optimizer.robust
    iters = opt.stage_iterations
    if scheme == 'b3':
        spec = stage_spec('b3')
        state = make_state(ev, spec, init.w, init.p_tx, init.p_rx)
        state = run_stage(
            ev,
            spec,
            state,
            iters['hc'] + iters['edd'] + iters['bcp'],
            rng,
            replace(opts, move_positions=False),
            runlog,
            progress,
        )
    else:
        first = 'mws' if scheme == 'proposed' else 'b2_mws'
        starts = _starts(config, scheme, rho, seed, init)
        jobs = [(config, first, rho, seed, r, d, opts) for r, d in enumerate(starts)]
        if opts.workers > 1 and len(starts) > 1:
            # the R starts are independent: run them side by side, report their progress as they end
            ctx = multiprocessing.get_context('fork')
            with ProcessPoolExecutor(max_workers=min(opts.workers, len(starts)), mp_context=ctx) as pool:
                results = list(pool.map(_warm_start, jobs))
        else:
            results = [_warm_start(job, progress) for job in jobs]
        best = None
        for state, history, evaluations in results:
            if opts.workers > 1 and progress:
                for h in history:
                    progress(h['stage'], h['iteration'], h['objective'])
            runlog.history.extend(history)
            runlog.evaluations += evaluations
            if best is None or better(state.search, state.violation, best.search, best.violation):
                best = state
        assert best is not None  # R >= 1 starts
        state = best
        if scheme == 'b2':
            state = run_stage(
                ev, stage_spec('b2'), state, iters['hc'] + iters['edd'] + iters['bcp'], rng, opts, runlog, progress
            )
        else:
            state = run_stage(ev, stage_spec('hc'), state, iters['hc'], rng, opts, runlog, progress)
            state = run_stage(ev, stage_spec('edd'), state, iters['edd'], rng, opts, runlog, progress)
            floors = preserve_floors(state.surrogates, config)
            state = run_stage(ev, stage_spec('bcp', floors), state, iters['bcp'], rng, opts, runlog, progress)
    return _finish(config, scheme, rho, seed, init, state, runlog)


def ao_iterations(config: Config, scheme: str) -> int:
    """The most AO iterations (progress callbacks) a full design of ``scheme`` makes with the
    paper's method (a stage stops early when it converges): R starts of MWS, then HC, EDD and BCP
    (B2: its own stage with their budget; B3: W only, no MWS); B1: none."""
    if scheme == 'b1':
        return 0
    it = config.optimizer.stage_iterations
    later = it['hc'] + it['edd'] + it['bcp']
    return later if scheme == 'b3' else config.optimizer.random_starts * it['mws'] + later


def _starts(config: Config, scheme: str, rho: float, seed: int, init: Design) -> list[Design]:
    """The R warm starts of MWS (B2's soft stage): the shared initialisation and R - 1 seeded layouts."""
    if scheme == 'b3':
        return [init]
    seeds = np.random.default_rng([seed, 104729]).integers(0, 2**31, config.optimizer.random_starts - 1)
    return [init] + [initial_design(config, rho, int(s)) for s in seeds]


def _finish(
    config: Config, scheme: str, rho: float, seed: int, init: Design, state: State | Point, runlog: RunLog
) -> Design:
    """The design of the final state (either method's: w, p_tx, p_rx) with its report and history."""
    design = Design(
        w=state.w,
        p_tx=state.p_tx,
        p_rx=state.p_rx,
        code=init.code,
        rho=float(rho),
        scheme=scheme,
        seed=seed,
        config_sha256=config.sha256,
        problem_sha256=config.problem_sha256,
    )
    metrics = design_report(design, config)
    metrics['history'] = runlog.history
    metrics['evaluations'] = runlog.evaluations
    metrics['method'] = config.optimizer.method
    metrics['seconds'] = time.perf_counter() - runlog.started
    if config.optimizer.robust is not None:  # what it reaches in the worlds it was made against
        metrics['robust'] = robust_report(design, config)
    return design.with_metrics(metrics)

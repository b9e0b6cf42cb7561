"""Stage-wise alternating optimisation of the paper's §IV (SPEC §7) and the benchmark schemes.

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
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
from scipy.optimize import minimize

from . import channels as ch
from .config import Config
from .design import Design, design_report, initial_design
from .errors import MaisacInputError
from .metrics import Surrogates
from .objective import RX, TX, Evaluator, Moves, single_threaded_blas
from .signals import PulseChannels

__all__ = ['StageSpec', 'stage_spec', 'optimize', 'beamspace', 'OptimizerOptions', 'SCHEME_STAGES']

ProgressFn = Callable[[str, int, float], None]
PRESERVED = (('margin', 'psi_eve'), ('dominance', 'delta_dom'), ('threshold', 'delta_thr'), ('peak', 'delta_pk'))


@dataclass(frozen=True)
class StageSpec:
    name: str
    hard: bool                                 # accept only BS/DL-feasible candidates
    preserve_floor: dict | None = None         # surrogate name -> floor (BCP)
    soft_dl_in_objective: bool = False         # MWS: mu_DL V_DL is part of Phi itself


def stage_objective(name: str, s: Surrogates, config: Config) -> np.ndarray:
    """Phi_s of the paper (and B2's BS-only objective), vectorised over the batch."""
    w = config.optimizer.weights
    if name == 'mws':
        return s.psi_eve + w['lambda_bs_mws'] * np.log1p(s.sinr_bs_true) - config.optimizer.mu_dl * s.v_dl
    if name == 'hc':
        return s.psi_eve
    if name in ('edd', 'b3'):
        return (s.psi_eve + w['lambda_e_dom'] * s.delta_dom + w['lambda_e_thr'] * s.delta_thr
                + w['lambda_e_pk'] * s.delta_pk - w['true_bin_penalty'] * s.true_crossing)
    if name == 'bcp':
        return (w['lambda_wc'] * s.psi_eve + w['lambda_bs_dom'] * s.xi_bs - w['lambda_bs_peak'] * s.pi_bs
                + w['lambda_bs_thr'] * s.theta_bs)
    if name in ('b2_mws', 'b2'):
        return (np.log1p(s.sinr_bs_true) + w['lambda_bs_dom'] * s.xi_bs - w['lambda_bs_peak'] * s.pi_bs
                + w['lambda_bs_thr'] * s.theta_bs)
    raise ValueError(f'unknown stage {name}')


def stage_spec(name: str, preserve_floor: dict | None = None) -> StageSpec:
    soft = name in ('mws', 'b2_mws')
    return StageSpec(name, hard=not soft, preserve_floor=preserve_floor, soft_dl_in_objective=name == 'mws')


def score(spec: StageSpec, s: Surrogates, config: Config) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(phi, search value, violation) for a batch. search = phi - soft penalties; hard stages also
    return the constraint violation that their accept rule tests (0 = feasible)."""
    opt = config.optimizer
    phi = stage_objective(spec.name, s, config)
    penalty = opt.mu_bs * s.v_bs + (0.0 if spec.soft_dl_in_objective else opt.mu_dl * s.v_dl)
    violation = np.zeros_like(phi)
    if spec.hard:
        violation = s.v_bs + s.v_dl
    if spec.preserve_floor:
        short = sum(np.maximum(floor - getattr(s, key), 0.0) for key, floor in spec.preserve_floor.items())
        violation = violation + short
        penalty = penalty + opt.mu_bs * short
    return phi, phi - penalty, violation


def better(search_c: np.ndarray, viol_c: np.ndarray, search_0: float, viol_0: float) -> np.ndarray:
    """Accept rule: feasibility first, then a strictly larger search value (1e-12 relative)."""
    feas_c, feas_0 = viol_c <= 0, viol_0 <= 0
    gain = search_c > search_0 + 1e-12 * max(abs(search_0), 1e-12)
    return np.where(feas_0, feas_c & gain, feas_c | (viol_c < viol_0 * (1 - 1e-12)))


def rank_key(search: np.ndarray, viol: np.ndarray) -> np.ndarray:
    """A sortable scalar consistent with `better`: feasible ones by value, then by -violation."""
    return np.where(viol <= 0, search, -1e18 - viol)


@dataclass
class State:
    w: np.ndarray
    p_tx: np.ndarray
    p_rx: np.ndarray
    pc: PulseChannels
    surrogates: Surrogates
    phi: float
    search: float
    violation: float


def make_state(ev: Evaluator, spec: StageSpec, w, p_tx, p_rx, pc=None) -> State:
    pc = ev.channels(p_tx, p_rx) if pc is None else pc
    sur = ev.surrogates(pc, w)
    phi, search, viol = score(spec, sur, ev.config)
    return State(w, p_tx, p_rx, pc, sur, float(phi), float(search), float(viol))


def rescore(ev: Evaluator, spec: StageSpec, state: State) -> State:
    phi, search, viol = score(spec, state.surrogates, ev.config)
    return replace(state, phi=float(phi), search=float(search), violation=float(viol))


# ----------------------------------------------------------------------------- beam block
def beamspace(p_tx: np.ndarray, config: Config, rng: np.random.Generator) -> np.ndarray:
    """B(P): (N_tx, N_b) orthonormal basis of [a_t(theta_tar), 1/sqrt(N), h_dl,k] at the pulse-mean
    positions, completed with seeded random directions (SPEC §7)."""
    sc, n_b = config.scenario, config.optimizer.n_b
    mean_pos = p_tx.mean(axis=0)
    cols = [ch.steering(mean_pos, ch.unit_vector(sc.target_m), sc.wavelength_m),
            np.full(sc.n_tx, 1 / np.sqrt(sc.n_tx), dtype=complex)]
    cols += list(ch.dl_channels(mean_pos, sc))
    extra = n_b - len(cols)
    if extra > 0:
        cols += list(rng.standard_normal((extra, sc.n_tx)) + 1j * rng.standard_normal((extra, sc.n_tx)))
    q, _ = np.linalg.qr(np.stack(cols[:n_b], axis=1))
    return q


def _power_limit(w: np.ndarray, config: Config) -> np.ndarray:
    budget = config.scenario.p_max - config.scenario.p_sen
    power = float(np.sum(np.abs(w) ** 2))
    return w * np.sqrt(budget / power) if power > budget else w


def beam_update(ev: Evaluator, spec: StageSpec, state: State, rng: np.random.Generator) -> tuple[State, int]:
    """Powell over C (W = B C); returns the best accepted iterate and the evaluation count."""
    config = ev.config
    sc = config.scenario
    basis = beamspace(state.p_tx, config, rng)
    k = sc.k_dl
    c0 = basis.conj().T @ state.w
    x0 = np.concatenate([c0.real.ravel(), c0.imag.ravel()])
    best = state
    n_eval = 0

    def to_w(x: np.ndarray) -> np.ndarray:
        half = x.size // 2
        c = (x[:half] + 1j * x[half:]).reshape(basis.shape[1], k)
        return _power_limit(basis @ c, config)

    def f(x: np.ndarray) -> float:
        nonlocal best, n_eval
        n_eval += 1
        w = to_w(x)
        sur = ev.surrogates(state.pc, w)
        phi, search, viol = score(spec, sur, config)
        if better(search, viol, best.search, best.violation):
            best = State(w, state.p_tx, state.p_rx, state.pc, sur, float(phi), float(search), float(viol))
        return -float(search)

    # the paper's 60 Powell iterations per update; xtol = 1e-3 on C (|C| ~ 0.1-1) is 10x scipy's
    # default: as good a design at ~15 % fewer evaluations (measured at rho = 0.5)
    minimize(f, x0, method='Powell', options={'maxiter': config.optimizer.powell_maxiter, 'xtol': 1e-3})
    return best, n_eval


# ----------------------------------------------------------------------------- position block
def all_moves(state: State, step_m: float, arrays: tuple[int, ...] = (TX, RX)) -> Moves:
    """Every +-x/+-y move of every antenna at every pulse: 4 L (N_tx + N_rx) candidates."""
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], float) * step_m
    parts = []
    for array, traj in ((TX, state.p_tx), (RX, state.p_rx)):
        if array not in arrays:
            continue
        L, n = traj.shape[:2]
        l_idx, n_idx, d_idx = np.meshgrid(np.arange(L), np.arange(n), np.arange(4), indexing='ij')
        l_idx, n_idx, d_idx = l_idx.ravel(), n_idx.ravel(), d_idx.ravel()
        parts.append(Moves(np.full(l_idx.size, array), n_idx, l_idx, traj[l_idx, n_idx] + dirs[d_idx]))
    return Moves(*(np.concatenate([getattr(p, f) for p in parts]) for f in ('array', 'antenna', 'pulse', 'position')))


def _apply(ev: Evaluator, spec: StageSpec, state: State, moves: Moves, i: int, sur: Surrogates) -> State:
    p_tx, p_rx = moves.apply(i, state.p_tx, state.p_rx)
    pc = ev.channels(p_tx, p_rx)
    chosen = sur.take(i)
    phi, search, viol = score(spec, chosen, ev.config)
    return State(state.w, p_tx, p_rx, pc, chosen, float(phi), float(search), float(viol))


def position_update(ev: Evaluator, spec: StageSpec, state: State, max_sweeps: int,
                    chunk: int = 32, max_chunks: int = 6, how: str = 'incremental') -> tuple[State, int]:
    """Feasible coordinate search over the trajectories with step halving (6 mm -> 1 mm).

    One sweep evaluates all 4 L (N_tx + N_rx) moves of the current step as one batch from the
    current design, then walks the improving ones best first: each chunk is re-checked for
    feasibility and re-evaluated on the current (already moved) design, and its best improving
    move is kept. A sweep that keeps nothing halves the step; the block ends below the minimum
    step or after `max_sweeps` sweeps.
    """
    opt = ev.config.optimizer
    step = opt.step_m
    n_eval = 0
    for _ in range(max_sweeps):
        moves = all_moves(state, step)
        moves = moves.take(ev.move_feasible(state.p_tx, state.p_rx, moves))
        kept = 0
        if len(moves):
            a = score_moves(ev, state, moves, how)
            n_eval += len(moves)
            _, search, viol = score(spec, a, ev.config)
            good = np.flatnonzero(better(search, viol, state.search, state.violation))
            order = good[np.argsort(-rank_key(search[good], viol[good]), kind='stable')]
            if order.size:
                state = _apply(ev, spec, state, moves, int(order[0]), a)
                kept += 1
            rest = order[1:]
            for c in range(max_chunks):
                cand = moves.take(rest[c * chunk:(c + 1) * chunk])
                if not len(cand):
                    break
                cand = cand.take(ev.move_feasible(state.p_tx, state.p_rx, cand))
                if not len(cand):
                    continue
                a = score_moves(ev, state, cand, how)
                n_eval += len(cand)
                _, search, viol = score(spec, a, ev.config)
                ok = np.flatnonzero(better(search, viol, state.search, state.violation))
                if not ok.size:
                    break
                best = int(ok[np.argmax(rank_key(search[ok], viol[ok]))])
                state = _apply(ev, spec, state, cand, best, a)
                kept += 1
        if kept == 0:
            if step <= opt.min_step_m * (1 + 1e-9):
                break
            step = max(step / 2, opt.min_step_m)
    return state, n_eval


# ----------------------------------------------------------------------------- stages and schemes
@dataclass(frozen=True)
class OptimizerOptions:
    max_sweeps: int = 8          # position sweeps per AO iteration (N_sw)
    move_positions: bool = True  # False: W only (benchmark 3)
    # how a sweep's candidates are scored: 'incremental' (batched, only the moved pulse's
    # contribution recomputed), 'batched' (batched full recomputation) or 'loop' (one candidate
    # at a time, full recomputation) - the same numbers, for benchmarks
    evaluation: str = 'incremental'
    workers: int = 1             # processes for the R independent warm starts


def score_moves(ev: Evaluator, state: State, moves: Moves, how: str) -> Surrogates:
    """Surrogates of each candidate move from the current design."""
    if how in ('incremental', 'batched'):
        return ev.sweep(state.pc, state.w, state.p_tx, state.p_rx, moves, incremental=how == 'incremental')
    if how != 'loop':
        raise ValueError(f'unknown evaluation mode {how}')
    out = []
    for i in range(len(moves)):
        p_tx, p_rx = moves.apply(i, state.p_tx, state.p_rx)
        out.append(ev.surrogates(ev.channels(p_tx, p_rx), state.w))
    return Surrogates.stack(out)


@dataclass
class RunLog:
    history: list = field(default_factory=list)
    evaluations: int = 0
    started: float = field(default_factory=time.perf_counter)


def run_stage(ev: Evaluator, spec: StageSpec, state: State, iterations: int, rng: np.random.Generator,
              opts: OptimizerOptions, runlog: RunLog, progress: ProgressFn | None, start: int = 0) -> State:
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
        runlog.history.append({
            'stage': spec.name, 'start': start, 'iteration': it + 1, 'objective': state.phi,
            'search': state.search, 'feasible': bool(state.violation <= 0),
            'psi_eve': float(s.psi_eve), 'sinr_bs': float(s.sinr_bs_true),
            'min_sinr_dl': float(np.min(s.sinr_dl)), 'evaluations': runlog.evaluations,
            'seconds': time.perf_counter() - runlog.started})
        if progress:
            progress(spec.name, it + 1, state.phi)
        converged = (before_feasible == (state.violation <= 0)
                     and state.search - before < rtol * max(abs(before), 1e-12))
        if converged:
            break
    return state


def _warm_start(job: tuple, progress: ProgressFn | None = None) -> tuple[State, list, int]:
    """One MWS start (its own seeded stream, so the result does not depend on how starts are run)."""
    config, stage, rho, seed, start, design, opts = job
    with single_threaded_blas():
        ev = Evaluator(config, design.code, rho)
        spec = stage_spec(stage)
        runlog = RunLog()
        state = make_state(ev, spec, design.w, design.p_tx, design.p_rx)
        state = run_stage(ev, spec, state, config.optimizer.stage_iterations['mws'],
                          np.random.default_rng([seed, 7919, start]), opts, runlog, progress, start=start)
    return state, runlog.history, runlog.evaluations


SCHEME_STAGES = {
    'proposed': ('mws', 'hc', 'edd', 'bcp'),
    'b1': (),
    'b2': ('b2_mws', 'b2'),
    'b3': ('b3',),
}


def optimize(config: Config, scheme: str, rho: float, seed: int | None = None,
             progress: ProgressFn | None = None, opts: OptimizerOptions | None = None,
             init: Design | None = None) -> Design:
    """Design for a scheme (proposed | b1 | b2 | b3) at area ratio rho (SPEC §7).

    All schemes start from the same seeded initialisation (`initial_design(config, rho, seed)`),
    which is benchmark 1 as is. Returns the design with every surrogate, its constraint status
    and the optimisation history in `metrics`.
    """
    if scheme not in SCHEME_STAGES:
        raise MaisacInputError('scheme', 'one of ' + '|'.join(SCHEME_STAGES), scheme)
    with single_threaded_blas():
        return _optimize(config, scheme, rho, seed, progress, opts, init)


def _optimize(config: Config, scheme: str, rho: float, seed: int | None, progress: ProgressFn | None,
              opts: OptimizerOptions | None, init: Design | None) -> Design:
    opt = config.optimizer
    seed = opt.seed if seed is None else int(seed)
    opts = opts or OptimizerOptions()
    init = init if init is not None else initial_design(config, rho, seed)
    runlog = RunLog()
    if scheme == 'b1':
        return replace(init, scheme='b1')
    rng = np.random.default_rng([seed, 7919])          # stages after the warm starts
    ev = Evaluator(config, init.code, rho)
    iters = opt.stage_iterations
    if scheme == 'b3':
        spec = stage_spec('b3')
        state = make_state(ev, spec, init.w, init.p_tx, init.p_rx)
        state = run_stage(ev, spec, state, iters['hc'] + iters['edd'] + iters['bcp'], rng,
                          replace(opts, move_positions=False), runlog, progress)
    else:
        first = 'mws' if scheme == 'proposed' else 'b2_mws'
        starts = [init] + [initial_design(config, rho, int(s)) for s in
                           np.random.default_rng([seed, 104729]).integers(0, 2**31, opt.random_starts - 1)]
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
        state = best
        if scheme == 'b2':
            state = run_stage(ev, stage_spec('b2'), state, iters['hc'] + iters['edd'] + iters['bcp'], rng,
                              opts, runlog, progress)
        else:
            state = run_stage(ev, stage_spec('hc'), state, iters['hc'], rng, opts, runlog, progress)
            state = run_stage(ev, stage_spec('edd'), state, iters['edd'], rng, opts, runlog, progress)
            s = state.surrogates
            floors = {}
            for key, attr in PRESERVED:
                ref = float(getattr(s, attr))
                floors[attr] = ref - (1 - opt.preserve[key]) * abs(ref)
            state = run_stage(ev, stage_spec('bcp', floors), state, iters['bcp'], rng, opts, runlog, progress)
    design = Design(w=state.w, p_tx=state.p_tx, p_rx=state.p_rx, code=init.code, rho=float(rho), scheme=scheme,
                    seed=seed, config_sha256=config.sha256)
    metrics = design_report(design, config)
    metrics['history'] = runlog.history
    metrics['evaluations'] = runlog.evaluations
    metrics['seconds'] = time.perf_counter() - runlog.started
    return design.with_metrics(metrics)

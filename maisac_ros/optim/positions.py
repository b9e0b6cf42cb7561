"""The position block of the AO: feasible +-x/+-y single-antenna moves with step halving."""

from __future__ import annotations

import numpy as np

from maisac_ros.model.surrogates import Surrogates
from maisac_ros.optim.evaluator import RX, TX, Evaluator, Moves
from maisac_ros.optim.stages import StageSpec, State, better, rank_key, score


# ----------------------------------------------------------------------------- position block
def all_moves(state: State, step_m: float, arrays: tuple[int, ...] = (TX, RX)) -> Moves:
    """Every +-x/+-y move of every antenna at every pulse: 4 L (N_tx + N_rx) candidates."""
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], float) * step_m
    parts = []
    for array, traj in ((TX, state.p_tx), (RX, state.p_rx)):
        if array not in arrays:
            continue
        L, n = traj.shape[:2]
        l_idx, n_idx, d_idx = (g.ravel() for g in np.meshgrid(np.arange(L), np.arange(n), np.arange(4), indexing='ij'))
        parts.append(Moves(np.full(l_idx.size, array), n_idx, l_idx, traj[l_idx, n_idx] + dirs[d_idx]))
    return Moves(*(np.concatenate([getattr(p, f) for p in parts]) for f in ('array', 'antenna', 'pulse', 'position')))


def _apply(ev: Evaluator, spec: StageSpec, state: State, moves: Moves, i: int, sur: Surrogates) -> State:
    p_tx, p_rx = moves.apply(i, state.p_tx, state.p_rx)
    pc = ev.channels(p_tx, p_rx)
    chosen = sur.take(i)
    phi, search, viol = score(spec, chosen, ev.config)
    return State(state.w, p_tx, p_rx, pc, chosen, float(phi), float(search), float(viol))


def position_update(
    ev: Evaluator,
    spec: StageSpec,
    state: State,
    max_sweeps: int,
    chunk: int = 32,
    max_chunks: int = 6,
    how: str = 'incremental',
) -> tuple[State, int]:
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
                cand = moves.take(rest[c * chunk : (c + 1) * chunk])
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

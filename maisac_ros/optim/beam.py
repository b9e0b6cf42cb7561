"""The beam block of the AO: W = B(P) C, Powell over the stacked real/imaginary parts of C."""

from __future__ import annotations

import math
from typing import cast

import numpy as np
from scipy.optimize import minimize

from maisac_ros.config import Config
from maisac_ros.model import channels as ch
from maisac_ros.model.surrogates import Surrogates
from maisac_ros.optim.beam_objective import BeamObjective
from maisac_ros.optim.evaluator import Evaluator
from maisac_ros.optim.stages import StageSpec, State, better, stage_scorer


# ----------------------------------------------------------------------------- beam block
def beamspace(p_tx: np.ndarray, config: Config, rng: np.random.Generator) -> np.ndarray:
    """B(P): (N_tx, N_b) orthonormal basis of [a_t(theta_tar), 1/sqrt(N), h_dl,k] at the pulse-mean
    positions, completed with seeded random directions (docs/model.md §7)."""
    sc, n_b = config.scenario, config.optimizer.n_b
    mean_pos = p_tx.mean(axis=0)
    cols = [
        ch.steering(mean_pos, ch.target_direction(sc), sc.wavelength_m),
        np.full(sc.n_tx, 1 / np.sqrt(sc.n_tx), dtype=complex),
    ]
    cols += list(ch.dl_channels(mean_pos, sc))
    extra = n_b - len(cols)
    if extra > 0:
        cols += list(rng.standard_normal((extra, sc.n_tx)) + 1j * rng.standard_normal((extra, sc.n_tx)))
    q, _ = np.linalg.qr(np.stack(cols[:n_b], axis=1))
    return q


def _power_limit(w: np.ndarray, config: Config) -> np.ndarray:
    budget = config.scenario.beam_budget
    # np.sum(np.abs(w) ** 2)'s numbers: its own reduction, without its wrapper (** 2 is np.square);
    # the square root of a float, correctly rounded like np.sqrt's
    power = float(np.add.reduce(np.square(np.abs(w)), axis=None))
    return w * math.sqrt(budget / power) if power > budget else w


def beam_update(ev: Evaluator, spec: StageSpec, state: State, rng: np.random.Generator) -> tuple[State, int]:
    """Powell over C (W = B C); returns the best accepted iterate and the evaluation count.

    The evaluation count is Powell's objective calls. Each point is scored by `BeamObjective` (the
    same numbers as `Evaluator.surrogates`, to the last bit) when it applies, or with
    ``optimizer.beam.evaluation: compiled`` by its compiled twin (`optim.beam_kernel`: the same to
    rounding), else by `Evaluator.surrogates`; a point Powell asks for again (every line search
    starts with its origin) is not recomputed - the same x gives the same value and the accept
    rule does not take it twice. The best point's full surrogates are computed once, at the end.
    """
    config = ev.config
    sc = config.scenario
    basis = beamspace(state.p_tx, config, rng)
    k = sc.k_dl
    c0 = basis.conj().T @ state.w
    x0 = np.concatenate([c0.real.ravel(), c0.imag.ravel()])
    score = stage_scorer(spec, config)
    applies = BeamObjective.applies(ev, state.pc)
    if applies and config.optimizer.beam_evaluation == 'compiled':
        from maisac_ros.optim.beam_kernel import CompiledBeamObjective  # numba: imported only when asked for

        compiled = CompiledBeamObjective(BeamObjective(ev, state.pc))

        def scored(x: np.ndarray) -> tuple[np.ndarray, tuple]:
            w, point = compiled.beam_point(x, basis, sc.beam_budget)
            return w, score(cast(Surrogates, point))  # a CompiledPoint has every field score reads

    else:
        if applies:  # a BeamPoint has every field score reads
            by_w = BeamObjective(ev, state.pc).scorer(lambda point: score(cast(Surrogates, point)))
        else:
            by_w = lambda w: score(ev.surrogates(state.pc, w))  # noqa: E731

        def scored(x: np.ndarray) -> tuple[np.ndarray, tuple]:
            half = x.size // 2
            w = _power_limit(basis @ (x[:half] + 1j * x[half:]).reshape(basis.shape[1], k), config)
            return w, by_w(w)

    best_w, best_phi, best_search, best_viol = None, state.phi, state.search, state.violation
    seen: dict[bytes, float] = {}
    n_eval = 0

    def f(x: np.ndarray) -> float:
        nonlocal best_w, best_phi, best_search, best_viol, n_eval
        n_eval += 1
        key = x.tobytes()
        if key in seen:
            return seen[key]
        w, (phi, search, viol) = scored(x)
        if better(search, viol, best_search, best_viol):
            best_w, best_phi, best_search, best_viol = w, float(phi), float(search), float(viol)
        seen[key] = -float(search)
        return seen[key]

    # the paper's 60 Powell iterations per update; xtol = 1e-3 on C (|C| ~ 0.1-1) is 10x scipy's
    # default: as good a design at ~15 % fewer evaluations (measured at rho = 0.5)
    minimize(f, x0, method='Powell', options={'maxiter': config.optimizer.powell_maxiter, 'xtol': 1e-3})
    if best_w is None:
        return state, n_eval
    sur = ev.surrogates(state.pc, best_w)
    return State(best_w, state.p_tx, state.p_rx, state.pc, sur, best_phi, best_search, best_viol), n_eval

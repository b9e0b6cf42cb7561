"""The stages of the paper's §IV: objectives Phi_s, accept rule, search state."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import cast

import numpy as np

from maisac_ros.config import AO_STAGES, Config
from maisac_ros.model.signals import PulseChannels
from maisac_ros.model.surrogates import Surrogates
from maisac_ros.optim.evaluator import Evaluator

PRESERVED = (('margin', 'psi_eve'), ('dominance', 'delta_dom'), ('threshold', 'delta_thr'), ('peak', 'delta_pk'))


@dataclass(frozen=True)
class StageSpec:
    name: str
    hard: bool  # accept only BS/DL-feasible candidates
    preserve_floor: dict | None = None  # surrogate name -> floor (BCP)
    soft_dl_in_objective: bool = False  # MWS: mu_DL V_DL is part of Phi itself


#: The terms the stage objectives combine: each a function of the surrogates.
STAGE_TERMS: dict[str, Callable[[Surrogates], np.ndarray]] = {
    'psi_eve': lambda s: s.psi_eve,
    'log1p_sinr_bs': lambda s: np.log1p(s.sinr_bs_true),
    'v_dl': lambda s: s.v_dl,
    'delta_dom': lambda s: s.delta_dom,
    'delta_thr': lambda s: s.delta_thr,
    'delta_pk': lambda s: s.delta_pk,
    'true_crossing': lambda s: s.true_crossing,
    'xi_bs': lambda s: s.xi_bs,
    'pi_bs': lambda s: s.pi_bs,
    'theta_bs': lambda s: s.theta_bs,
}


def stage_weights(name: str, config: Config) -> dict[str, float]:
    """Phi_s of the paper (and B2's BS-only objective) as weights of STAGE_TERMS: the one place
    both design methods read a stage objective from."""
    w = config.optimizer.weights
    bs_terms = {'xi_bs': w['lambda_bs_dom'], 'pi_bs': -w['lambda_bs_peak'], 'theta_bs': w['lambda_bs_thr']}
    if name == 'mws':
        return {'psi_eve': 1.0, 'log1p_sinr_bs': w['lambda_bs_mws'], 'v_dl': -config.optimizer.mu_dl}
    if name == 'hc':
        return {'psi_eve': 1.0}
    if name in ('edd', 'b3'):
        return {
            'psi_eve': 1.0,
            'delta_dom': w['lambda_e_dom'],
            'delta_thr': w['lambda_e_thr'],
            'delta_pk': w['lambda_e_pk'],
            'true_crossing': -w['true_bin_penalty'],
        }
    if name == 'bcp':
        return {'psi_eve': w['lambda_wc'], **bs_terms}
    if name in ('b2_mws', 'b2'):
        return {'log1p_sinr_bs': 1.0, **bs_terms}
    raise ValueError(f'unknown stage {name}')


def stage_objective(name: str, s: Surrogates, config: Config) -> np.ndarray:
    """Phi_s of the paper (and B2's BS-only objective), vectorised over the batch."""
    return _objective(_weighted_terms(name, config), s)


def _weighted_terms(name: str, config: Config) -> list[tuple[Callable[[Surrogates], np.ndarray], float]]:
    return [(STAGE_TERMS[term], weight) for term, weight in stage_weights(name, config).items()]


def _objective(terms: list[tuple[Callable[[Surrogates], np.ndarray], float]], s: Surrogates) -> np.ndarray:
    total = sum(weight * term(s) for term, weight in terms)
    return cast(np.ndarray, total)  # a sum of arrays: never the empty sum 0 (every stage has terms)


def preserve_floors(s: Surrogates, config: Config) -> dict[str, float]:
    """BCP's floors m_ref - (1 - p)|m_ref| of the preserved metrics at their EDD values m_ref."""
    floors = {}
    for key, attr in PRESERVED:
        ref = float(getattr(s, attr))
        floors[attr] = ref - (1 - config.optimizer.preserve[key]) * abs(ref)
    return floors


def stage_spec(name: str, preserve_floor: dict | None = None) -> StageSpec:
    soft = name in ('mws', 'b2_mws')
    return StageSpec(name, hard=not soft, preserve_floor=preserve_floor, soft_dl_in_objective=name == 'mws')


def score(spec: StageSpec, s: Surrogates, config: Config) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(phi, search value, violation) for a batch. search = phi - soft penalties; hard stages also
    return the constraint violation that their accept rule tests (0 = feasible)."""
    return stage_scorer(spec, config)(s)


def stage_scorer(spec: StageSpec, config: Config) -> Callable[[Surrogates], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """`score` as a function of the surrogates, the stage's weights and penalty factors looked up
    once (the beam block scores every Powell point of a stage with it; the same numbers)."""
    opt = config.optimizer
    terms = _weighted_terms(spec.name, config)
    mu_bs, mu_dl = opt.mu_bs, opt.mu_dl
    floors = list(spec.preserve_floor.items()) if spec.preserve_floor else []

    def scored(s: Surrogates) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        phi = _objective(terms, s)
        penalty = mu_bs * s.v_bs + (0.0 if spec.soft_dl_in_objective else mu_dl * s.v_dl)
        violation = s.v_bs + s.v_dl if spec.hard else np.zeros(phi.shape)
        if floors:
            short = sum(np.maximum(floor - getattr(s, key), 0.0) for key, floor in floors)
            violation = violation + short
            penalty = penalty + mu_bs * short
        return phi, phi - penalty, violation

    return scored


def better(
    search_c: np.ndarray | float, viol_c: np.ndarray | float, search_0: float, viol_0: float
) -> np.ndarray | np.bool_:
    """Accept rule: feasibility first, then a strictly larger search value (1e-12 relative).

    A batch gives a bool array; one candidate (scalars or 0-d arrays) a numpy bool, decided
    with plain floats (the same comparisons: the beam block asks once per Powell point).
    """
    if not isinstance(search_c, np.ndarray) or search_c.ndim == 0:
        s, v = float(search_c), float(viol_c)
        if viol_0 <= 0:
            return np.bool_(v <= 0 and s > search_0 + 1e-12 * max(abs(search_0), 1e-12))
        return np.bool_(v <= 0 or v < viol_0 * (1 - 1e-12))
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


#: The stages each scheme runs, in order (b1 is the initialisation as is).
SCHEME_STAGES = {
    'proposed': AO_STAGES,
    'b1': (),
    'b2': ('b2_mws', 'b2'),
    'b3': ('b3',),
}

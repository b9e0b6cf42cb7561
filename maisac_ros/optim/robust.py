"""A design that expects the world (``optimizer.robust``, docs/model.md §12).

The optimiser scores a candidate not on the design model alone but on S sampled worlds
(`model.sampled_worlds`: position jitter and CSI error of the configured strengths, drawn once per
design - common random numbers, so the objective is a deterministic function of the design), and
its surrogates are their aggregate over the worlds: per surrogate, the mean, or the CVaR - the mean
of the ceil(cvar_alpha S) worlds worst for that surrogate (lowest for a margin, SINR or contrast,
highest for a leak or a threshold: `HIGHER_IS_BETTER`). A robust design is still a design of the
problem: the SINRs the constraints read (SINR_BS, each SINR_DL) are the design model's
(`constraints: model`, the default: the worlds shape only the objective terms) or the smaller of
the design model's and the worlds' aggregate (`constraints: both`: it meets Gamma_BS and gamma_k in
the design model and on the aggregate); V_BS = [Gamma - SINR_BS]_+ and V_DL follow from these.
Everything downstream - the stage objectives, the accept rule, the BCP floors, the gradient method's
augmented Lagrangian - is the nominal design's, run on these surrogates:

* the paper's AO through `RobustEvaluator` (an `optim.evaluator.Evaluator` whose channels are the S
  worlds' and whose position sweeps recompute every candidate's channels in each world);
* the gradient method through `robust_forward` / `robust_backward` (`optim.smooth_surrogates` in
  each world; the gradient of an aggregate is the aggregate's weights times each world's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from maisac_ros.config import Config, RobustConfig
from maisac_ros.model.bs_receiver import bs_map_model
from maisac_ros.model.ddmap import expected_map, expected_map_parts
from maisac_ros.model.design import Design
from maisac_ros.model.sampled_worlds import WorldSamples, draw_world_samples, sampled_pulse_channels
from maisac_ros.model.signals import PulseChannels, eve_model
from maisac_ros.model.surrogates import Surrogates, dl_sinr_from_channels, surrogates
from maisac_ros.optim.evaluator import RX, TX, Evaluator, Moves
from maisac_ros.optim.smooth_surrogates import EXACT, Gradient, Smoothing, SurrogateModel, Tape, backward, forward

__all__ = [
    'HIGHER_IS_BETTER',
    'ROBUST_STREAM',
    'RobustEvaluator',
    'RobustTape',
    'aggregate_weights',
    'design_worlds',
    'evaluator_for',
    'robust_backward',
    'robust_forward',
    'robust_report',
    'robust_surrogates',
]

#: The sampled worlds' generators: default_rng([optimizer.robust.seed, ROBUST_STREAM, impairment id])
#: (`model.world.IMPAIRMENT_STREAMS`); the Monte Carlo's worlds come from other streams
#: (default_rng([evaluation seed, 2, batch, id])), so a robust design is evaluated on worlds it never saw.
ROBUST_STREAM = 12

#: Whether a larger value of each surrogate is better for the design: the side CVaR does not average.
#: (V_BS and V_DL are not aggregated: they follow from the aggregated SINRs.)
HIGHER_IS_BETTER = {
    's_bs_true': True,
    'i_bs_true': False,
    'sinr_bs_true': True,
    'eta_bs': False,
    's_bs_off': False,
    'xi_bs': True,
    'pi_bs': False,
    'theta_bs': True,
    's_eve_true': False,
    's_eve_dummy': True,
    'sinr_eve_true': False,
    'sinr_eve_dummy': True,
    'eta_eve': False,
    's_eve_off': False,
    'psi_eve': True,
    'delta_dom': True,
    'delta_thr': True,
    'delta_pk': True,
    'true_crossing': False,
    'sinr_dl': True,
}


def design_worlds(config: Config) -> WorldSamples | None:
    """The S worlds a design of `config` is made against (None: ``optimizer.robust`` is off).

    Drawn from ``optimizer.robust.seed`` alone: every design of one config (any rho, scheme, seed)
    meets the same worlds."""
    robust = config.optimizer.robust
    if robust is None:
        return None

    def streams(impairment: int) -> np.random.Generator:
        return np.random.default_rng([robust.seed, ROBUST_STREAM, impairment])

    return draw_world_samples(config.scenario, robust.samples, robust.position_jitter_m, robust.csi_error, streams)


def aggregate_weights(values: np.ndarray, higher_is_better: bool, robust: RobustConfig) -> np.ndarray:
    """Weights (S, ...) over the worlds' values (S, ...) whose weighted sum is the aggregate: 1/S each
    ('mean'), or 1/k on the k = ceil(cvar_alpha S) worst of each entry ('cvar'; ties: the first)."""
    values = np.asarray(values, dtype=float)
    count = values.shape[0]
    if robust.aggregate == 'mean':
        return np.full(values.shape, 1.0 / count)
    k = max(1, math.ceil(robust.cvar_alpha * count - 1e-9))
    worst_first = np.argsort(values if higher_is_better else -values, axis=0, kind='stable')
    weights = np.zeros(values.shape)
    np.put_along_axis(weights, worst_first[:k], 1.0 / k, axis=0)
    return weights


#: The surrogates the constraints read: in a robust design the design model's, or the smaller of it
#: and the worlds' aggregate (`constraints`, module docstring).
CONSTRAINED = ('sinr_bs_true', 'sinr_dl')


@dataclass(frozen=True)
class Aggregated:
    """`robust_surrogates`' result: the robust surrogates, and how each depends on its inputs.

    weights : {field: (S, ...)}   each world's weight in the field (with `with_weights`; the
                                  constrained SINRs' are 0 where the design model's value is the one read)
    nominal : {field: (...)}      the design model's weight (1 where its SINR is the one read, else 0)
    """

    surrogates: Surrogates
    weights: dict[str, np.ndarray]
    nominal: dict[str, np.ndarray]


def robust_surrogates(
    per_world: Surrogates, nominal: Surrogates, config: Config, with_weights: bool = False
) -> Aggregated:
    """The robust surrogates of designs: `per_world` their surrogates in each world (leading axis S of
    every field), `nominal` in the design model (without the axis). Each surrogate is its aggregate
    over the worlds (`HIGHER_IS_BETTER`), but SINR_BS and SINR_DL the smaller of it and the design
    model's (`CONSTRAINED`; the design model's alone with `constraints: model`); V_BS and V_DL
    follow from those. `with_weights`: keep each field's weights (always for 'cvar'; for 'mean' 1/S,
    kept only when asked)."""
    robust = config.optimizer.robust
    assert robust is not None
    out: dict[str, np.ndarray] = {}
    weights: dict[str, np.ndarray] = {}
    nominal_weights: dict[str, np.ndarray] = {}
    for f in fields(Surrogates):
        if f.name in ('v_bs', 'v_dl'):
            continue
        values = np.asarray(getattr(per_world, f.name))
        if robust.aggregate == 'mean' and not with_weights:
            out[f.name] = values.mean(axis=0)
        else:
            wgt = aggregate_weights(values, HIGHER_IS_BETTER[f.name], robust)
            out[f.name] = np.sum(wgt * values, axis=0)
            weights[f.name] = wgt
        if f.name in CONSTRAINED:  # also what the design model promises: the problem's own constraints
            own = np.asarray(getattr(nominal, f.name))
            # the design model's value where it is the smaller ('both'), or everywhere ('model')
            smaller = own < out[f.name] if robust.constraints == 'both' else np.ones(own.shape, dtype=bool)
            out[f.name] = np.where(smaller, own, out[f.name])
            if f.name in weights:
                weights[f.name] = np.where(smaller, 0.0, weights[f.name])
                nominal_weights[f.name] = smaller.astype(float)
    sen = config.sensing
    out['v_bs'] = np.maximum(sen.sinr_bs_min - out['sinr_bs_true'], 0.0)
    out['v_dl'] = np.sum(np.maximum(sen.sinr_dl_min - out['sinr_dl'], 0.0), axis=(-2, -1))
    return Aggregated(Surrogates(**out), weights, nominal_weights)


# ----------------------------------------------------------------------------- the paper's AO
class RobustEvaluator(Evaluator):
    """An `Evaluator` whose surrogates are the aggregate over sampled worlds (module docstring).

    `channels` gives the per-pulse channels of the design model and the S worlds (a `PulseChannels`
    with a leading axis of S + 1: the design model first, as a world without offsets or errors);
    `surrogates` their robust surrogates; `sweep` scores every candidate move in every world (each
    candidate's channels recomputed from its moved trajectories: no incremental update). The
    position constraints (`move_feasible`) are the design's own.
    """

    def __init__(self, config: Config, code: np.ndarray, rho: float, worlds: WorldSamples):
        super().__init__(config, code, rho)
        self.worlds = worlds
        self.with_design_model = worlds.with_design_model()  # world 0: the design model

    def channels(self, p_tx: np.ndarray, p_rx: np.ndarray) -> PulseChannels:
        return sampled_pulse_channels(p_tx, p_rx, self.sc, self.with_design_model)

    def world_surrogates(self, pc: PulseChannels, w: np.ndarray) -> Surrogates:
        """The surrogates in each world of `pc` (its leading axes: worlds, candidates), not aggregated."""
        sc = self.sc
        bs = expected_map(bs_map_model(pc, w, sc, self.config.sensing.bs_receiver), self.kernel)
        model = eve_model(pc, w, self.eve, sc)
        # one shared echo map without a CSI error, every point's own with one
        eve = (
            expected_map_parts(model, self.kernel)
            if model.observer_gain is not None
            else expected_map(model, self.kernel)
        )
        return surrogates(bs, eve, dl_sinr_from_channels(pc.dl_h, w, sc), self.config, self.map_regions)

    def surrogates(self, pc: PulseChannels, w: np.ndarray) -> Surrogates:
        return _robust_of(self.world_surrogates(pc, w), self.config)

    def sweep(
        self,
        pc: PulseChannels,
        w: np.ndarray,
        p_tx: np.ndarray,
        p_rx: np.ndarray,
        moves: Moves,
        incremental: bool = True,
    ) -> Surrogates:
        """The aggregated surrogates of every candidate move (B,), world by world (`incremental` is
        ignored: a world's echo row and Eve's per-point rows make every candidate a full recomputation)."""
        moved_tx, moved_rx = _moved_trajectories(p_tx, p_rx, moves)
        worlds = self.with_design_model
        per_world = [
            self.world_surrogates(sampled_pulse_channels(moved_tx, moved_rx, self.sc, worlds.take(s)), w)
            for s in range(worlds.count)
        ]
        stacked = Surrogates(**{f.name: np.stack([getattr(s, f.name) for s in per_world]) for f in fields(Surrogates)})
        return _robust_of(stacked, self.config)


def _robust_of(with_design_model: Surrogates, config: Config) -> Surrogates:
    """Robust surrogates from the surrogates of (design model, world 1, ..., world S) on the leading axis."""
    rest = Surrogates(**{f.name: np.asarray(getattr(with_design_model, f.name))[1:] for f in fields(Surrogates)})
    return robust_surrogates(rest, with_design_model.take(0), config).surrogates


def _moved_trajectories(p_tx: np.ndarray, p_rx: np.ndarray, moves: Moves) -> tuple[np.ndarray, np.ndarray]:
    """(B, L, N, 3) copies of the trajectories, candidate b with its move made."""
    b = len(moves)
    moved_tx = np.repeat(p_tx[None], b, axis=0)
    moved_rx = np.repeat(p_rx[None], b, axis=0)
    for array, moved in ((TX, moved_tx), (RX, moved_rx)):
        sel = np.flatnonzero(moves.array == array)
        moved[sel, moves.pulse[sel], moves.antenna[sel]] = moves.position[sel]
    return moved_tx, moved_rx


def evaluator_for(config: Config, code: np.ndarray, rho: float) -> Evaluator:
    """The paper method's evaluator: the design model's, or with ``optimizer.robust`` the sampled worlds'."""
    worlds = design_worlds(config)
    return Evaluator(config, code, rho) if worlds is None else RobustEvaluator(config, code, rho, worlds)


def robust_report(design: Design, config: Config) -> dict:
    """What a robust design reaches in its own sampled worlds (design-file metrics ``robust``): the
    settings, the robust surrogates the objective and constraints use, and whether the SINRs the
    constraints read (`optimizer.robust.constraints`) meet them."""
    robust = config.optimizer.robust
    worlds = design_worlds(config)
    assert robust is not None and worlds is not None
    ev = RobustEvaluator(config, design.code, design.rho, worlds)
    s = ev.surrogates(ev.channels(design.p_tx, design.p_rx), design.w)
    return {
        'settings': {f.name: getattr(robust, f.name) for f in fields(robust)},
        'psi_eve': float(s.psi_eve),
        'delta_dom': float(s.delta_dom),
        'delta_thr': float(s.delta_thr),
        'delta_pk': float(s.delta_pk),
        'sinr_bs_true': float(s.sinr_bs_true),
        'min_sinr_dl': float(np.min(s.sinr_dl)),
        'constraints_met': bool(float(s.v_bs) <= 0 and float(s.v_dl) <= 0),
    }


# ----------------------------------------------------------------------------- the gradient method
@dataclass(frozen=True)
class RobustTape:
    """`robust_forward`'s pass: the robust surrogates (and exact values of the smoothed terms, as
    `Tape.exact`), the design model's tape, each world's, and how the surrogates weigh them
    (`Aggregated`)."""

    surrogates: Surrogates
    exact: dict
    nominal: Tape
    tapes: tuple[Tape, ...]
    weights: dict[str, np.ndarray]
    nominal_weights: dict[str, np.ndarray]


def robust_forward(
    m: SurrogateModel,
    w: np.ndarray,
    p_tx: np.ndarray,
    p_rx: np.ndarray,
    worlds: WorldSamples,
    config: Config,
    smoothing: Smoothing = EXACT,
    reference: np.ndarray | None = None,
) -> RobustTape:
    """`smooth_surrogates.forward` in the design model and in each world, as `robust_surrogates`
    (shapes as forward's)."""
    robust = config.optimizer.robust
    assert robust is not None
    nominal = forward(m, w, p_tx, p_rx, smoothing, reference)
    tapes = tuple(forward(m, w, p_tx, p_rx, smoothing, reference, world=worlds.take(s)) for s in range(worlds.count))
    per_world = Surrogates(
        **{f.name: np.stack([np.asarray(getattr(t.surrogates, f.name)) for t in tapes]) for f in fields(Surrogates)}
    )
    agg = robust_surrogates(per_world, nominal.surrogates, config, with_weights=True)
    exact = {}
    for key in tapes[0].exact:  # the exact worst-case terms, aggregated the same way
        values = np.stack([np.asarray(t.exact[key], dtype=float) for t in tapes])
        exact[key] = np.sum(aggregate_weights(values, HIGHER_IS_BETTER[key], robust) * values, axis=0)
    return RobustTape(agg.surrogates, exact, nominal, tapes, agg.weights, agg.nominal)


def robust_backward(m: SurrogateModel, tape: RobustTape, adjoint: dict) -> Gradient:
    """The gradient of J = sum_s adjoint[s] * (robust surrogate s): each world's `backward` with the
    adjoints times that world's weights, and the design model's where its SINR is the one the
    constraints read, summed (CVaR and the smaller SINR: a subgradient, the selection held)."""
    total: Gradient | None = None
    for s, t in enumerate(tape.tapes):
        g = backward(m, t, {key: value * tape.weights[key][s] for key, value in adjoint.items()})
        total = g if total is None else _add(total, g)
    assert total is not None
    own = {key: adjoint[key] * tape.nominal_weights[key] for key in adjoint if key in tape.nominal_weights}
    if any(np.any(value != 0) for value in own.values()):
        total = _add(total, backward(m, tape.nominal, own))
    return total


def _add(a: Gradient, b: Gradient) -> Gradient:
    return Gradient(a.w + b.w, a.p_tx + b.p_tx, a.p_rx + b.p_rx, a.reference + b.reference)

"""The gradient design method (``optimizer.method: gradient``): the paper's stages, solved by L-BFGS.

Each stage of a scheme (MWS -> HC -> EDD -> BCP for the proposed design; B2's and B3's own) is
one smooth problem over all of W (N_tx x K complex) and the trajectories' x/y coordinates at
once, instead of the paper's alternation of a Powell beam block and feasible single-antenna
moves (`optim.optimizer`):

* objective: the stage's Phi_s (`optim.stages.stage_weights`) of the smoothed surrogates
  (`smooth_surrogates`: soft-min of Psi_E over Eve's grid, p-norm soft-max of the off-peak
  cells, softplus crossing; each bounds its exact term from the safe side), with analytic
  gradients;
* constraints: C_t / C_r (1a) are the box bounds of the projected L-BFGS (`lbfgs`); ||W||^2 <= P_max - P_sen by the
  paper's rescaling of W (a retraction, differentiated through); SINR_BS >= Gamma,
  SINR_DL >= gamma_k, the steps (1b)/(1c), the spacings (1d)/(1e) and, in BCP, the preserve
  floors enter through an augmented Lagrangian (PHR, a few multiplier updates) with a small
  margin on the safe side;
* accept rule: every point the solver evaluates is scored with the exact (non-smoothed)
  surrogates and the exact constraints, and the stage keeps the best one under the paper's
  rule (`optim.stages.score` / `optim.stages.better`: feasibility first, then the search value), so
  a stage never returns a point worse than its start or one that breaks a constraint the start
  met. The design that leaves `optimize` is checked again by `model.design.design_report`.

`replan` is the per-CPI warm start of the optimizer node: from the previous design, in the
scene of the new CPI, a few iterations of one stage.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from scipy.optimize import Bounds

from maisac_ros.config import AO_STAGES, Config
from maisac_ros.model.bs_receiver import reference_gain, reference_gain_vjp
from maisac_ros.model.channels import wavenumber
from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.design import Design
from maisac_ros.model.geometry import Regions, regions_for
from maisac_ros.model.sampled_worlds import WorldSamples
from maisac_ros.model.surrogates import Surrogates
from maisac_ros.optim.lbfgs import TwoLoop, minimize_box
from maisac_ros.optim.robust import RobustTape, design_worlds, robust_backward, robust_forward
from maisac_ros.optim.smooth_surrogates import (
    EXACT,
    Gradient,
    Smoothing,
    SurrogateModel,
    Tape,
    backward,
    forward,
    resmooth,
)
from maisac_ros.optim.stages import StageSpec, better, preserve_floors, score, stage_spec, stage_weights

if TYPE_CHECKING:
    from maisac_ros.optim.gradient_kernel import CompiledSurrogates

__all__ = [
    'DesignProblem',
    'GradientSettings',
    'Point',
    'ReplanResult',
    'SolverState',
    'StageObjective',
    'optimize_gradient',
    'replan',
    'solve_stage',
]


@dataclass(frozen=True)
class GradientSettings:
    """Budgets and smoothing of the gradient method (``optimizer.gradient`` of the config).

    iterations : {stage: int}   L-BFGS iterations of a stage, over all multiplier rounds
    rounds : int                augmented-Lagrangian rounds (multiplier updates + 1)
    psi_temperature : float     soft-min temperature of Psi_E relative to max(|Psi_E|, 1) at the
                                stage start; divided by `sharpen` every round
    peak_order : float          p of the off-peak p-norm soft-max; multiplied by `sharpen` every round
    hinge_temperature : float   softplus temperature of the EDD crossing; divided by `sharpen`
    sharpen : float >= 1        per-round sharpening factor
    penalty : float             augmented-Lagrangian penalty mu on the normalised constraints
    margin : float              safety margin of the normalised constraints (SINR, floors, geometry)
    memory : int                L-BFGS correction pairs
    replan_penalty : float      mu of a warm replan's single round: the previous design is often
                                just outside the new scene's constraints, and a few iterations must
                                bring it back (at mu = penalty they trade feasibility for objective)
    """

    iterations: dict
    rounds: int
    psi_temperature: float
    peak_order: float
    hinge_temperature: float
    sharpen: float
    penalty: float
    margin: float
    memory: int
    replan_penalty: float

    @classmethod
    def from_config(cls, config: Config) -> GradientSettings:
        return cls(**config.optimizer.gradient)

    def smoothing(self, round_: int, psi_scale: float) -> Smoothing:
        k = self.sharpen**round_
        return Smoothing(
            psi_temperature=self.psi_temperature * psi_scale / k,
            peak_order=self.peak_order * k,
            hinge_temperature=self.hinge_temperature / k,
        )


@dataclass(frozen=True)
class Point:
    """A design point with its exact surrogates and its score under one stage's accept rule."""

    w: np.ndarray
    p_tx: np.ndarray
    p_rx: np.ndarray
    surrogates: Surrogates
    phi: float
    search: float
    violation: float


class DesignProblem:
    """One scenario, code and area ratio: packing of the variables, bounds, geometry terms.

    The variable vector x is [Re W, Im W] / sqrt(P_max - P_sen) followed by the x/y coordinates
    of P_t and P_r times 2 pi / lambda (radians of steering phase: the objective's natural
    scale); z stays where the start has it.

    worlds : the sampled worlds of a robust design (``optimizer.robust``, `optim.robust.design_worlds`):
    its surrogates are then their aggregate (`evaluate`); None = the design model's.
    previous : the problem of the last CPI of a replan loop: its regions, bounds and pair
    incidences are reused when rho, the geometry and the shapes are the same (the scene's motion
    changes none of them).
    """

    def __init__(
        self,
        config: Config,
        code: np.ndarray,
        rho: float,
        model: SurrogateModel | None = None,
        worlds: WorldSamples | None = None,
        previous: DesignProblem | None = None,
    ):
        self.config = config
        self.worlds = worlds
        sc, geo = config.scenario, config.geometry
        self.model = SurrogateModel.build(config, code) if model is None else model
        self.rho = float(rho)
        self.code = np.asarray(code)
        self.budget = sc.beam_budget
        self.w_scale = math.sqrt(self.budget)
        self.k0 = wavenumber(sc.wavelength_m)  # the position variables are steering phases
        self.shape_w = (sc.n_tx, sc.k_dl)
        self.L, self.n_tx, self.n_rx = sc.n_pulses, sc.n_tx, sc.n_rx
        self.n_w = sc.n_tx * sc.k_dl
        self.tol = geo.tolerance_m
        self.pairs_tx = np.triu_indices(sc.n_tx, 1)
        self.pairs_rx = np.triu_indices(sc.n_rx, 1)
        self.regions: Regions
        self._bounds: dict[bool, Bounds]
        self._incidence: dict[int, np.ndarray]
        if (
            previous is not None
            and previous.rho == self.rho
            and previous.config.geometry == geo
            and previous.k0 == self.k0
            and (previous.L, previous.n_tx, previous.n_rx, previous.shape_w)
            == (self.L, self.n_tx, self.n_rx, self.shape_w)
        ):
            self.regions, self._bounds, self._incidence = previous.regions, previous._bounds, previous._incidence
        else:
            self.regions, self._bounds, self._incidence = regions_for(rho, geo), {}, {}
        self.aware_bs = config.sensing.bs_receiver == 'aware'  # the BS's reference follows P_t
        # optimizer.gradient.evaluation: compiled - the design model's objective in one numba call
        # (a robust problem's worlds are StageObjective's under either option)
        self.compiled: CompiledSurrogates | None = None
        if config.optimizer.gradient_evaluation == 'compiled' and worlds is None:
            from maisac_ros.optim.gradient_kernel import CompiledSurrogates  # numba: optional, imported on demand

            last = None if previous is None else previous.compiled
            self.compiled = last if last is not None and last.model is self.model else CompiledSurrogates(self.model)

    def bs_reference(self, p_tx: np.ndarray) -> np.ndarray | None:
        """The BS's per-pulse reference for `forward` (None: the paper's matched one)."""
        return reference_gain(p_tx, self.config.scenario) if self.aware_bs else None

    def evaluate(
        self, w: np.ndarray, p_tx: np.ndarray, p_rx: np.ndarray, smoothing: Smoothing = EXACT
    ) -> Tape | RobustTape:
        """The surrogates of a design (smoothed as asked), remembered for `gradient`: `forward` in
        the design model, or its aggregate over the sampled worlds (`optim.robust.robust_forward`)."""
        reference = self.bs_reference(p_tx)  # the BS's, of the design's positions (what it believes)
        if self.worlds is None:
            return forward(self.model, w, p_tx, p_rx, smoothing, reference)
        return robust_forward(self.model, w, p_tx, p_rx, self.worlds, self.config, smoothing, reference)

    def gradient(self, tape: Tape | RobustTape, adjoint: dict) -> Gradient:
        """`backward` of an `evaluate` pass."""
        if isinstance(tape, RobustTape):
            return robust_backward(self.model, tape, adjoint)
        return backward(self.model, tape, adjoint)

    # --- variables -------------------------------------------------------------------
    def pack(self, w: np.ndarray, p_tx: np.ndarray, p_rx: np.ndarray, move_positions: bool) -> np.ndarray:
        parts = [w.real.ravel() / self.w_scale, w.imag.ravel() / self.w_scale]
        if move_positions:
            parts += [p_tx[..., :2].ravel() * self.k0, p_rx[..., :2].ravel() * self.k0]
        return np.concatenate(parts)

    def unpack(self, x: np.ndarray, template: Point, move_positions: bool) -> tuple[np.ndarray, ...]:
        """(V, p_tx, p_rx): V the unscaled beamformer (before the power rescaling)."""
        n = self.n_w
        v = (x[:n] + 1j * x[n : 2 * n]).reshape(self.shape_w) * self.w_scale
        if not move_positions:
            return v, template.p_tx, template.p_rx
        m = 2 * n + 2 * self.L * self.n_tx
        p_tx = template.p_tx.copy()
        p_tx[..., :2] = x[2 * n : m].reshape(self.L, self.n_tx, 2) / self.k0
        p_rx = template.p_rx.copy()
        p_rx[..., :2] = x[m:].reshape(self.L, self.n_rx, 2) / self.k0
        return v, p_tx, p_rx

    def bounds(self, move_positions: bool) -> Bounds:
        """The box of the packed variables (made once per problem; read-only)."""
        if move_positions not in self._bounds:
            self._bounds[move_positions] = self._make_bounds(move_positions)
        return self._bounds[move_positions]

    def _make_bounds(self, move_positions: bool) -> Bounds:
        n = 2 * self.n_w
        lo, hi = [np.full(n, -np.inf)], [np.full(n, np.inf)]
        if move_positions:
            for region, count in ((self.regions.tx, self.L * self.n_tx), (self.regions.rx, self.L * self.n_rx)):
                lo.append(np.tile([region.x_lo, region.y_lo], count) * self.k0)
                hi.append(np.tile([region.x_hi, region.y_hi], count) * self.k0)
        lower, upper = np.concatenate(lo), np.concatenate(hi)
        lower.setflags(write=False)
        upper.setflags(write=False)
        return Bounds(lower, upper)

    def power_limit(self, v: np.ndarray) -> tuple[np.ndarray, float]:
        """W = V rescaled to ||W||^2 = P_max - P_sen when it exceeds it (the paper's rule); the factor."""
        power = float(np.vdot(v, v).real)
        if power > self.budget:
            factor = math.sqrt(self.budget / power)
            return v * factor, factor
        return v, 1.0

    def power_limit_grad(self, v: np.ndarray, factor: float, g_w: np.ndarray) -> np.ndarray:
        """dJ/dV from dJ/dW through `power_limit` (W = c V / ||V|| on the sphere: radial part removed)."""
        if factor == 1.0:
            return g_w
        unit = v / np.linalg.norm(v)
        return factor * (g_w - np.real(np.vdot(unit, g_w)) * unit)

    # --- geometry --------------------------------------------------------------------
    def geometry_terms(self, p_tx: np.ndarray, p_rx: np.ndarray, margin: float) -> tuple[list[tuple], bool]:
        """Normalised constraints g >= 0 of (1b)-(1e), what their gradients need, and whether
        (1b)-(1e) hold exactly (within geometry.tolerance_m; (1a) holds by the bounds).

        Each entry: (kind, array index 0 Tx / 1 Rx, g, difference vectors, 1 / s^2). Steps:
        g = (c^2 - |p[l+1] - p[l]|^2) / s^2 with c = Delta (1 - margin); spacings:
        g = (|p_n - p_m|^2 - c^2) / s^2 with c = d_min (1 + margin); s = max(Delta or d_min, 1 mm).
        """
        geo, tol = self.config.geometry, self.tol
        out = []
        exact = True
        for idx, (p, step, d_min, pairs) in enumerate(
            (
                (p_tx, geo.max_step_tx_m, geo.d_min_tx_m, self.pairs_tx),
                (p_rx, geo.max_step_rx_m, geo.d_min_rx_m, self.pairs_rx),
            )
        ):
            xy = p[..., :2]
            d = xy[1:] - xy[:-1]  # (L-1, N, 2)
            d2 = np.einsum('lni,lni->ln', d, d)
            inv = 1 / max(step, 1e-3) ** 2
            out.append(('step', idx, ((step * (1 - margin)) ** 2 - d2) * inv, d, inv))
            exact &= bool(d2.max(initial=0.0) <= (step + tol) ** 2)
            if pairs[0].size:
                e = np.take(xy, pairs[0], axis=1) - np.take(xy, pairs[1], axis=1)  # (L, P, 2)
                e2 = np.einsum('lpi,lpi->lp', e, e)
                inv = 1 / max(d_min, 1e-3) ** 2
                out.append(('space', idx, (e2 - (d_min * (1 + margin)) ** 2) * inv, e, inv))
                exact &= bool(e2.min() >= max(d_min - tol, 0.0) ** 2)
        return out, exact

    def pair_incidence(self, idx: int) -> np.ndarray:
        """(N, P) +1 / -1 where antenna n is the first / second of pair p (spacing gradients)."""
        if idx not in self._incidence:
            self._incidence[idx] = self._make_incidence(idx)
        return self._incidence[idx]

    def _make_incidence(self, idx: int) -> np.ndarray:
        pairs = self.pairs_tx if idx == 0 else self.pairs_rx
        n = self.n_tx if idx == 0 else self.n_rx
        inc = np.zeros((n, pairs[0].size))
        inc[pairs[0], np.arange(pairs[0].size)] = 1.0
        inc[pairs[1], np.arange(pairs[0].size)] = -1.0
        return inc

    # --- exact scoring ---------------------------------------------------------------
    def exact_surrogates(self, w: np.ndarray, p_tx: np.ndarray, p_rx: np.ndarray) -> Surrogates:
        """The exact surrogates of a design (`evaluate`'s, or the compiled kernel's to rounding)."""
        if self.compiled is not None:
            reference = self.bs_reference(p_tx)
            return self.compiled.exact(w, p_tx, p_rx, self.model.reference if reference is None else reference)
        return self.evaluate(w, p_tx, p_rx).surrogates

    def objective(self, *args, **kwargs) -> StageObjective:
        """A stage's `StageObjective` (args as its), compiled under ``optimizer.gradient.evaluation: compiled``."""
        if self.compiled is not None:
            from maisac_ros.optim.gradient_kernel import CompiledStageObjective

            return CompiledStageObjective(self, *args, **kwargs)
        return StageObjective(self, *args, **kwargs)

    def point(
        self, spec: StageSpec, w: np.ndarray, p_tx: np.ndarray, p_rx: np.ndarray, surrogates: Surrogates | None = None
    ) -> Point:
        sur = self.exact_surrogates(w, p_tx, p_rx) if surrogates is None else surrogates
        phi, search, viol = score(spec, sur, self.config)
        return Point(w, p_tx, p_rx, sur, float(phi), float(search), float(viol))


def _constraint_penalty(g: np.ndarray, lam: np.ndarray, mu: float) -> tuple[float, np.ndarray]:
    """PHR augmented-Lagrangian term of g >= 0: (max(0, lam - mu g)^2 - lam^2) / (2 mu), and d/dg."""
    active = np.maximum(lam - mu * g, 0.0)
    return float(np.add.reduce((active * active - lam * lam).ravel())) / (2 * mu), -active


@dataclass
class StageStats:
    """Counts over the stage solves that share it: objective + gradient evaluations, L-BFGS iterations."""

    evaluations: int = 0
    iterations: int = 0


class _ExactView:
    """Surrogates with the smoothed terms read from their exact values (attribute access only:
    what `optim.stages.score` needs, without building a new Surrogates per evaluation)."""

    __slots__ = ('_exact', '_s')

    def __init__(self, s: Surrogates, exact: dict):
        self._s, self._exact = s, exact

    def __getattr__(self, name: str):
        exact = object.__getattribute__(self, '_exact')
        return exact[name] if name in exact else getattr(object.__getattribute__(self, '_s'), name)


class StageObjective:
    """The function one stage's L-BFGS minimises, and the accept rule run on every point it sees.

    f(x) = -Phi_s(smoothed surrogates) + sum over constraint groups of the PHR term of g >= 0
    (normalised, with `margin`): SINR_BS / Gamma - 1, SINR_DL / gamma_k - 1, the BCP floors, and
    with positions (1b)-(1e) (`DesignProblem.geometry_terms`). Calling it returns (f, df/dx) and
    keeps `best`: the best point under `optim.stages.better` on the exact surrogates among the
    evaluated ones that satisfy (1a)-(1e) and the power limit exactly.
    """

    def __init__(
        self,
        problem: DesignProblem,
        spec: StageSpec,
        start: Point,
        smoothing: Smoothing,
        margin: float,
        penalty: float,
        move_positions: bool,
        stats: StageStats | None = None,
    ):
        self.problem, self.spec, self.start = problem, spec, start
        self.smoothing, self.margin, self.mu = smoothing, margin, penalty
        self.move_positions = move_positions
        self.stats = StageStats() if stats is None else stats
        self.weights = stage_weights(spec.name, problem.config)
        self.floors = spec.preserve_floor or {}
        self.lam: dict[str, np.ndarray] = {}  # multipliers by constraint group
        self.terms: dict[str, np.ndarray] = {}  # g of each group at the last evaluated point
        self.best = start
        self.primed: tuple | None = None  # (x, v, factor, w, p_tx, p_rx, tape): `first_pass`'s, for the first call
        sen = problem.config.sensing
        self.dl_on = sen.sinr_dl_min > 0
        self.any_dl = bool(self.dl_on.any())
        self.gamma_dl = sen.sinr_dl_min[self.dl_on]  # the DL floors that are on
        self.incidence = (problem.pair_incidence(0), problem.pair_incidence(1))
        # (surrogate, floor, 1 / scale): g = (s - floor) / scale - margin >= 0
        self.scalar_terms = (
            [('sinr_bs_true', sen.sinr_bs_min, 1 / sen.sinr_bs_min)] if sen.sinr_bs_min > 0 else []
        ) + [(key, floor, 1 / max(abs(floor), 1e-3)) for key, floor in self.floors.items()]

    def update_multipliers(self) -> None:
        """First-order PHR update lam <- max(lam - mu g, 0) at the last evaluated point."""
        for name, g in self.terms.items():
            self.lam[name] = np.maximum(self.lam[name] - self.mu * g, 0.0)

    def _penalty(self, name: str, g: np.ndarray) -> tuple[float, np.ndarray]:
        self.terms[name] = g
        return _constraint_penalty(g, self.lam.setdefault(name, np.zeros_like(g)), self.mu)

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        problem, margin = self.problem, self.margin
        self.stats.evaluations += 1
        primed, self.primed = self.primed, None
        if primed is not None and np.array_equal(primed[0], x):  # the pass `first_pass` made at x
            v, factor, w, p_tx, p_rx, tape = primed[1:]
        else:
            v, p_tx, p_rx = problem.unpack(x, self.start, self.move_positions)
            w, factor = problem.power_limit(v)
            tape = problem.evaluate(w, p_tx, p_rx, self.smoothing)
        s = tape.surrogates
        value = 0.0
        adjoint: dict[str, Any] = {}
        for term, c in self.weights.items():
            if term == 'v_dl':  # MWS: the DL constraint is a constraint here
                continue
            if term == 'log1p_sinr_bs':
                value += c * math.log1p(float(s.sinr_bs_true))
                adjoint['sinr_bs_true'] = adjoint.get('sinr_bs_true', 0.0) + c / (1 + float(s.sinr_bs_true))
            else:
                value += c * float(getattr(s, term))
                adjoint[term] = adjoint.get(term, 0.0) + c
        total = -value
        adjoint = {k: -c for k, c in adjoint.items()}
        # constraints on the surrogates, normalised to g >= 0: the scalar ones (SINR_BS, the BCP
        # floors) as one group, the DL ones as another
        if self.scalar_terms:
            g = np.array(
                [(float(getattr(s, term)) - floor) * scale - margin for term, floor, scale in self.scalar_terms]
            )
            pen, dpen = self._penalty('scalar', g)
            total += pen
            for (term, _, scale), dp in zip(self.scalar_terms, dpen.tolist(), strict=True):
                adjoint[term] = adjoint.get(term, 0.0) + dp * scale
        if self.any_dl:
            gamma = self.gamma_dl
            pen, dpen = self._penalty('dl', (s.sinr_dl[:, self.dl_on] / gamma - 1 - margin).ravel())
            total += pen
            g_dl = np.zeros_like(s.sinr_dl)
            g_dl[:, self.dl_on] = dpen.reshape(-1, gamma.size) / gamma
            adjoint['sinr_dl'] = g_dl
        grad = problem.gradient(tape, adjoint)
        g_v = problem.power_limit_grad(v, factor, grad.w) * problem.w_scale
        parts = [g_v.real.ravel(), g_v.imag.ravel()]
        geometry_ok = True
        if self.move_positions:
            g_p_tx = grad.p_tx
            if problem.aware_bs:  # the aware BS's reference moves with P_t too
                g_p_tx = g_p_tx + reference_gain_vjp(grad.reference, p_tx, problem.config.scenario)
            g_tx, g_rx = g_p_tx[..., :2].copy(), grad.p_rx[..., :2].copy()
            geo_terms, geometry_ok = problem.geometry_terms(p_tx, p_rx, margin)
            for kind, idx, g, d, inv in geo_terms:
                pen, dpen = self._penalty(f'{kind}{idx}', g)
                total += pen
                target = g_tx if idx == 0 else g_rx
                if kind == 'step':  # g = (c^2 - |p[l+1] - p[l]|^2) / s^2
                    gd = (-2 * inv) * dpen[..., None] * d
                    target[1:] += gd
                    target[:-1] -= gd
                else:  # g = (|p_n - p_m|^2 - c^2) / s^2
                    target += self.incidence[idx] @ ((2 * inv) * dpen[..., None] * d)
            parts += [g_tx.ravel() / problem.k0, g_rx.ravel() / problem.k0]
        if geometry_ok:  # the accept rule, on the exact surrogates
            exact = _ExactView(s, tape.exact) if tape.exact else s
            phi, search, viol = score(self.spec, cast(Surrogates, exact), problem.config)  # duck-typed view
            if better(search, viol, self.best.search, self.best.violation):
                exact = replace(s, **tape.exact) if tape.exact else s
                self.best = Point(w, p_tx, p_rx, exact, float(phi), float(search), float(viol))
        return total, np.concatenate(parts)


@dataclass(frozen=True)
class FirstPass:
    """A replan's start evaluated once for two uses: its exact surrogates (the start point, BCP's
    floors, the smoothing's Psi_E scale) and, re-smoothed from the same maps, the stage's first
    L-BFGS evaluation."""

    x: np.ndarray  # the packed start, projected onto the box (what minimize_box evaluates first)
    v: np.ndarray  # the unscaled beamformer of x
    factor: float  # its power-limit factor
    psi_scale: float  # max(|Psi_E|, 1) at the start: the stage's smoothing scale (`solve_stage`)
    tape: Tape | None  # the smoothed pass at x (the stage's first round's smoothing); None when compiled
    point: Point  # the start: x's design with its exact surrogates, scored for `spec_name`


def first_pass(
    problem: DesignProblem, spec_name: str, design: Design, settings: GradientSettings, move_positions: bool
) -> FirstPass | None:
    """The start of a stage from `design` as `solve_stage` evaluates it (packed and projected onto
    the box): one exact `forward`, and its smoothed twin by `resmooth` (the maps computed once).
    None for a robust problem (its surrogates aggregate many worlds' passes)."""
    if problem.worlds is not None:
        return None
    bounds = problem.bounds(move_positions)
    x = problem.pack(design.w, design.p_tx, design.p_rx, move_positions)
    if move_positions:
        x = np.clip(x, bounds.lb, bounds.ub)
    template = Point(design.w, design.p_tx, design.p_rx, cast(Surrogates, None), 0.0, 0.0, 0.0)
    v, p_tx, p_rx = problem.unpack(x, template, move_positions)
    w, factor = problem.power_limit(v)
    if problem.compiled is not None:  # an evaluation costs less than keeping one: no smoothed twin
        point = problem.point(stage_spec(spec_name), w, p_tx, p_rx)
        return FirstPass(x, v, factor, max(abs(float(point.surrogates.psi_eve)), 1.0), None, point)
    exact = cast(Tape, problem.evaluate(w, p_tx, p_rx))
    point = problem.point(stage_spec(spec_name), w, p_tx, p_rx, exact.surrogates)
    psi_scale = max(abs(float(point.surrogates.psi_eve)), 1.0)
    tape = resmooth(problem.model, exact, settings.smoothing(0, psi_scale))
    return FirstPass(x, v, factor, psi_scale, tape, point)


def solve_stage(
    problem: DesignProblem,
    spec: StageSpec,
    start: Point,
    settings: GradientSettings,
    iterations: int,
    move_positions: bool = True,
    stats: StageStats | None = None,
    warm: SolverState | None = None,
    carry_step: bool = False,
    first: FirstPass | None = None,
) -> tuple[Point, SolverState]:
    """One stage: maximise the smoothed Phi_s under the constraints from `start` in `settings.rounds`
    augmented-Lagrangian rounds (sharpening the smoothing each round).

    Returns the best point under the paper's accept rule (exact surrogates and constraints)
    among all evaluated ones, and the solver's state at the end (multipliers, L-BFGS pairs) -
    `warm`, a previous solve's state of the same problem shape, starts from there; with
    `carry_step` also its last accepted line-search step (the first trial is 3x it, at most 1:
    a replan whose scene moved otherwise backtracks from the full step every CPI). `first`: the
    pass `first_pass` made at `start` (then the solve starts from its x, with its smoothing scale, and
    the first L-BFGS evaluation reuses it).
    """
    start = problem.point(spec, start.w, start.p_tx, start.p_rx, start.surrogates)
    psi_scale = max(abs(float(start.surrogates.psi_eve)), 1.0)
    objective = problem.objective(
        spec, start, settings.smoothing(0, psi_scale), settings.margin, settings.penalty, move_positions, stats
    )
    pairs: tuple = ((), ())
    step = 1.0
    if warm is not None:
        objective.lam = {k: v.copy() for k, v in warm.multipliers.items()}
        pairs = warm.pairs
        step = warm.step
    x = problem.pack(start.w, start.p_tx, start.p_rx, move_positions) if first is None else first.x
    bounds = problem.bounds(move_positions)
    lower, upper = (bounds.lb, bounds.ub) if move_positions else (None, None)
    if first is not None and first.tape is not None:
        objective.primed = (first.x, first.v, first.factor, start.w, start.p_tx, start.p_rx, first.tape)
    two_loop: TwoLoop | None = None  # numpy's (`lbfgs.two_loop_recursion`), or the compiled objective's twin
    if problem.compiled is not None:
        from maisac_ros.optim.gradient_kernel import two_loop_recursion

        two_loop = two_loop_recursion
    per_round = max(1, math.ceil(iterations / settings.rounds))
    done = 0
    for round_ in range(settings.rounds):
        budget = min(per_round, iterations - done)
        if budget <= 0:
            break
        objective.smoothing = settings.smoothing(round_, psi_scale)
        first_trial = min(1.0, 3.0 * step) if carry_step else None
        res = minimize_box(
            objective,
            x,
            lower,
            upper,
            budget,
            memory=settings.memory,
            pairs=pairs,
            first_trial=first_trial,
            two_loop=two_loop,
        )
        pairs, step = res.pairs, res.step
        done += res.nit
        objective.stats.iterations += res.nit
        x = res.x
        if round_ + 1 < settings.rounds:
            objective(x)  # the constraints at the round's result
            objective.update_multipliers()
            pairs = ((), ())  # a new objective: curvature from scratch
    # multipliers for a warm start of a similar solve, at the last evaluated point (the last step's)
    objective.update_multipliers()
    return objective.best, SolverState(dict(objective.lam), pairs, step)


@dataclass(frozen=True)
class SolverState:
    """What a stage solve leaves for a warm start of a similar one: multipliers by constraint group
    and the L-BFGS correction pairs (in the packed variables of the same DesignProblem shape)."""

    multipliers: dict
    pairs: tuple
    step: float = 1.0  # the last accepted line-search step (`LbfgsResult.step`)


# ----------------------------------------------------------------------------- schemes
def optimize_gradient(
    config: Config, scheme: str, rho: float, init: Design, starts: list[Design], progress=None
) -> tuple[Point, list, int]:
    """The stages of `scheme` (proposed | b2 | b3) by the gradient method.

    The stage sequence and the R starts are the paper method's (`optim.optimizer.optimize`); a stage
    runs ``optimizer.gradient.iterations[stage]`` L-BFGS iterations, and is skipped where
    ``optimizer.stage_iterations`` is 0 (as the paper's AO runs zero iterations there). B2's
    and B3's hard stage get the HC + EDD + BCP budgets together, as in the paper method.
    Returns the final point, the history (one row per stage solve) and the evaluation count.
    """
    settings = GradientSettings.from_config(config)
    problem = DesignProblem(config, init.code, rho, worlds=design_worlds(config))  # optimizer.robust's worlds
    ao = config.optimizer.stage_iterations
    it = {s: (settings.iterations[s] if ao[s] > 0 else 0) for s in AO_STAGES}
    history: list = []
    stats = StageStats()
    started = time.perf_counter()

    def run(
        name: str, point: Point, budget: int, spec: StageSpec | None = None, move: bool = True, start: int = 0
    ) -> Point:
        spec = stage_spec(name) if spec is None else spec
        if budget > 0:
            point, _ = solve_stage(problem, spec, point, settings, budget, move_positions=move, stats=stats)
        else:
            point = problem.point(spec, point.w, point.p_tx, point.p_rx, point.surrogates)
        s = point.surrogates
        history.append(
            {
                'stage': name,
                'start': start,
                'iteration': 1,
                'objective': point.phi,
                'search': point.search,
                'feasible': bool(point.violation <= 0),
                'psi_eve': float(s.psi_eve),
                'delta_dom': float(s.delta_dom),
                'delta_thr': float(s.delta_thr),
                'delta_pk': float(s.delta_pk),
                'sinr_bs': float(s.sinr_bs_true),
                'min_sinr_dl': float(np.min(s.sinr_dl)),
                'evaluations': stats.evaluations,
                'seconds': time.perf_counter() - started,
            }
        )
        if progress:
            progress(name, 1, point.phi)
        return point

    def first(d: Design, name: str) -> Point:
        return problem.point(stage_spec(name), d.w, d.p_tx, d.p_rx)

    hard_budget = it['hc'] + it['edd'] + it['bcp']
    if scheme == 'b3':
        return run('b3', first(init, 'b3'), hard_budget, move=False), history, stats.evaluations
    name0 = 'mws' if scheme == 'proposed' else 'b2_mws'
    best = None
    for r, d in enumerate(starts):
        point = run(name0, first(d, name0), it['mws'], start=r)
        if best is None or better(point.search, point.violation, best.search, best.violation):
            best = point
    assert best is not None  # R >= 1 starts
    point = best
    if scheme == 'b2':
        return run('b2', point, hard_budget), history, stats.evaluations
    point = run('hc', point, it['hc'])
    point = run('edd', point, it['edd'])
    point = run('bcp', point, it['bcp'], spec=stage_spec('bcp', preserve_floors(point.surrogates, config)))
    return point, history, stats.evaluations


# ----------------------------------------------------------------------------- warm replan
@dataclass(frozen=True)
class ReplanResult:
    """A warm replan: the new design (or None when no feasible point was found) and its cost.

    design : Design | None    feasible in the new scene by the exact accept rule, else None
    point : Point             the best point (its exact surrogates); the start if nothing better
    state : SolverState       multipliers and L-BFGS pairs: pass it to the next replan
    evaluations : int         objective + gradient evaluations
    seconds : float           wall time of the replan (model build, solve, exact check)
    problem : DesignProblem   the scene's problem: pass it to the next replan (constants reused)
    """

    design: Design | None
    point: Point
    state: SolverState
    evaluations: int
    seconds: float
    problem: DesignProblem | None = None


def replan(
    previous: Design,
    config: Config,
    stage: str = 'bcp',
    iterations: int = 3,
    state: SolverState | None = None,
    config_sha256: str | None = None,
    move_positions: bool = True,
    scheme: str | None = None,
    restore_rounds: int = 2,
    kernel: DDKernel | None = None,
    problem: DesignProblem | None = None,
) -> ReplanResult:
    """Warm replan for a new scene (moved target/users, a new Eve grid): `iterations` L-BFGS
    iterations of `stage` from `previous`, in one augmented-Lagrangian round at `replan_penalty`
    (`move_positions` False: W only, as B3 or the paper method's ``warm_max_sweeps: 0``); the
    design is labelled `scheme` (default: the previous design's); `kernel` is the code's DD
    kernel if the caller keeps one (the code does not change from CPI to CPI); `problem` the last
    replan's (`ReplanResult.problem`): what of its constants the scene's motion does not change is
    reused (`SurrogateModel.build`'s and `DesignProblem`'s ``previous``; the same numbers).

    As the paper method's warm start (`optimize(..., init=previous)` with only `stage` budgeted),
    BCP's preserve floors are the previous design's metrics in the new scene. `state` (the last
    replan's) carries the multipliers, the L-BFGS curvature and the last line-search step from CPI
    to CPI: the scene moves little, so the previous curvature is a good first guess and steps are
    rarely backtracked. With `state` the start is the previous design as the solver packs it, and
    its maps are computed once for its exact surrogates and the solve's first evaluation
    (`first_pass`); without, the previous design's own exact pass comes first, as in a stage.
    The returned design meets every constraint of the new scene ((1a)-(1e), power, SINR_BS,
    SINR_DL, the floors; exact accept rule). When no point of the first `iterations` is
    feasible (the motion pushed `previous` out of the feasible set), up to `restore_rounds` more
    chunks of `iterations` follow from the least infeasible point; `design` is None when none of
    them restores feasibility.
    """
    started = time.perf_counter()
    base = GradientSettings.from_config(config)
    settings = replace(base, rounds=1, penalty=base.replan_penalty)
    last_model = None if problem is None else problem.model
    model = SurrogateModel.build(config, previous.code, kernel, previous=last_model)
    problem = DesignProblem(config, previous.code, previous.rho, model, previous=problem)
    # a warm chain (a state from the last CPI): the start evaluated once for the start point and the
    # first L-BFGS evaluation; without one, the previous design's own exact pass first, as in a stage
    first = first_pass(problem, stage, previous, settings, move_positions) if state is not None else None
    if first is not None:
        start = first.point
    else:
        start = problem.point(stage_spec(stage), previous.w, previous.p_tx, previous.p_rx)
    spec = stage_spec(stage, preserve_floors(start.surrogates, config)) if stage == 'bcp' else stage_spec(stage)
    stats = StageStats()
    point = start
    # the first chunk from the previous design; restoration: a start the scene's motion pushed out
    # of the feasible set gets up to `restore_rounds` more, each from the least infeasible point so far
    for chunk in range(1 + restore_rounds):
        if chunk and point.violation <= 0:
            break
        point, state = solve_stage(
            problem,
            spec,
            point,
            settings,
            iterations,
            move_positions=move_positions,
            stats=stats,
            warm=state,
            carry_step=True,
            first=first if chunk == 0 else None,
        )
    assert state is not None  # the first chunk always runs
    design = None
    if point.violation <= 0 and problem.geometry_terms(point.p_tx, point.p_rx, 0.0)[1]:
        design = replace(
            previous,
            w=point.w,
            p_tx=point.p_tx,
            p_rx=point.p_rx,
            scheme=previous.scheme if scheme is None else scheme,
            config_sha256=previous.config_sha256 if config_sha256 is None else config_sha256,
            metrics={},
        )
    return ReplanResult(design, point, state, stats.evaluations, time.perf_counter() - started, problem)

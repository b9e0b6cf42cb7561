"""Warm replans per CPI: the next design of a chain from the previous one, in the new scene.

The optimizer node and `benchmarks/bench_replan.py` both call `WarmReplanner.next`, so the
latency the benchmark prints is the node's. Two methods (`WarmReplanner.method`, default the
config's ``optimizer.method``; the optimizer node's ``replan_method``, default gradient):

* paper: ``optim.optimizer.optimize(config_k, scheme, rho, seed, init=previous)`` with the small
  per-CPI stage budget of `WarmBudget` (one AO iteration of the warm stage, Powell maxiter 10,
  one position sweep by default): the paper's AO as a warm start;
* gradient: ``gradient_method.replan`` (a few L-BFGS iterations of the warm stage; multipliers
  and curvature carried from CPI to CPI).

Either way a design is used only if ``model.design.design_report`` finds it feasible in the new scene;
otherwise the previous design is kept (re-reported in the new scene) and counted as a fallback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from maisac_ros.config import AO_STAGES, Config
from maisac_ros.model.ddmap import DDKernel
from maisac_ros.model.design import Design, design_report
from maisac_ros.optim.gradient_method import DesignProblem, SolverState, replan
from maisac_ros.optim.optimizer import OptimizerOptions, optimize

__all__ = ['REPLAN_METHODS', 'WarmBudget', 'WarmReplanner', 'WarmStep']

#: The methods of a warm replan (`WarmReplanner.method`).
REPLAN_METHODS = ('gradient', 'paper')


@dataclass(frozen=True)
class WarmBudget:
    """Per-CPI budget (the optimizer node's ``warm_*`` parameters).

    stage : str                 the AO stage run per CPI (the proposed scheme; B2/B3 run their own)
    iterations : int            paper: AO iterations of `stage`
    powell_maxiter : int        paper: Powell iterations per beam update
    max_sweeps : int            paper: position sweeps per AO iteration; 0 = W only (both methods)
    gradient_iterations : int   gradient: L-BFGS iterations
    """

    stage: str = 'bcp'
    iterations: int = 1
    powell_maxiter: int = 10
    max_sweeps: int = 1
    gradient_iterations: int = 3


@dataclass(frozen=True)
class WarmStep:
    """One replan: the design in force for the CPI, whether it is new, why not, and its cost."""

    design: Design
    fresh: bool
    seconds: float  # wall time
    cpu_seconds: float  # this process's CPU time (what the host's other load does not inflate)
    reason: str = ''  # why the previous design was kept ('' when fresh)


@dataclass
class WarmReplanner:
    """The warm replans of one design chain (scheme, rho, seed) under `config`'s method."""

    config: Config
    scheme: str
    rho: float
    seed: int
    budget: WarmBudget = field(default_factory=WarmBudget)
    method: str = ''  # one of REPLAN_METHODS; '' = the config's optimizer.method
    state: SolverState | None = None  # gradient: carried from CPI to CPI
    kernel: DDKernel | None = None  # the chain's probing code's DD kernel, built once
    problem: DesignProblem | None = None  # gradient: the last replan's problem (its constants reused)
    replans: int = 0
    fallbacks: int = 0

    def __post_init__(self) -> None:
        self.method = self.method or self.config.optimizer.method

    def warm_config(self, config_k: Config) -> Config:
        """config_k with the paper method's per-CPI stage budget (R = 1, only `stage` iterated)."""
        b = self.budget
        iters = {s: (b.iterations if s == b.stage else 0) for s in AO_STAGES}
        return replace(
            config_k,
            optimizer=replace(
                config_k.optimizer, stage_iterations=iters, random_starts=1, powell_maxiter=b.powell_maxiter
            ),
        )

    def next(self, previous: Design, config_k: Config) -> WarmStep:
        """The design for a CPI whose scene is `config_k`, warm-started from `previous`."""
        started, cpu = time.perf_counter(), time.process_time()
        self.replans += 1
        if self.kernel is None or not np.array_equal(self.kernel.code, previous.code):
            self.kernel = DDKernel.build(previous.code, config_k.scenario)
            self.problem = None
        b = self.budget
        candidate = None
        if self.method == 'gradient':
            stage = {'proposed': b.stage, 'b2': 'b2', 'b3': 'b3'}[self.scheme]
            result = replan(
                previous,
                config_k,
                stage,
                b.gradient_iterations,
                self.state,
                config_sha256=previous.config_sha256,
                move_positions=self.scheme != 'b3' and b.max_sweeps > 0,
                scheme=self.scheme,
                kernel=self.kernel,
                problem=self.problem,
            )
            self.state, self.problem = result.state, result.problem
            candidate = result.design
            exact = result.point.surrogates  # the candidate's exact surrogates in config_k
            reason = 'no feasible point in the warm iterations'
        else:
            opts = OptimizerOptions(max_sweeps=b.max_sweeps, move_positions=b.max_sweeps > 0)
            candidate = optimize(self.warm_config(config_k), self.scheme, self.rho, self.seed, opts=opts, init=previous)
            exact, reason = None, ''
        if candidate is not None:
            report = design_report(candidate, config_k, self.kernel, exact)
            if report['feasible']:
                return WarmStep(
                    candidate.with_metrics({**candidate.metrics, **report}),
                    True,
                    time.perf_counter() - started,
                    time.process_time() - cpu,
                )
            reason = 'warm-start iterate infeasible: ' + str({k: v for k, v in report['violations'].items() if v})
        self.fallbacks += 1
        kept = previous.with_metrics(design_report(previous, config_k, self.kernel))
        return WarmStep(kept, False, time.perf_counter() - started, time.process_time() - cpu, reason)

"""optimizer (console script and module): the design in force, once per CPI.

The first design comes from the full AO of ``scheme`` at ``rho`` (``initial_budget: full``, with
the config's ``optimizer.method``), from the seeded initialisation (``init``: benchmark 1,
instant), or from ``design_file``. Then, if ``reoptimize``, every CPI's design is a warm replan of
the previous one for the scene of that CPI as the BS knows it (target and users moved at constant
velocity, Eve only through her uncertainty region), by ``replan_method``: ``gradient`` (default:
``optim.gradient_method.replan``, ``warm_gradient_iterations`` L-BFGS iterations of ``warm_stage``,
milliseconds; multipliers and curvature carry over from CPI to CPI) or ``paper`` (the paper's AO as
a warm start with the small ``warm_*`` stage budget: 0.3 s on a quiet host, seconds on a slow one).
At shutdown the node logs how many replans kept the previous design, how many were late, and the
replans' latency.

A design is published only if it satisfies every constraint (``design_report(...)['feasible']``);
an infeasible warm-start iterate is discarded and the previous feasible design republished.
Designs go out on /maisac/design (transient-local) with ``valid_from_cpi``: design 0 at
start-up, design k+1 when bs_tx starts CPI k (its probing reference arrives). In lockstep the
next design is computed ahead, so the chain D_0, D_1, ... is deterministic for a seed as long as
no replan is late.

Replan deadline (``replan_deadline_s``, 0 = none; a real radar cannot wait for its optimiser): a
replan still running ``replan_deadline_s`` after its design was due (lockstep: since bs_tx started
the CPI before; free timing: since the replan was asked for) is late. The design in force is then
re-sent with ``held: true``, valid from the next CPI, which goes out with it (bs_tx marks the CPI's
references, every consumer its CpiStatus ``design_held``, the summary counts those CPIs); the late
design is used from the next CPI that has none, and the chain goes on from it.

Designs are computed in a worker thread that announces its work on /maisac/activity
(`maisac_ros.ros.activity`: what it computes, its stage and iteration, its CPU time), so a long
full AO or replan reads as busy, not stalled. In free timing a design that cannot change
(``reoptimize: false`` or B1, static scene) is published once: the node then does not follow the
CPIs at all.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

import numpy as np
from maisac_msgs.msg import Design as DesignMsg
from maisac_msgs.msg import ProbingReference

from maisac_ros.config import AO_STAGES, Config
from maisac_ros.graph import topics
from maisac_ros.graph.params import Param, motion_params
from maisac_ros.model.design import SCHEMES, Design, design_matches, design_mismatch, design_report, initial_design
from maisac_ros.model.scene import SceneMotion
from maisac_ros.optim.optimizer import ao_iterations, optimize
from maisac_ros.optim.warm import REPLAN_METHODS, WarmBudget, WarmReplanner
from maisac_ros.ros.activity import Activity
from maisac_ros.ros.convert import design_to_msg, stamp_from_seconds
from maisac_ros.ros.node import EmulatorNode, run_node
from maisac_ros.storage.design_file import load_design
from maisac_ros.storage.design_times import design_time_key, record_design_time

PARAMS = (
    Param('scheme', 'proposed', 'design scheme', choices=SCHEMES),
    Param('rho', 0.5, 'area ratio A_r / A_t', lo=1e-3, hi=100.0),
    Param('design_seed', -1, 'optimiser seed; -1 = optimizer.seed of the config', lo=-1, hi=2**63 - 1),
    Param(
        'design_file',
        '',
        "first design from this .npz (docs/model.md §8); '' = compute it (initial_budget)",
        path='in',
    ),
    Param(
        'initial_budget',
        'full',
        'first design: full = the whole AO of scheme; init = the seeded initialisation (benchmark 1) as is',
        choices=('full', 'init'),
    ),
    Param('reoptimize', True, 'warm-start a new design every CPI; false = keep the first design'),
    Param(
        'replan_method',
        'gradient',
        'warm replan per CPI: gradient (L-BFGS, milliseconds) | paper (the AO with the warm_* budget)',
        choices=REPLAN_METHODS,
    ),
    Param(
        'replan_deadline_s',
        1.0,
        'a replan still running this long after its design was due is late: the CPI goes out with the '
        'design in force (held, counted); 0 = wait for every replan [s]',
        lo=0.0,
        hi=3600.0,
    ),
    Param('warm_stage', 'bcp', 'the AO stage run per CPI', choices=AO_STAGES),
    Param('warm_iterations', 1, 'replan_method paper: AO iterations of warm_stage per CPI', lo=1, hi=1000),
    Param('warm_powell_maxiter', 10, 'replan_method paper: Powell iterations per beam update', lo=1, hi=100000),
    Param('warm_max_sweeps', 1, 'position sweeps per replan (paper: per AO iteration); 0 = W only', lo=0, hi=1000),
    Param(
        'warm_gradient_iterations',
        3,
        'replan_method gradient: L-BFGS iterations per CPI',
        lo=1,
        hi=100000,
    ),
    Param('require_feasible', True, 'exit 1 if the first design breaks a constraint'),
    *motion_params(with_eve=False),
)

#: What to do when the first design breaks a constraint and ``require_feasible`` is true.
REQUIRE_FEASIBLE_HINT = (
    'choose another rho, scheme or design file, or run it anyway: maisac launch/demo --allow-infeasible '
    '(= -p optimizer.require_feasible=false; ros2 run: -p require_feasible:=false)'
)


def design_seed(values: Any, config: Config) -> int:
    """The optimiser seed: ``design_seed``, or the config's ``optimizer.seed`` when it is -1."""
    return config.optimizer.seed if values.design_seed < 0 else int(values.design_seed)


def instant_first_design(values: Any, config: Config, from_file: Design | None) -> tuple[Design, str] | None:
    """The first design when it needs no AO - the loaded ``design_file`` or the seeded
    initialisation (``initial_budget: init`` or scheme b1) - and how it was made; None for a full AO.
    (The node's first design and `maisac launch`'s check before the graph starts.)"""
    if from_file is not None:
        return from_file, f'from {values.design_file}'
    if values.initial_budget == 'init' or values.scheme == 'b1':
        return initial_design(config, values.rho, design_seed(values, config)), 'initialisation (B1)'
    return None


def broken_constraints(design: Design, config: Config) -> dict[str, list]:
    """{constraint: violations} of a design under ``config`` (empty: feasible)."""
    report = design_report(design, config)
    return {k: v for k, v in report['violations'].items() if v}


class Optimizer(EmulatorNode):
    """Designs are computed in a worker thread (a full AO takes ~10 s, a paper warm start ~0.3 s on a
    quiet host), so the executor stays responsive (Ctrl-C, discovery, the replan deadline); a 10 ms
    timer publishes what it produced."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__('optimizer', PARAMS, **node_kwargs)
        self.seed = design_seed(self.params, self.config)
        self.motion = SceneMotion.from_params(self.config, self.params, 'optimizer')
        self.warm = WarmReplanner(
            self.config,
            self.params.scheme,
            self.params.rho,
            self.seed,
            WarmBudget(
                stage=self.params.warm_stage,
                iterations=self.params.warm_iterations,
                powell_maxiter=self.params.warm_powell_maxiter,
                max_sweeps=self.params.warm_max_sweeps,
                gradient_iterations=self.params.warm_gradient_iterations,
            ),
            method=self.params.replan_method,
        )
        self.design_file = None
        if self.params.design_file:
            self.design_file = load_design(self.params.design_file, self.config)  # bad file: exit 2
            if not design_matches(self.design_file, self.config):
                self.get_logger().warning(design_mismatch(self.params.design_file, self.design_file, self.config))
        self.pub = self.publisher(topics.DESIGN)
        # Free timing with a design that cannot change (no re-optimisation, or B1, in a static
        # scene): design 0 is all there is to publish, so the node need not follow the CPIs.
        self.fixed = (
            self.params.timing == 'free'
            and (not self.params.reoptimize or self.params.scheme == 'b1')
            and self.motion.static
        )
        if not self.fixed:
            self.subscription(topics.PROBING_REFERENCE, self.on_ref)
        self.current: Design | None = None  # the design last published
        self.last_valid = -1  # its valid_from_cpi
        self.latest_ref = -1  # the last CPI bs_tx started
        self.ready: dict[int, Design] = {}  # computed, not yet published: valid_from_cpi -> design
        self.job: int | None = None  # the CPI the worker is computing a design for
        self.due_since: float | None = None  # when the design the worker computes became due
        self.held_cpis: list[int] = []  # CPIs that went out with a held design (a late replan)
        self.late = 0  # replans that missed the deadline
        self._msg_cache: tuple[str, DesignMsg] | None = None
        self.replan_seconds: list[float] = []  # each warm replan's wall time (next_design)
        self.fresh = 0  # published designs with a new W / trajectories
        self._jobs: queue.Queue = queue.Queue()
        self._results: queue.Queue = queue.Queue()
        self._worker = threading.Thread(target=self._work, name='designs', daemon=True)
        self._worker.start()
        self._request(0, None)
        self.timer = self.create_timer(0.01, self.on_timer)

    # --- worker thread ---------------------------------------------------------------
    def _request(self, k: int, previous: Design | None) -> None:
        self.job = k
        if previous is not None and self.params.timing != 'lockstep':
            self.due_since = time.monotonic()  # free timing: due as soon as it is asked for
        self._jobs.put((k, previous))

    def _work(self) -> None:
        while True:
            k, previous = self._jobs.get()
            if k < 0:
                return
            result: Design | str | Exception
            try:
                result = self.first_design() if previous is None else self.next_design(previous, k)
            except Exception as exc:
                result = exc
            self._results.put((k, result))

    def first_design(self) -> Design | str:
        t, cpu = time.monotonic(), time.process_time()
        instant = instant_first_design(self.params, self.config, self.design_file)
        if instant is not None:
            design, how = instant
        else:
            what = (
                f'first design: full AO of {self.params.scheme} at rho={self.params.rho:g} '
                f'({self.config.optimizer.method} method, seed {self.seed})'
            )
            self.get_logger().info(what + ' ...')
            with self.activity.busy(what, cpi=0) as activity:
                design = optimize(
                    self.config,
                    self.params.scheme,
                    self.params.rho,
                    self.seed,
                    progress=_progress_to(activity, ao_iterations(self.config, self.params.scheme)),
                )
            key = design_time_key(self.params.scheme, self.params.rho, self.config)
            record_design_time(key, time.monotonic() - t, time.process_time() - cpu)
            how = f'full AO of {self.params.scheme}'
        design = design.with_metrics({**design.metrics, **design_report(design, self.config)})
        if not design.metrics['feasible']:
            bad = {k: v for k, v in design.metrics['violations'].items() if v}
            text = f'first design ({how}) breaks constraints: {bad}'
            if self.params.require_feasible:
                return f'{text}; require_feasible is true: {REQUIRE_FEASIBLE_HINT}'
            self.get_logger().warning(text)
        self.get_logger().info(f'design 0 {design.content_id}: {how}, {time.monotonic() - t:.1f} s')
        return design

    def next_design(self, previous: Design, k: int) -> Design:
        """The design for CPI k: a warm start from ``previous`` in CPI k's scene, or ``previous``."""
        config_k = self.motion.config_at(self.config, k)
        if not self.params.reoptimize or self.params.scheme == 'b1':
            if self.motion.static:
                return previous
            return previous.with_metrics(design_report(previous, config_k))
        with self.activity.busy(f'replan of the design for CPI {k} ({self.warm.method})', cpi=k):
            step = self.warm.next(previous, config_k)
        self.replan_seconds.append(step.seconds)
        if step.fresh:
            self.get_logger().debug(f'design {k}: warm start in {step.seconds * 1e3:.1f} ms')
        else:
            self.get_logger().warning(f'design {k}: {step.reason}; keeping the previous one')
            if not step.design.metrics['feasible']:
                self.get_logger().warning(f'design {k}: the previous design is infeasible in this scene too')
        return step.design

    # --- executor thread -------------------------------------------------------------
    def on_ref(self, msg: ProbingReference) -> None:
        if not self.admit(msg.run_id, topics.PROBING_REFERENCE):
            return
        self.latest_ref = max(self.latest_ref, int(msg.cpi))
        if self.params.timing == 'lockstep' and self.due_since is None and self.latest_ref >= self.last_valid >= 0:
            self.due_since = time.monotonic()  # bs_tx started CPI last_valid: design last_valid + 1 is due
        self.on_timer()

    def on_timer(self) -> None:
        while not self._results.empty():
            k, result = self._results.get()
            self.job = None
            if isinstance(result, BaseException):
                self.get_logger().error(f'design {k} failed: {type(result).__name__}: {result}')
                self.exit_code = 1
                return
            if isinstance(result, str):
                self.get_logger().error(result)
                self.exit_code = 1
                return
            if k <= self.last_valid:  # late: its CPI went out with a held design
                k = self.last_valid + 1
                self.get_logger().info(f'the late replan is in: used from CPI {k}')
            self.ready[k] = result
        if self.current is None:
            if 0 in self.ready:
                self.publish(self.ready.pop(0), 0)
                self._ahead()
                if self.fixed:
                    self.timer.cancel()
            return
        self._check_deadline()
        target = self.latest_ref + 1  # bs_tx started CPI latest_ref: design for the next
        if target <= self.last_valid:
            return
        if self.params.timing == 'lockstep':
            k = self.last_valid + 1  # the deterministic chain D_0, D_1, ...
            if k in self.ready:
                self.publish(self.ready.pop(k), k)
                self._ahead()
        elif self.job is None:  # free: the latest design, for the CPI to come
            if self.ready:
                k = max(self.ready)
                design = self.ready.pop(k)
                self.ready.clear()
                self.publish(design, max(k, self.last_valid + 1))
            if self.latest_ref + 1 > self.last_valid:
                self._request(self.latest_ref + 1, self.current)

    def _check_deadline(self) -> None:
        """A replan still running ``replan_deadline_s`` after its design was due is late: re-send
        the design in force, held, for the next CPI (lockstep: the one bs_tx waits for)."""
        deadline = self.params.replan_deadline_s
        if not deadline or self.job is None or self.due_since is None or self.current is None:
            return
        if time.monotonic() - self.due_since < deadline:
            return
        if self.params.timing == 'lockstep':
            k = self.last_valid + 1
            if k in self.ready or self.latest_ref < self.last_valid:
                return
        else:
            k = max(self.latest_ref + 1, self.last_valid + 1)
        self.late += 1
        self.held_cpis.append(k)
        self.get_logger().warning(
            f'the replan for CPI {self.job} missed its {deadline:g} s deadline '
            f'({time.monotonic() - self.due_since:.1f} s): CPI {k} goes out with the design in force '
            f'(held; {self.late} late so far)',
        )
        self.due_since = None  # counted once; the late design is used when it is in
        self.publish(self.current, k, held=True)

    def _ahead(self) -> None:
        """Lockstep: compute the next design now, so it is ready when CPI k starts."""
        if self.params.timing == 'lockstep' and self.exit_code is None:
            self.due_since = time.monotonic() if self.latest_ref >= self.last_valid else None
            self._request(self.last_valid + 1, self.current)

    def publish(self, design: Design, k: int, held: bool = False) -> None:
        """Publish ``design`` as valid from CPI k (``held``: the design in force, re-sent because
        the replan for k is late). An unchanged design (same id and metrics) is re-sent only in
        lockstep, where bs_tx waits for "design k" every CPI, or held."""
        sc = self.config.scenario
        design_id = design.content_id
        same_id = self._msg_cache is not None and self._msg_cache[0] == design_id
        same = same_id and self.current is not None and self.current.metrics == design.metrics
        self.current, self.last_valid = design, k
        self.fresh += not same_id
        if not held:
            self.due_since = None
        if same and self.params.timing != 'lockstep' and not held:
            return
        if same:
            assert self._msg_cache is not None  # set with self.current
            msg = self._msg_cache[1]
            msg.valid_from_cpi = k
            msg.run_id = self.run_gate.run_id  # an unbound optimizer may have joined a run since
            msg.header.stamp = stamp_from_seconds(k * sc.n_pulses * sc.pri_s)
        else:
            msg = design_to_msg(
                design,
                valid_from_cpi=k,
                stamp_s=k * sc.n_pulses * sc.pri_s,
                design_id=design_id,
                run_id=self.run_gate.run_id,
            )
            self._msg_cache = (design_id, msg)
        msg.held = held
        self.pub.publish(msg)

    def shutdown(self) -> None:
        self._jobs.put((-1, None))  # a running AO is abandoned: the thread is a daemon
        if self.replan_seconds:
            ms = np.array(self.replan_seconds) * 1e3
            deadline = self.params.replan_deadline_s
            self.get_logger().info(
                f'{self.warm.method} warm replans: {ms.size} ({self.warm.fallbacks} kept the previous '
                f'design; {self.late} missed the {deadline:g} s deadline: CPIs {self.held_cpis[:20]} held); '
                f'{self.fresh - 1} new designs published after design 0, for {self.latest_ref + 1} CPIs '
                f'started; replan median {np.median(ms):.2f} ms, p90 {np.percentile(ms, 90):.2f} ms, '
                f'max {ms.max():.2f} ms'
            )
        super().shutdown()


def _progress_to(activity: Activity, total: int):
    """The optimiser's progress callback (stage, iteration, objective) -> the activity's detail:
    the AO iteration it has reached of at most ``total`` (the gradient method: stages)."""
    done = [0]

    def progress(stage: str, iteration: int, objective: float) -> None:
        done[0] += 1
        activity.detail = (
            f'AO iteration {done[0]} of at most {total} (stage {stage} {iteration}, objective {objective:.4g})'
        )

    return progress


def main(argv: list[str] | None = None) -> int:
    return run_node(Optimizer, argv, 'optimizer')


if __name__ == '__main__':
    raise SystemExit(main())

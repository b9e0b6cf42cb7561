"""A small projected L-BFGS for box-bounded smooth problems of a few hundred variables.

scipy's L-BFGS-B costs ~0.3-0.5 ms per iteration in its driver for n ~ 400 (measured here:
more than the design objective and its gradient together); this one is ~40 us: the two-loop
recursion on the free variables, a projected Armijo backtracking line search, and the
variables at a bound whose gradient pushes outward held fixed for the iteration
(Bertsekas' projected quasi-Newton). Good enough for the design stages, whose bounds (the MA
regions) are active on few coordinates.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ['LbfgsResult', 'TwoLoop', 'minimize_box', 'two_loop_recursion']


@dataclass(frozen=True)
class LbfgsResult:
    """x, f(x), iterations, evaluations, converged (projected gradient < gtol), and the correction
    pairs (s, y) held at the end: a warm start of the next, similar problem (a replan) reuses them."""

    x: np.ndarray
    fun: float
    nit: int
    nfev: int
    converged: bool
    pairs: tuple = ((), ())
    step: float = 1.0  # the last accepted step, as a fraction of its L-BFGS step


#: (projected gradient (n,), s pairs, y pairs, 1 / (s . y) per pair, first_step) -> direction (n,)
TwoLoop = Callable[[np.ndarray, list, list, list, float], np.ndarray]


def two_loop_recursion(pg: np.ndarray, s_hist: list, y_hist: list, rho_hist: list, first_step: float) -> np.ndarray:
    """L-BFGS's two-loop recursion: -H pg for the inverse-Hessian estimate H of the pairs (oldest
    first), scaled by the last pair's s.y / y.y; without pairs -pg scaled to max-norm first_step."""
    d = -pg
    alphas = []
    for s, y, r in zip(reversed(s_hist), reversed(y_hist), reversed(rho_hist), strict=True):
        a = r * float(s @ d)
        alphas.append(a)
        d -= a * y
    if s_hist:
        d *= float(s_hist[-1] @ y_hist[-1]) / float(y_hist[-1] @ y_hist[-1])
    else:
        d *= first_step / max(float(np.max(np.abs(d))), 1e-300)
    for (s, y, r), a in zip(zip(s_hist, y_hist, rho_hist, strict=True), reversed(alphas), strict=True):
        b = r * float(y @ d)
        d += (a - b) * s
    return d


def minimize_box(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray]],
    x0: np.ndarray,
    lower: np.ndarray | None,
    upper: np.ndarray | None,
    maxiter: int,
    memory: int = 10,
    first_step: float = 0.1,
    gtol: float = 1e-9,
    max_backtracks: int = 20,
    pairs: tuple = ((), ()),
    first_trial: float | None = None,
    two_loop: TwoLoop | None = None,
) -> LbfgsResult:
    """Minimise fun (value, gradient) over lower <= x <= upper from x0.

    Parameters
    ----------
    fun : x (n,) -> (float, (n,) gradient)
    x0 : (n,)                  start (projected onto the box first)
    lower, upper : (n,) | None bounds (+-inf allowed); None = unbounded
    maxiter : int              iterations (each one accepted step; a step costs >= 1 evaluation)
    memory : int               stored correction pairs
    first_step : float         max-norm of the first step (no curvature known yet)
    gtol : float               stop when the projected gradient's max-norm is below it
    pairs : (s list, y list)   correction pairs to start from (`LbfgsResult.pairs` of a similar problem)
    first_trial : float | None None: every line search starts from the full L-BFGS step (1); a
                               float: the first one starts there and each later one from 3x the
                               last accepted step (at most 1) - a warm replan passes 3x the last
                               accepted step of the previous, similar problem (`LbfgsResult.step`)
    two_loop : TwoLoop | None  the search direction from the projected gradient and the pairs;
                               None = `two_loop_recursion` (numpy; a compiled objective passes its
                               compiled twin, `optim.gradient_kernel.two_loop_recursion`)
    """
    two_loop = two_loop_recursion if two_loop is None else two_loop
    lo = np.full(x0.size, -np.inf) if lower is None else lower
    hi = np.full(x0.size, np.inf) if upper is None else upper
    x = np.clip(x0, lo, hi)
    f, g = fun(x)
    nfev = 1
    s_hist: list[np.ndarray] = list(pairs[0])[-memory:]
    y_hist: list[np.ndarray] = list(pairs[1])[-memory:]
    rho_hist: list[float] = [1.0 / float(s @ y) for s, y in zip(s_hist, y_hist, strict=True)]
    nit = 0
    converged = False
    accepted_step = 1.0 if first_trial is None else first_trial / 3.0
    for nit in range(1, maxiter + 1):
        at_lo, at_hi = x <= lo, x >= hi
        fixed = (at_lo & (g > 0)) | (at_hi & (g < 0))
        pg = np.where(fixed, 0.0, g)
        if np.max(np.abs(pg), initial=0.0) < gtol:
            converged = True
            nit -= 1
            break
        d = two_loop(pg, s_hist, y_hist, rho_hist, first_step)
        d[fixed] = 0.0
        slope = float(g @ d)
        if slope >= 0:  # not a descent direction: restart from steepest descent
            s_hist.clear()
            y_hist.clear()
            rho_hist.clear()
            d = -pg * (first_step / max(float(np.max(np.abs(pg))), 1e-300))
            slope = float(g @ d)
        step = 1.0 if first_trial is None else min(1.0, 3.0 * accepted_step)
        for _ in range(max_backtracks):
            x_new = np.clip(x + step * d, lo, hi)
            f_new, g_new = fun(x_new)
            nfev += 1
            if f_new <= f + 1e-4 * float(g @ (x_new - x)) and np.isfinite(f_new):
                break
            step *= 0.3
        else:
            break  # no decrease along d: a (local) minimum to tolerance
        accepted_step = step
        s_vec, y_vec = x_new - x, g_new - g
        sy = float(s_vec @ y_vec)
        if sy > 1e-12 * float(np.sqrt((s_vec @ s_vec) * (y_vec @ y_vec))):
            s_hist.append(s_vec)
            y_hist.append(y_vec)
            rho_hist.append(1.0 / sy)
            if len(s_hist) > memory:
                s_hist.pop(0)
                y_hist.pop(0)
                rho_hist.pop(0)
        x, f, g = x_new, f_new, g_new
    return LbfgsResult(x, float(f), nit, nfev, converged, (tuple(s_hist), tuple(y_hist)), accepted_step)

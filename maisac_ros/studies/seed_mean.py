"""A quantity's mean over seeds and its standard error, counting the trials' noise and the seeds' spread.

Each seed s gives an estimate p_s (a Monte Carlo's share, a design metric) with a trial standard
error sigma_s (0 or unknown for a deterministic design metric). The mean is p_bar = (1/n) sum p_s.
As an estimate of the mean over designs (the optimiser's seeds are random initialisations),

    Var(p_bar) = Var_design(pi) / n + (trial noise of p_bar),

and the sample variance s^2 of the p_s estimates the first term plus, when the seeds' trials are
independent, the second: s^2 / n is unbiased. It is a noisy estimate with few seeds (two seeds
that agree by chance give ~0), while the trial noise is known: so the standard error is

    se = max( s / sqrt(n), trial se of p_bar ),

the trial se of p_bar being sqrt(sum sigma_s^2) / n when the seeds' Monte Carlos use independent
streams (`maisac robustness`: evaluation.seed + seed) and mean(sigma_s) when they share one stream
(`maisac sweep`: evaluation.seed for every task - common random numbers, so the noise does not
average out over seeds). One seed: its trial se.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ['mean_and_se']


def mean_and_se(
    values: Sequence[float], trial_se: Sequence[float] | None = None, independent: bool = True
) -> tuple[float, float]:
    """(mean, se) over seeds of `values` (n,), with the trial standard errors `trial_se` (n,) if known.

    independent : the seeds' Monte Carlos use independent streams (True) or one shared stream (False).
    se is nan for one seed without a trial se.
    """
    v = np.asarray(values, dtype=float)
    n = v.size
    if n == 0:
        raise ValueError('no values')
    mean = float(v.mean())
    spread = float(v.std(ddof=1) / np.sqrt(n)) if n > 1 else np.nan
    if trial_se is None:
        return mean, spread
    s = np.asarray(trial_se, dtype=float)
    trial = float(np.sqrt(np.sum(s**2)) / n) if independent else float(s.mean())
    return mean, trial if n == 1 else max(spread, trial)

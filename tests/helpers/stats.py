"""Statistics of sampled maps against their closed form."""

from __future__ import annotations

import numpy as np


def z_scores(samples, expected):
    """(mean - expected) / standard error of the mean, per bin: samples (T, ...) against expected (...)."""
    n = samples.shape[0]
    se = samples.std(axis=0, ddof=1) / np.sqrt(n)
    return (samples.mean(axis=0) - expected) / se

"""The break-point estimator (`studies.breakpoints`): exact crossings of known curves, and its
bootstrap standard error against the scatter of the estimate over many synthetic studies with a
known crossing."""

from __future__ import annotations

import numpy as np
import pytest

from maisac_ros.studies.breakpoints import break_point, first_crossing

X = np.array([0.0, 0.5, 1.0, 1.5, 2.0])


def test_first_crossing_of_known_curves():
    curves = np.array(
        [
            [0.9, 0.8, 0.6, 0.4, 0.1],  # below 0.5 between 1.0 and 1.5: 1.0 + 0.5 * (0.1 / 0.2)
            [0.4, 0.3, 0.3, 0.2, 0.1],  # already below at the first point
            [0.9, 0.9, 0.9, 0.9, 0.9],  # never
            [0.9, 0.4, 0.9, 0.1, 0.1],  # the first crossing counts, not a later one
            [0.9, 0.8, 0.5, 0.4, 0.1],  # at the level is not below it: between 1.0 and 1.5, at 1.0
        ]
    )
    got = first_crossing(X, curves, 0.5, 'below')
    np.testing.assert_allclose(got[[0, 1, 3, 4]], [1.25, 0.0, 0.5 * 0.4 / 0.5, 1.0])
    assert np.isnan(got[2])
    np.testing.assert_array_equal(first_crossing(X, curves, 0.5, 'below', categorical=True)[[0, 1, 3]], [1.5, 0, 0.5])
    # 'above' a level of 0 of a difference curve (P(true) proposed - b1)
    diff = np.array([-0.2, -0.1, 0.05, 0.1, 0.2])
    assert first_crossing(X, diff, 0.0, 'above') == pytest.approx(0.5 + 0.5 * 0.1 / 0.15)
    with pytest.raises(ValueError):
        first_crossing(X, diff, 0.0, 'across')


def test_break_point_of_one_seed_and_of_no_crossing():
    rng = np.random.default_rng(0)
    bp = break_point(X, [[0.9, 0.8, 0.6, 0.4, 0.1]], 0.5, 'below', rng)
    assert (bp.strength, bp.se, bp.seeds) == (1.25, None, 1) and 'one seed' in bp.method
    flat = np.full((4, 5), 0.9) + 0.01 * np.arange(4)[:, None]
    bp = break_point(X, flat, 0.5, 'below', rng)
    assert bp.strength is None and bp.se is None and bp.found == 0.0
    start = break_point(X, np.full((3, 5), 0.2), 0.5, 'below', rng)
    assert start.strength == 0.0 and start.at_start


def test_bootstrap_se_matches_the_scatter_of_the_estimate():
    """Synthetic studies with a known crossing: each seed's curve a shifted logistic (its design)
    plus noise with a part common to all strengths of the seed (common random numbers, which moves
    the crossing) and a part per strength. Over 300 studies of 10 seeds the estimate's mean is the
    truth (1.0, to the discretisation) and its standard deviation equals the mean reported se
    within 20 %."""
    rng = np.random.default_rng(12)
    x = np.linspace(0.0, 2.0, 9)

    def truth(v):
        return 1 / (1 + np.exp((v - 1.0) / 0.3))

    estimates, ses = [], []
    for _ in range(300):
        shift = rng.normal(0.0, 0.1, 10)
        common, own = rng.normal(size=(10, 1)), rng.normal(size=(10, x.size))
        curves = truth(x[None] - shift[:, None]) + 0.03 * (common + own) / np.sqrt(2)
        bp = break_point(x, curves, 0.5, 'below', rng, resamples=800)
        assert bp.found is not None and bp.found > 0.95
        estimates.append(bp.strength)
        ses.append(bp.se)
    scatter = np.std(estimates, ddof=1)
    assert abs(np.mean(estimates) - 1.0) < 3 * scatter / np.sqrt(300) + 0.01
    assert 0.8 < np.mean(ses) / scatter < 1.2, (np.mean(ses), scatter)

"""CFAR detectors against straightforward per-cell loops, closed-form Pfa, and Monte Carlo."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import gammaln

from maisac_ros.config import load_config
from maisac_ros.detectors.base import OUTCOMES, Detector, decide
from maisac_ros.detectors.cfar import CACFAR, GOCFAR, OSCFAR, ArgmaxDetector, ca_alpha, os_alpha, os_pfa, os_rank
from maisac_ros.errors import MaisacInputError

# --- independent reference: one cell at a time -----------------------------------------------


def training_cells(m, i, j, guard, training):
    """[(Δd, Δf, value)] of the training cells of cell (i, j), clipped at the edge."""
    (gd, gf), (td, tf) = guard, training
    n_d, n_f = m.shape
    out = []
    for a in range(n_d):
        for b in range(n_f):
            da, db = a - i, b - j
            inside = abs(da) <= gd + td and abs(db) <= gf + tf
            guard_cell = abs(da) <= gd and abs(db) <= gf
            if inside and not guard_cell:
                out.append((da, db, m[a, b]))
    return out


def ca_ref_alpha(n, pfa):
    return n * (pfa ** (-1.0 / n) - 1.0)


def os_ref_alpha(n, k, pfa):
    """Solve the Gamma-function form of the OS-CFAR Pfa by plain bisection."""

    def log_pfa(a):  # Γ(N+1) Γ(N-k+1+a) / (Γ(N-k+1) Γ(N+1+a))
        return gammaln(n + 1) + gammaln(n - k + 1 + a) - gammaln(n - k + 1) - gammaln(n + 1 + a)

    lo, hi = 0.0, 1.0
    while log_pfa(hi) > math.log(pfa):
        hi *= 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if log_pfa(mid) > math.log(pfa) else (lo, mid)
    return 0.5 * (lo + hi)


def ref_threshold(kind, m, guard, training, pfa, split='delay'):
    eta = np.empty(m.shape)
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            cells = training_cells(m, i, j, guard, training)
            vals = [v for _, _, v in cells]
            n = len(vals)
            if kind == 'ca':
                eta[i, j] = ca_ref_alpha(n, pfa) * np.mean(vals) if n else np.inf
            elif kind == 'os':
                if n == 0:
                    eta[i, j] = np.inf
                    continue
                k = min(max(math.ceil(0.75 * n), 1), n)
                eta[i, j] = os_ref_alpha(n, k, pfa) * sorted(vals)[k - 1]
            else:
                halves = [[v for da, _, v in cells if da < 0], [v for da, _, v in cells if da > 0]]
                if split == 'both':
                    halves += [[v for _, db, v in cells if db < 0], [v for _, db, v in cells if db > 0]]
                terms = [ca_ref_alpha(len(h), pfa) * np.mean(h) for h in halves if h]
                eta[i, j] = max(terms) if terms else np.inf
    return eta


MAKERS = {
    'ca': lambda g, t, p, s: CACFAR(g, t, p),
    'os': lambda g, t, p, s: OSCFAR(g, t, p),
    'go': lambda g, t, p, s: GOCFAR(g, t, p, split=s),
}


@settings(max_examples=30, deadline=None)
@given(
    kind=st.sampled_from(sorted(MAKERS)),
    n_d=st.integers(1, 9),
    n_f=st.integers(1, 9),
    gd=st.integers(0, 2),
    gf=st.integers(0, 2),
    td=st.integers(0, 3),
    tf=st.integers(1, 3),
    pfa=st.sampled_from([1e-3, 1e-2, 0.1]),
    split=st.sampled_from(['delay', 'both']),
    seed=st.integers(0, 2**32 - 1),
)
def test_cfar_matches_per_cell_loop(kind, n_d, n_f, gd, gf, td, tf, pfa, split, seed):
    rng = np.random.default_rng(seed)
    maps = rng.exponential(size=(2, n_d, n_f))
    det = MAKERS[kind]((gd, gf), (td, tf), pfa, split)
    detected, eta = det.detect(maps)
    assert detected.shape == eta.shape == maps.shape
    for b in range(2):
        ref = ref_threshold(kind, maps[b], (gd, gf), (td, tf), pfa, split)
        np.testing.assert_allclose(eta[b], ref, rtol=1e-9)
        np.testing.assert_array_equal(detected[b], maps[b] > ref)


@pytest.mark.parametrize('kind', sorted(MAKERS))
def test_cfar_paper_grid_20_seeds(kind):
    """Defaults on the 7x7 DD grid, 20 seeded exponential maps with a planted peak."""
    for seed in range(20):
        rng = np.random.default_rng(seed)
        m = rng.exponential(size=(7, 7))
        m[rng.integers(7), rng.integers(7)] += 50.0
        det = MAKERS[kind]((1, 1), (2, 2), 1e-2, 'delay')
        detected, eta = det.detect(m)
        ref = ref_threshold(kind, m, (1, 1), (2, 2), 1e-2)
        np.testing.assert_allclose(eta, ref, rtol=1e-9)
        np.testing.assert_array_equal(detected, m > ref)


def test_leading_axes_are_batch():
    rng = np.random.default_rng(1)
    maps = rng.exponential(size=(3, 4, 7, 7))
    for det in (CACFAR(), OSCFAR(), GOCFAR(), GOCFAR(split='both'), ArgmaxDetector()):
        detected, eta = det.detect(maps)
        for idx in np.ndindex(3, 4):
            d1, e1 = det.detect(maps[idx])
            np.testing.assert_array_equal(detected[idx], d1)
            np.testing.assert_allclose(eta[idx], e1, rtol=1e-12)


def test_defaults():
    for cls in (CACFAR, OSCFAR, GOCFAR):
        det = cls()
        assert (det.guard, det.training, det.pfa) == ((1, 1), (2, 2), 1e-2)
    assert CACFAR().counts((7, 7))[3, 3] == 40
    assert CACFAR().counts((7, 7))[0, 0] == 12  # corner: clipped window, 16 - 4 guard


def test_names():
    assert [c.name for c in (CACFAR, OSCFAR, GOCFAR, ArgmaxDetector)] == ['ca_cfar', 'os_cfar', 'go_cfar', 'argmax']
    for cls in (CACFAR, OSCFAR, GOCFAR, ArgmaxDetector):
        assert issubclass(cls, Detector)


# --- scale factors ----------------------------------------------------------------------------


@pytest.mark.parametrize('n', [1, 5, 12, 40])
@pytest.mark.parametrize('pfa', [1e-3, 1e-2, 0.2])
def test_ca_alpha_closed_form(n, pfa):
    alpha = float(ca_alpha(n, pfa))
    # CA-CFAR with exponential cells: Pfa = (1 + alpha / N)^(-N)
    assert (1 + alpha / n) ** (-n) == pytest.approx(pfa, rel=1e-10)


@pytest.mark.parametrize('n', [1, 4, 12, 40])
@pytest.mark.parametrize('pfa', [1e-3, 1e-2, 0.2])
def test_os_alpha_against_gamma_form(n, pfa):
    k = os_rank(n)
    assert k == min(max(math.ceil(3 * n / 4), 1), n)
    alpha = os_alpha(n, k, pfa)
    assert os_pfa(alpha, n, k) == pytest.approx(pfa, rel=1e-9)
    assert alpha == pytest.approx(os_ref_alpha(n, k, pfa), rel=1e-8)


def test_os_pfa_k_equals_n_one_cell():
    # N = k = 1: Pfa = 1 / (1 + alpha)
    assert os_pfa(3.0, 1, 1) == pytest.approx(0.25)


# --- Monte Carlo false-alarm rate -----------------------------------------------------------


def _interior_rate(det, n_maps=20, size=64, seed=123):
    rng = np.random.default_rng(seed)
    maps = rng.exponential(size=(n_maps, size, size))
    detected, _ = det.detect(maps)
    r = max(det.guard[0] + det.training[0], det.guard[1] + det.training[1])
    return detected[:, r : size - r, r : size - r].mean()


@pytest.mark.parametrize('pfa', [1e-2, 1e-3])
def test_ca_cfar_empirical_pfa(pfa):
    rate = _interior_rate(CACFAR(pfa=pfa), n_maps=20 if pfa >= 1e-2 else 100)
    assert pfa / 2 < rate < 2 * pfa


def test_os_cfar_empirical_pfa():
    rate = _interior_rate(OSCFAR(pfa=1e-2))
    assert 0.5e-2 < rate < 2e-2


@pytest.mark.parametrize('split', ['delay', 'both'])
def test_go_cfar_empirical_pfa_is_conservative(split):
    rate = _interior_rate(GOCFAR(pfa=1e-2, split=split))
    assert 0 < rate < 1.2e-2


# --- argmax ---------------------------------------------------------------------------------


def test_argmax_picks_the_maximum():
    rng = np.random.default_rng(7)
    maps = rng.exponential(size=(50, 7, 7))
    detected, eta = ArgmaxDetector().detect(maps)
    assert (detected.sum(axis=(-2, -1)) == 1).all()
    flat = maps.reshape(50, -1)
    np.testing.assert_array_equal(detected.reshape(50, -1).argmax(-1), flat.argmax(-1))
    np.testing.assert_array_equal(eta, np.broadcast_to(flat.max(-1)[:, None, None], maps.shape))


def test_argmax_tie_one_detection():
    detected, _ = ArgmaxDetector().detect(np.ones((7, 7)))
    assert detected.sum() == 1 and detected[0, 0]


# --- no knowledge of the true / dummy bins --------------------------------------------------

FORBIDDEN = ('true', 'dummy', 'scenario', 'region', 'config', 'mask', 'index', 'bin', 'sc')


@pytest.mark.parametrize('cls', [CACFAR, OSCFAR, GOCFAR, ArgmaxDetector])
def test_constructors_take_no_scenario_information(cls):
    params = list(inspect.signature(cls.__init__).parameters)[1:]
    assert set(params) <= {'guard', 'training', 'pfa', 'split', 'rank_fraction', 'args', 'kwargs'}
    for p in params:
        assert not any(word == p or word in p.split('_') for word in FORBIDDEN), p
    assert list(inspect.signature(cls.detect).parameters) == ['self', 'maps']


def test_outcome_classification_with_cfar():
    cfg = load_config()
    sc = cfg.scenario
    rng = np.random.default_rng(3)
    maps = rng.exponential(size=(4, sc.delay_bins.size, sc.doppler_bins_hz.size))
    maps[:, sc.true_index[0], sc.true_index[1]] += 200.0
    for det in (CACFAR(), OSCFAR(), GOCFAR(), ArgmaxDetector()):
        dec = decide(det, maps, sc)
        assert [OUTCOMES[o] for o in dec.outcome] == ['true'] * 4


# --- parameter validation -------------------------------------------------------------------


@pytest.mark.parametrize(
    'kwargs',
    [
        dict(pfa=0),
        dict(pfa=1.0),
        dict(pfa='x'),
        dict(guard=(-1, 1)),
        dict(training=(0, 0)),
        dict(training=(1.5, 1)),
        dict(guard=3),
    ],
)
def test_bad_parameters(kwargs):
    with pytest.raises(MaisacInputError):
        CACFAR(**kwargs)


def test_bad_split_and_rank():
    with pytest.raises(MaisacInputError, match='split'):
        GOCFAR(split='doppler')
    with pytest.raises(MaisacInputError, match='rank_fraction'):
        OSCFAR(rank_fraction=0)

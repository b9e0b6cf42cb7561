"""The paper's detection rule (docs/model.md §6) on hand-made 7x7 maps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.detectors.base import OUTCOMES, classify, decide
from maisac_ros.detectors.paper import PaperDetector, bs_detection
from maisac_ros.model.surrogates import map_regions

TRUE, DUMMY = (5, 3), (1, 5)  # (5, 0 Hz), (1, 1250 Hz) as grid indices


@pytest.fixture(scope='module')
def cfg():
    return load_config()


@pytest.fixture(scope='module')
def eve_detector(cfg):
    return PaperDetector.for_eve(map_regions(cfg.scenario, cfg.sensing), cfg.sensing.beta_th)


def _in_guard(cell, center):
    return abs(cell[0] - center[0]) <= 1 and abs(cell[1] - center[1]) <= 1


def _flat(cell):
    return cell[0] * 7 + cell[1]


def base_map():
    """1 everywhere (Eve's off-bin cells: mean 1, std 0, threshold 1); 0.5 in both guards."""
    m = np.ones((7, 7))
    for a in range(7):
        for b in range(7):
            if _in_guard((a, b), TRUE) or _in_guard((a, b), DUMMY):
                m[a, b] = 0.5
    return m


def none_map():
    """A spread-out background: 15 of the 31 off cells 1, the rest 0 -> no cell reaches mean + 2 std."""
    m = np.zeros((7, 7))
    off = [(a, b) for a in range(7) for b in range(7) if not _in_guard((a, b), TRUE) and not _in_guard((a, b), DUMMY)]
    for c in off[:15]:
        m[c] = 1.0
    vals = [m[c] for c in off]
    mean = sum(vals) / 31
    eta = mean + 2 * math.sqrt(sum((v - mean) ** 2 for v in vals) / 31)
    assert eta > 1.0
    m[TRUE], m[DUMMY] = 0.9 * eta, 0.8 * eta
    return m, eta


def test_off_set_is_31_cells(cfg):
    reg = map_regions(cfg.scenario, cfg.sensing)
    assert reg.off_both.sum() == 49 - 9 - 9 and reg.off_true.sum() == 40


def test_dummy_strongest_above_threshold_is_dummy(cfg, eve_detector):
    m = base_map()
    m[DUMMY], m[TRUE] = 5.0, 3.0
    d = decide(eve_detector, m, cfg.scenario)
    assert OUTCOMES[int(d.outcome)] == 'dummy'
    assert int(d.cell) == _flat(DUMMY) and float(d.peak) == 5.0
    np.testing.assert_allclose(float(d.threshold), 1.0, rtol=1e-12)
    assert d.detected[DUMMY] and d.detected[TRUE]
    assert not np.any(d.detected & (m == 0.5))  # the guard cells are below it


def test_true_strongest_is_true(cfg, eve_detector):
    m = base_map()
    m[DUMMY], m[TRUE] = 3.0, 5.0
    d = decide(eve_detector, m, cfg.scenario)
    assert OUTCOMES[int(d.outcome)] == 'true' and int(d.cell) == _flat(TRUE)


def test_nothing_above_threshold_is_none(cfg, eve_detector):
    m, eta = none_map()
    d = decide(eve_detector, m, cfg.scenario)
    assert OUTCOMES[int(d.outcome)] == 'none' and int(d.cell) == -1 and math.isnan(float(d.peak))
    assert not d.detected.any()
    np.testing.assert_allclose(float(d.threshold), eta, rtol=1e-12)


def test_off_bin_strongest_is_other(cfg, eve_detector):
    m = base_map()
    m[DUMMY], m[TRUE], m[3, 0] = 5.0, 3.0, 10.0
    # threshold over the 31 off cells: 30 ones and one 10
    mean = 40 / 31
    eta = mean + 2 * math.sqrt(130 / 31 - mean**2)
    d = decide(eve_detector, m, cfg.scenario)
    assert OUTCOMES[int(d.outcome)] == 'other' and int(d.cell) == _flat((3, 0))
    np.testing.assert_allclose(float(d.threshold), eta, rtol=1e-12)
    assert d.detected[DUMMY] and not d.detected[TRUE]  # 5 > 4.47 > 3


def test_guard_cell_next_to_the_true_bin_is_other(cfg, eve_detector):
    """Guards are left out of the threshold only; a strong neighbour of the true bin is still a decision."""
    m = base_map()
    m[DUMMY], m[TRUE], m[5, 4] = 5.0, 3.0, 8.0
    d = decide(eve_detector, m, cfg.scenario)
    assert OUTCOMES[int(d.outcome)] == 'other' and int(d.cell) == _flat((5, 4))


def test_decide_is_vectorised(cfg, eve_detector):
    maps = []
    for dummy, true, other in ((5, 3, None), (3, 5, None), (5, 3, 10.0)):
        m = base_map()
        m[DUMMY], m[TRUE] = dummy, true
        if other is not None:
            m[3, 0] = other
        maps.append(m)
    maps.insert(2, none_map()[0])
    stack = np.stack(maps).reshape(2, 2, 7, 7)
    d = decide(eve_detector, stack, cfg.scenario)
    assert d.outcome.shape == (2, 2) and d.detected.shape == (2, 2, 7, 7)
    assert [OUTCOMES[i] for i in d.outcome.ravel()] == ['dummy', 'true', 'none', 'other']
    for idx in np.ndindex(2, 2):
        one = decide(eve_detector, stack[idx], cfg.scenario)
        assert int(one.cell) == int(d.cell[idx]) and int(one.outcome) == int(d.outcome[idx])


def test_classify(cfg):
    sc = cfg.scenario
    got = classify(np.array([-1, _flat(TRUE), _flat(DUMMY), 0, 48]), sc)
    assert [OUTCOMES[i] for i in got] == ['none', 'true', 'dummy', 'other', 'other']


def test_bs_detection_rule(cfg):
    """D_BS(true) > mean + beta std over Omega \\ (G_true u G_dum): the paper's §V rule. The dummy the
    BS planted (however strong) moves neither its threshold nor its decision."""
    reg = map_regions(cfg.scenario, cfg.sensing)
    m = np.ones((7, 7))
    m[DUMMY] = 50.0
    off = (6, 0)  # a cell outside both guards
    m[off] = 5.0
    # BS set: 31 cells, 30 ones and one 5
    mean = 35 / 31
    eta = mean + 2 * math.sqrt(55 / 31 - mean**2)
    for true_value, expected in ((3.0, True), (2.0, False), (eta * (1 + 1e-9), True), (eta * (1 - 1e-9), False)):
        m[TRUE] = true_value
        det, thr = bs_detection(m, reg, cfg.sensing.beta_th, cfg.scenario.true_index)
        assert bool(det) is expected, true_value
        np.testing.assert_allclose(float(thr), eta, rtol=1e-12)
    # the surrogate's set Omega \ G_true would hold the dummy: its threshold is far above the true bin
    from maisac_ros.model.surrogates import threshold

    assert float(threshold(m, reg.off_true, cfg.sensing.beta_th)) > 10.0
    # the BS's strongest detected cell: never in the dummy's guard, so the true bin beats the dummy...
    m[TRUE] = 5.5
    dec = decide(PaperDetector.for_bs(reg, cfg.sensing.beta_th), m, cfg.scenario)
    assert OUTCOMES[int(dec.outcome)] == 'true'
    assert not dec.detected[reg.dum_guard].any()
    # ... but not a stronger cell elsewhere; Eve's rule (same threshold) picks the dummy
    m[off] = 6.0
    assert OUTCOMES[int(decide(PaperDetector.for_bs(reg, cfg.sensing.beta_th), m, cfg.scenario).outcome)] == 'other'
    assert OUTCOMES[int(decide(PaperDetector.for_eve(reg, cfg.sensing.beta_th), m, cfg.scenario).outcome)] == 'dummy'
    # vectorised over leading axes
    m[TRUE] = 2.0
    stack = np.stack([m, m * 0 + 1.0])
    det, thr = bs_detection(stack, reg, cfg.sensing.beta_th, cfg.scenario.true_index)
    assert det.tolist() == [False, False] and thr.shape == (2,)

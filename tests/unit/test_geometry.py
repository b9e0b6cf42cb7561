"""MA regions (docs/model.md §2), the constraint checker for (1a)-(1e), and seeded feasible layouts."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from maisac_ros.config import load_config
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.geometry import check_constraints, feasible, random_static_layout, regions_for

RHO = 0.5


@pytest.fixture(scope='module')
def cfg():
    return load_config()


@pytest.mark.parametrize('rho', [0.1, 0.25, 0.5, 1.0, 2.0, 10.0])
def test_regions_for_rho(cfg, rho):
    reg = regions_for(rho, cfg.geometry)
    tx, rx = reg.tx, reg.rx
    a_t, a_r = 0.08 / (1 + rho), 0.08 * rho / (1 + rho)
    s_t, s_r, g = np.sqrt(a_t), np.sqrt(a_r), 0.02
    np.testing.assert_allclose((tx.x_hi - tx.x_lo) * (tx.y_hi - tx.y_lo), a_t, rtol=1e-12)
    np.testing.assert_allclose((rx.x_hi - rx.x_lo) * (rx.y_hi - rx.y_lo), a_r, rtol=1e-12)
    np.testing.assert_allclose(
        (rx.x_hi - rx.x_lo) * (rx.y_hi - rx.y_lo) / ((tx.x_hi - tx.x_lo) * (tx.y_hi - tx.y_lo)), rho, rtol=1e-12
    )
    np.testing.assert_allclose([tx.x_lo, tx.x_hi, tx.y_lo, tx.y_hi], [-s_t / 2, s_t / 2, g / 2, g / 2 + s_t])
    np.testing.assert_allclose([rx.x_lo, rx.x_hi, rx.y_lo, rx.y_hi], [-s_r / 2, s_r / 2, -g / 2 - s_r, -g / 2])
    np.testing.assert_allclose(tx.y_lo - rx.y_hi, g)  # the gap between C_r and C_t
    np.testing.assert_allclose(tx.side_m, s_t)
    assert reg.rho == rho


@pytest.mark.parametrize('rho', [0, -1, float('nan'), float('inf'), 101, '0.5', None])
def test_regions_for_rejects_bad_rho(cfg, rho):
    with pytest.raises(MaisacInputError) as info:
        regions_for(rho, cfg.geometry)
    assert info.value.field == 'rho'


# ----------------------------------------------------------------------------- the checker
def _layout(region, d_min):
    """6 static antennas: 0 in the +x/+y corner 0.5 mm inside, 1 at 10.5 mm from 0, 2-5 on a
    40 mm grid around the centre. Feasible for d_min = 10 mm, Delta = 12 mm."""
    c = region.center_m
    pts = [
        [region.x_hi - 5e-4, region.y_hi - 5e-4, 0.0],
        [region.x_hi - 5e-4 - (d_min + 5e-4), region.y_hi - 5e-4, 0.0],
        c + [-0.04, -0.04, 0.0],
        c + [0.0, -0.04, 0.0],
        c + [0.04, -0.04, 0.0],
        c + [-0.04, 0.0, 0.0],
    ]
    return np.repeat(np.array(pts)[None], 16, axis=0)


@pytest.fixture()
def base(cfg):
    reg = regions_for(RHO, cfg.geometry)
    return reg, _layout(reg.tx, cfg.geometry.d_min_tx_m), _layout(reg.rx, cfg.geometry.d_min_rx_m)


def _independent_violations(p_tx, p_rx, reg, geo, tol=1e-9):
    """Straightforward loops over (1a)-(1e): set of (constraint, array, pulse, antennas)."""
    out = set()
    for name, p, r, step, d_min, c_step, c_min in (
        ('tx', p_tx, reg.tx, geo.max_step_tx_m, geo.d_min_tx_m, '1b', '1d'),
        ('rx', p_rx, reg.rx, geo.max_step_rx_m, geo.d_min_rx_m, '1c', '1e'),
    ):
        L, N, _ = p.shape
        for l, n in itertools.product(range(L), range(N)):
            x, y, z = p[l, n]
            dx = max(r.x_lo - x, x - r.x_hi, 0.0)
            dy = max(r.y_lo - y, y - r.y_hi, 0.0)
            if np.sqrt(dx * dx + dy * dy + z * z) > tol:
                out.add(('1a', name, l, (n,)))
        for l, n in itertools.product(range(L - 1), range(N)):
            if np.linalg.norm(p[l + 1, n] - p[l, n]) - step > tol:
                out.add((c_step, name, l, (n,)))
        for l in range(L):
            for n, m in itertools.combinations(range(N), 2):
                if d_min - np.linalg.norm(p[l, n] - p[l, m]) > tol:
                    out.add((c_min, name, l, (n, m)))
    return out


def test_base_layout_is_feasible(cfg, base):
    reg, p_tx, p_rx = base
    assert check_constraints(p_tx, p_rx, reg, cfg.geometry) == []
    assert _independent_violations(p_tx, p_rx, reg, cfg.geometry) == set()
    assert bool(feasible(p_tx, p_rx, reg, cfg.geometry))


def _break(kind, reg, p_tx, p_rx):
    """Copy of the trajectories breaking exactly one constraint; returns them and the expected report."""
    p_tx, p_rx = p_tx.copy(), p_rx.copy()
    if kind == '1a_tx':  # antenna 0 pushed 1 mm in +x at pulse 7: 0.5 mm outside C_t
        p_tx[7, 0, 0] += 1e-3
        return p_tx, p_rx, ('1a', 'tx', 7, (0,), 5e-4)
    if kind == '1a_rx':  # antenna 0 pushed 1 mm in +y at pulse 3: 0.5 mm outside C_r (into the gap)
        p_rx[3, 0, 1] += 1e-3
        return p_tx, p_rx, ('1a', 'rx', 3, (0,), 5e-4)
    if kind == '1a_z':  # lifted 2 um off the z = 0 plane
        p_tx[11, 4, 2] = 2e-6
        return p_tx, p_rx, ('1a', 'tx', 11, (4,), 2e-6)
    if kind == '1b':  # Tx antenna 3 jumps 13 mm between pulses 7 and 8 and stays there
        p_tx[8:, 3, 0] += 0.013
        return p_tx, p_rx, ('1b', 'tx', 7, (3,), 1e-3)
    if kind == '1c':  # Rx antenna 2 jumps 12.5 mm along y between pulses 12 and 13
        p_rx[13:, 2, 1] += 0.0125
        return p_tx, p_rx, ('1c', 'rx', 12, (2,), 5e-4)
    if kind == '1d':  # Tx antenna 1 steps 1 mm toward antenna 0 at pulse 9 only: 9.5 mm apart
        p_tx[9, 1, 0] += 1e-3
        return p_tx, p_rx, ('1d', 'tx', 9, (0, 1), 5e-4)
    if kind == '1e':  # Rx antenna 1 steps 2 mm toward antenna 0 at pulse 0: 8.5 mm apart
        p_rx[0, 1, 0] += 2e-3
        return p_tx, p_rx, ('1e', 'rx', 0, (0, 1), 1.5e-3)
    raise AssertionError(kind)


KINDS = ['1a_tx', '1a_rx', '1a_z', '1b', '1c', '1d', '1e']


@pytest.mark.parametrize('kind', KINDS)
def test_checker_catches_each_constraint_alone(cfg, base, kind):
    reg, p_tx, p_rx = base
    p_tx, p_rx, (constraint, array, pulse, antennas, amount) = _break(kind, reg, p_tx, p_rx)
    found = check_constraints(p_tx, p_rx, reg, cfg.geometry)
    assert len(found) == 1, [str(v) for v in found]
    v = found[0]
    assert (v.constraint, v.array, v.pulse, v.antennas) == (constraint, array, pulse, antennas)
    np.testing.assert_allclose(v.amount_m, amount, rtol=1e-6)
    assert _independent_violations(p_tx, p_rx, reg, cfg.geometry) == {(constraint, array, pulse, antennas)}
    text = str(v)
    assert f'({constraint})' in text and array in text and f'pulse {pulse}' in text and str(antennas) in text
    assert not bool(feasible(p_tx, p_rx, reg, cfg.geometry))


def test_feasible_is_vectorised_over_candidates(cfg, base):
    reg, p_tx, p_rx = base
    txs, rxs = [p_tx], [p_rx]
    for kind in KINDS:
        t, r, _ = _break(kind, reg, p_tx, p_rx)
        txs.append(t)
        rxs.append(r)
    ok = feasible(np.stack(txs), np.stack(rxs), reg, cfg.geometry)
    assert ok.shape == (len(KINDS) + 1,)
    assert ok.tolist() == [True] + [False] * len(KINDS)


@pytest.mark.parametrize('excess, reported', [(0.5e-9, False), (2e-9, True)])
def test_tolerance_is_1e9_m(cfg, base, excess, reported):
    reg, p_tx, p_rx = base
    geo = cfg.geometry
    cases = []
    t = p_tx.copy()  # (1a): exactly `excess` outside x_hi
    t[5, 0, 0] = reg.tx.x_hi + excess
    cases.append((t, p_rx, '1a'))
    r = p_rx.copy()  # (1c): a step of Delta_r + excess
    r[6:, 3, 0] += geo.max_step_rx_m + excess
    cases.append((p_tx, r, '1c'))
    t = p_tx.copy()  # (1d): spacing d_min - excess at pulse 8
    t[8, 1, 0] = t[8, 0, 0] - (geo.d_min_tx_m - excess)
    cases.append((t, p_rx, '1d'))
    for t, r, constraint in cases:
        found = check_constraints(t, r, reg, geo)
        assert [v.constraint for v in found] == ([constraint] if reported else []), [str(v) for v in found]


# ----------------------------------------------------------------------------- layouts
def _independent_feasible(p_tx, p_rx, reg, geo):
    return _independent_violations(p_tx, p_rx, reg, geo) == set()


@pytest.mark.parametrize('rho', [0.1, 0.3, 0.5, 1.0])
def test_random_static_layout_is_feasible_static_and_seeded(cfg, rho):
    reg = regions_for(rho, cfg.geometry)
    p_tx, p_rx = random_static_layout(cfg, reg, np.random.default_rng(42))
    assert p_tx.shape == (16, 6, 3) and p_rx.shape == (16, 6, 3)
    assert np.all(p_tx == p_tx[:1]) and np.all(p_rx == p_rx[:1])  # same state at every pulse
    assert np.all(p_tx[..., 2] == 0) and np.all(p_rx[..., 2] == 0)
    assert check_constraints(p_tx, p_rx, reg, cfg.geometry) == []
    assert _independent_feasible(p_tx, p_rx, reg, cfg.geometry)
    again_tx, again_rx = random_static_layout(cfg, reg, np.random.default_rng(42))
    np.testing.assert_array_equal(again_tx, p_tx)
    np.testing.assert_array_equal(again_rx, p_rx)
    other_tx, other_rx = random_static_layout(cfg, reg, np.random.default_rng(43))
    assert not np.array_equal(other_tx, p_tx) and not np.array_equal(other_rx, p_rx)


@pytest.mark.parametrize(
    'key, rho, region', [('geometry.d_min_rx_m', 0.1, 'C_r'), ('geometry.d_min_tx_m', 10.0, 'C_t')]
)
def test_region_too_small_for_n_antennas_is_a_clear_error(key, rho, region):
    cfg = load_config(overrides={key: 0.05})
    reg = regions_for(rho, cfg.geometry)
    with pytest.raises(MaisacInputError) as info:
        random_static_layout(cfg, reg, np.random.default_rng(0))
    msg = str(info.value)
    assert region in msg and f'rho={rho:g}' in msg
    assert '6 antennas' in msg and 'd_min = 0.05' in msg
    assert '\n' not in msg

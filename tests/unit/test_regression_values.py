"""With the default settings every number stays identical to the values stored before the channel
model was refactored (issue 19 §1): designs of both methods, `evaluate --json`, maps, the graph's
CPI, the evaluator's sweeps, the gradient method's gradients. Stored by `tests/helpers/regression_values.py`
(regenerate only at a deliberate model change)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers import regression_values as rv


@pytest.fixture(scope='module')
def values() -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    return rv.compute(), rv.load()


def _ulps(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance in units of the last place between two float arrays (complex: per part)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind == 'c':
        return max(_ulps(a.real, b.real), _ulps(a.imag, b.imag))
    a, b = a.astype(float), b.astype(float)
    spacing = np.spacing(np.maximum(np.abs(a), np.abs(b)))
    diff = np.abs(a - b)
    return float(np.max(diff / np.where(spacing > 0, spacing, 1.0), initial=0.0))


def _differences(now: dict, stored: dict, hashed: bool) -> list[str]:
    keys = {k for k in set(now) | set(stored) if k.startswith('hash.') == hashed}
    bad = []
    for key in sorted(keys):
        if key not in now or key not in stored:
            bad.append(f'{key}: {"not computed any more" if key not in now else "new (not stored)"}')
            continue
        a, b = np.asarray(now[key]), np.asarray(stored[key])
        if a.shape != b.shape:
            bad.append(f'{key}: shape {a.shape} != stored {b.shape}')
        elif a.dtype.kind in 'fc' and b.dtype.kind in 'fc':
            if not np.array_equal(a, b, equal_nan=True):
                bad.append(f'{key}: differs by up to {_ulps(a, b):.3g} ulp (max abs {np.max(np.abs(a - b)):.3g})')
        elif not np.array_equal(a, b):
            bad.append(f'{key}: {a.ravel()[:3].tolist()} != stored {b.ravel()[:3].tolist()}')
    return bad


def test_default_numbers_identical_to_stored(values):
    now, stored = values
    bad = _differences(now, stored, hashed=False)
    assert not bad, f'{len(bad)} stored values changed:\n' + '\n'.join(bad[:40])


def test_config_hashes_identical_to_stored(values):
    """The designs' config_sha256 (separate: another branch may change the hash on purpose)."""
    now, stored = values
    bad = _differences(now, stored, hashed=True)
    assert not bad, '\n'.join(bad)


def test_fixture_covers_every_part():
    """The stored file holds each part the issue names (a regenerated file that lost one fails)."""
    stored = rv.load()
    for prefix in (
        'init.b1_rho0.5.',
        'init.b1_rho0.2.',
        'optimize.paper.proposed.',
        'optimize.paper.b2.',
        'optimize.paper.b3.',
        'optimize.gradient.proposed.',
        'optimize.gradient.b2.',
        'optimize.gradient.b3.',
        'evaluate.proposed_direct.p_eve_dummy',
        'evaluate.proposed_aware.p_bs_detect',
        'synth.bs_map',
        'cpi.base.grid5.3.eve_map',
        'channel_cpi.r_eve',
        'gradient.smooth.aware.grad_p_tx',
        'evaluator.aware.sweep_incremental.',
        'replan.w',
    ):
        assert any(k.startswith(prefix) for k in stored), prefix

"""Hand-made progress files of the monitor (what the launcher's watch reads), at a fixed clock."""

from __future__ import annotations

NOW = 1000.0
CONSUMERS = ['bs_sensing', 'channel', 'eve_paper', 'ue_rx']


def progress(last: dict[str, int], timing='lockstep', started=None, design=None, **extra) -> dict:
    """A progress file: each consumer's last reported CPI, 6 s ago."""
    return {
        'run_id': 'R',
        'timing': timing,
        'n_cpis': 20,
        'consumers': CONSUMERS,
        'cpis_done': min(last.values()) + 1,
        'reported': {c: {'cpi': k, 't': NOW - 6.0, 'lost': 0} for c, k in last.items()},
        'ready': {c: NOW - 30.0 for c in CONSUMERS},
        'started': None if started is None else {'cpi': started, 't': NOW - 6.0},
        'design': None if design is None else {'valid_from': design, 't': NOW - 6.5},
        'written': NOW - 0.2,
        **extra,
    }

"""Monte-Carlo evaluation of a design over Eve's grid (docs/model.md §6).

Each trial is one CPI realisation (fresh DL/UL symbols and noise, the design's code) observed
by Eve at one grid point and by the BS (its matched filter per ``sensing.bs_receiver``);
`trials` realisations per grid point, seeded.

Eve's reference follows ``sensing.eve_reference`` (docs/model.md §9): ``code`` - the paper's
Eve, who correlates with s_ref = sqrt(P_sen) c; ``direct`` - a passive radar that correlates
with her own direct-path samples r_E[l] (no closed form: this Monte Carlo is its evaluation).
The reference noise comes from a stream of its own, so both Eves see the same CPIs (the same
symbols and surveillance noise) and every number of the ``code`` Eve and of the BS is the same
whichever Eve is chosen.

The signals go through ``config.world`` (docs/model.md §11, `model.world`): the paper's ideal world
by default (the design's own model, exactly as before), else the world's channels, drawn per batch
from streams of their own (``default_rng([seed, WORLD_STREAM, batch, impairment])``), so the
symbols and noise of every trial are the same in every world. ``world.eve_positions`` other than
``grid`` puts Eve at those points (trials per point as on the grid); there each trial synthesises
Eve at its own point only (the grid keeps the draw order of every grid point per trial).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maisac_ros.config import Config
from maisac_ros.detectors.base import OUTCOMES, TRUE, Detector, decide
from maisac_ros.detectors.paper import PaperDetector, bs_detection
from maisac_ros.errors import MaisacInputError
from maisac_ros.model.bs_receiver import bs_sampled_reference
from maisac_ros.model.design import Design
from maisac_ros.model.signals import eve_reference, synthesize_cpi
from maisac_ros.model.surrogates import map_regions
from maisac_ros.model.world import WorldRealisation, eve_points, realise
from maisac_ros.simulation.cpi import eve_map

__all__ = [
    'EVE_REFERENCE_STREAM',
    'PROBABILITIES',
    'PROBABILITY_KEYS',
    'WORLD_STREAM',
    'MonteCarloResult',
    'mean_eve_maps',
    'monte_carlo',
]

EVE_REFERENCE_STREAM = 1  # default_rng([seed, EVE_REFERENCE_STREAM]) draws the direct-path reference noise
WORLD_STREAM = 2  # default_rng([seed, WORLD_STREAM, batch, impairment]) draws the world (docs/model.md §11)


#: The probabilities a Monte Carlo estimates: Eve's outcome shares, the BS's P_D and how often its
#: strongest detected cell is the true bin.
PROBABILITIES = (*(f'p_eve_{name}' for name in OUTCOMES), 'p_bs_detect', 'p_bs_strongest_true')
#: The keys of `MonteCarloResult.probabilities()`: each probability and its standard error, and 'trials'.
PROBABILITY_KEYS = (*(key for p in PROBABILITIES for key in (p, p + '_se')), 'trials')


@dataclass(frozen=True)
class MonteCarloResult:
    trials_per_point: int
    n_points: int
    eve_counts: np.ndarray  # (N_E, 4) counts of OUTCOMES per grid point
    bs_detected: int  # trials with D_BS(true) > eta_BS
    bs_strongest_true: int  # trials whose strongest detected BS cell is the true bin
    eve_reference: str = 'code'  # the Eve the counts describe (sensing.eve_reference)
    eve_points_m: np.ndarray | None = None  # (N_E, 3) Eve's points when not the scenario's grid
    world_violations: dict | None = None  # world positions breaking (1a)-(1e) (`model.world.count_violations`)

    @property
    def n_trials(self) -> int:
        return self.trials_per_point * self.n_points

    def probabilities(self) -> dict[str, float]:
        """P(true|dummy|other|none) for Eve, P_D and P(strongest = true) for the BS, each with its
        standard error (``<key>_se``), and ``trials``: the keys of `PROBABILITY_KEYS`, in order."""
        n = self.n_trials
        counts = (*self.eve_counts.sum(axis=0), self.bs_detected, self.bs_strongest_true)
        out: dict[str, float] = {}
        for key, count in zip(PROBABILITIES, counts, strict=True):
            p = count / n
            out[key] = float(p)
            out[key + '_se'] = float(np.sqrt(p * (1 - p) / n))
        out['trials'] = n
        return out

    def per_point(self) -> list[dict]:
        """Eve's outcome shares at each point (with ``eve_m`` when the points are not the grid)."""
        t = self.trials_per_point
        rows: list[dict] = [
            {f'p_eve_{name}': float(c / t) for name, c in zip(OUTCOMES, row, strict=True)} for row in self.eve_counts
        ]
        if self.eve_points_m is not None:
            for row, point in zip(rows, self.eve_points_m, strict=True):
                row['eve_m'] = point.tolist()
        return rows


def monte_carlo(
    design: Design,
    config: Config,
    trials_per_point: int | None = None,
    seed: int | None = None,
    eve_detector: Detector | None = None,
    batch: int = 400,
) -> MonteCarloResult:
    """Empirical detector outcomes of a design over the Eve grid.

    Trial t (0-based) belongs to grid point t // trials_per_point. Realisations are drawn in
    batches from one `default_rng(seed)` stream, so results depend only on (design, seed, trials,
    batch): the batch size sets the draw order, so keep the default to reproduce a result.
    With ``sensing.eve_reference: direct`` Eve's reference noise is drawn from
    ``default_rng([seed, EVE_REFERENCE_STREAM])``, one (L,) row per trial in trial order.
    """
    sc, sen = config.scenario, config.sensing
    trials = config.evaluation.trials_per_point if trials_per_point is None else trials_per_point
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise MaisacInputError('trials per Eve grid point', 'an integer >= 1', trials)
    seed = config.evaluation.seed if seed is None else seed
    rng = np.random.default_rng(seed)
    direct = sen.eve_reference == 'direct'
    reference_rng = np.random.default_rng([seed, EVE_REFERENCE_STREAM]) if direct else None
    regions = map_regions(sc, sen)
    detector = eve_detector or PaperDetector.for_eve(regions, sen.beta_th)
    world = config.world
    eve = eve_points(config, seed)
    on_grid = world.eve_positions.kind == 'grid'
    n_e = eve.shape[0]
    total = trials * n_e
    counts = np.zeros((n_e, len(OUTCOMES)), dtype=int)
    bs_det = bs_true = 0
    violations: dict | None = None
    bs_detector = PaperDetector.for_bs(regions, sen.beta_th)
    bs_reference = bs_sampled_reference(design.code, design.p_tx, config)  # sensing.bs_receiver
    for number, start in enumerate(range(0, total, batch)):
        idx = np.arange(start, min(start + batch, total))
        point = idx // trials
        rows = np.arange(idx.size)
        # the grid: every point per trial (the paper's draw order); other points: each trial's own
        synth_eve = eve if on_grid else eve[point][:, None, :]
        w = _world(design, config, synth_eve, seed, number, idx.size)
        sig = synthesize_cpi(
            design.w, design.p_tx, design.p_rx, design.code, sc, synth_eve, rng, n_real=idx.size, links=w.links
        )
        z = sig.z_eve[rows, point] if on_grid else sig.z_eve[:, 0]  # each trial's own point
        r_e = eve_reference(sig.x, w.p_tx, eve[point], sc, reference_rng) if direct else None
        if w.eve is not None:  # Eve's receiver (CFO, phase noise): her surveillance and reference samples
            z = w.eve.apply(z)
            r_e = None if r_e is None else w.eve.apply(r_e)
        eve_dec = decide(detector, eve_map(z, r_e, design.code, config), sc)
        np.add.at(counts, (point, eve_dec.outcome), 1)
        bs_maps = bs_reference.map(sig.y_bs_comb)
        det, _ = bs_detection(bs_maps, regions, sen.beta_th, sc.true_index)
        bs_det += int(det.sum())
        bs_true += int(np.sum(decide(bs_detector, bs_maps, sc).outcome == TRUE))
        violations = _add_counts(violations, w.violations)
    return MonteCarloResult(
        trials,
        n_e,
        counts,
        bs_det,
        bs_true,
        sen.eve_reference,
        eve_points_m=None if on_grid else eve,
        world_violations=violations,
    )


def _world(
    design: Design, config: Config, eve_m: np.ndarray, seed: int, batch_number: int, n_trials: int
) -> WorldRealisation:
    """The world of one batch of trials, from its own streams (`model.world`)."""

    def streams(impairment: int) -> np.random.Generator:
        return np.random.default_rng([seed, WORLD_STREAM, batch_number, impairment])

    return realise(design.p_tx, design.p_rx, config, eve_m, streams, n_trials, rho=design.rho)


def _add_counts(total: dict | None, more: dict | None) -> dict | None:
    """Sum two `model.world.count_violations` results (None = nothing counted)."""
    if more is None:
        return total
    if total is None:
        return {k: (dict(v) if isinstance(v, dict) else v) for k, v in more.items()}
    for key, value in more.items():
        if isinstance(value, dict):
            for k, v in value.items():
                total[key][k] += v
        else:
            total[key] += value
    return total


def mean_eve_maps(
    design: Design, config: Config, points: np.ndarray, n_real: int = 400, seed: int | None = None
) -> np.ndarray:
    """Monte-Carlo mean of Eve's noisy DD map at grid points, for the Eve ``sensing.eve_reference``
    names (the reference-channel Eve's has no closed form; the code Eve's tends to the closed form
    ``expected_map(..., noise=True)``).

    points : (P,) int grid indices. ``n_real`` realisations, all observed at every point, from
    ``default_rng(seed)`` (default evaluation.seed) and the reference stream as `monte_carlo`.
    Returns (P, D, F) linear power.
    """
    sc = config.scenario
    seed = config.evaluation.seed if seed is None else seed
    eve = sc.eve_grid_m[np.asarray(points, dtype=int)]
    w = _world(design, config, eve, seed, 0, n_real)
    sig = synthesize_cpi(
        design.w,
        design.p_tx,
        design.p_rx,
        design.code,
        sc,
        eve,
        np.random.default_rng(seed),
        n_real=n_real,
        links=w.links,
    )
    r_e = None
    if config.sensing.eve_reference == 'direct':
        p_tx = w.p_tx if w.p_tx.ndim == 3 else w.p_tx[:, None]  # per-trial positions broadcast over the points
        r_e = eve_reference(sig.x[:, None], p_tx, eve, sc, np.random.default_rng([seed, EVE_REFERENCE_STREAM]))
    z = sig.z_eve
    if w.eve is not None:
        z, r_e = w.eve.apply(z), (None if r_e is None else w.eve.apply(r_e))
    return eve_map(z, r_e, design.code, config).mean(axis=0)

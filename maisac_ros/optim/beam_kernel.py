"""The beam block's objective compiled (``optimizer.beam.evaluation: compiled``): `BeamObjective`'s
surrogates to rounding, in one call of a numba function.

`optim.beam_objective.BeamObjective` gives `Evaluator.surrogates`'s numbers to the last bit, at
~50 numpy calls a point on arrays of at most a few hundred numbers (L = 16, N = 6, 49 cells):
their fixed cost, not the arithmetic, is what a paper-method design spends (~70 % of it in the
beam block's ~40k Powell points). `CompiledBeamObjective` takes that objective's W-independent
parts as they are and evaluates a point's maps (``ddmap.expected_map[_parts]`` of
`signals.bs_model` / `signals.eve_model`) and surrogates (`surrogates.surrogates`) as loops over
those numbers, the point's W from Powell's x included: ~8 us a point against ~70-130 us.

Its sums run in another order than numpy's (BLAS products, pairwise reductions), so its numbers
are the evaluator's to ~1e-13 relative, not to the last bit (`tests/unit/test_beam_kernel.py`),
and that is enough to move Powell's path: the paper method's beam block is sensitive to the last
bit (a first point 6e-16 apart after six evaluations, another local optimum after a few hundred;
a BLAS of another CPU does the same), so a compiled design is another design of the same method,
not the numpy one's (README, "The paper's method compiled": their quality over rho and seeds).
Hence an option, not the default: the default keeps every stored number. Where `BeamObjective`
does not apply (a robust design's sampled worlds, the 'zero' signals before the CPI) the beam
block scores by `Evaluator.surrogates` under either option.

The functions are cached on disk (numba's ``cache=True``, beside this file's bytecode, else in the
user's cache folder): the first process on a machine compiles them (~5 s), later ones load them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from maisac_ros.optim.beam_objective import BeamObjective
from maisac_ros.optim.compile_notice import notify_compiling

__all__ = ['CompiledBeamObjective', 'CompiledPoint']

notify_compiling(__name__, "the compiled beam block's objective (optimizer.beam.evaluation: compiled)", '~5 s')


class CompiledPoint(NamedTuple):
    """One W's surrogates: the fields of `model.surrogates.Surrogates` (a stage's score reads them
    by name), the BS's and Eve's scalars as floats, Eve's per grid point (N_E,), the DL's (L, K_dl)."""

    s_bs_true: float
    i_bs_true: float
    sinr_bs_true: float
    eta_bs: float
    s_bs_off: float
    xi_bs: float
    pi_bs: float
    theta_bs: float
    s_eve_true: np.ndarray
    s_eve_dummy: np.ndarray
    sinr_eve_true: np.ndarray
    sinr_eve_dummy: np.ndarray
    eta_eve: np.ndarray
    s_eve_off: np.ndarray
    psi_eve: float
    delta_dom: float
    delta_thr: float
    delta_pk: float
    true_crossing: float
    sinr_dl: np.ndarray
    v_bs: float
    v_dl: float

    @classmethod
    def of(cls, scalars: np.ndarray, eve: np.ndarray, sinr_dl: np.ndarray) -> CompiledPoint:
        """From the kernel's outputs: (15,) scalars in `_SCALARS` order, (6, N_E) Eve rows in `_EVE_ROWS` order."""
        s = scalars.tolist()
        return cls._make([*s[:8], *eve, *s[8:13], sinr_dl, s[13], s[14]])


class CompiledBeamObjective:
    """`BeamObjective` (its W-independent parts, as computed there) evaluated by the compiled kernel."""

    def __init__(self, objective: BeamObjective):
        o, c = objective, np.ascontiguousarray
        n_pulses = o.a_echo.shape[0]
        reg = o.ev.map_regions
        self._arguments = (
            c(o.a_echo),
            c(o.echo_scales[..., 0]),  # (2, L): the BS's and Eve's echo scale
            c(o.si),
            # the BS receiver's weights v (L,); 'matched': ones (x * 1 is x, to the bit)
            np.ones(n_pulses, dtype=complex) if o.weights is None else c(o.weights[0], dtype=complex),
            c(o.bs_ul_power),
            c(o.ref_power),
            c(o.bs_code_power.ravel()),
            c(o.eve_code_power.ravel()),
            c(o.shift),
            c(o.cross),
            c(o.interference_true.ravel()),
            c(o.interference_dum.ravel()),
            c(o.off_true),
            c(reg.off_true_weights),
            c(o.off_both),
            c(reg.off_both_weights),
            int(o.t_cell),
            int(o.d_cell),
            c(o.eve_gain),
            c(o.eve_floor),
            c(o.pc.dl_h),
            c(o.dl_ul_interference),
            c(o.dl_sensing),
            c(np.broadcast_to(o.arrays.sinr_dl_min, o.dl_ul_interference.shape), dtype=float),
            float(o.arrays.p_sen),
            float(o.eps),
            float(o.beta_th),
            float(o.noise_power),
            float(o.sinr_bs_min),
        )

    def point(self, w: np.ndarray) -> CompiledPoint:
        """The surrogates of beamformer w (N_tx, K_dl)."""
        return CompiledPoint.of(*_surrogates(np.ascontiguousarray(w, dtype=complex), *self._arguments))

    def beam_point(self, x: np.ndarray, basis: np.ndarray, budget: float) -> tuple[np.ndarray, CompiledPoint]:
        """The beam block's point x (the real then the imaginary parts of C (N_b, K_dl), (2 N_b K_dl,)):
        W = B C with basis B (N_tx, N_b), scaled onto the power budget when above it, and its surrogates."""
        w, scalars, eve, sinr_dl = _beam_surrogates(x, np.ascontiguousarray(basis), float(budget), *self._arguments)
        return w, CompiledPoint.of(scalars, eve, sinr_dl)


# ----------------------------------------------------------------------------- the compiled kernel
#: `CompiledPoint.of`'s layout of the kernel's scalars and Eve's rows
_SCALARS = ('s_bs_true', 'i_bs_true', 'sinr_bs_true', 'eta_bs', 's_bs_off', 'xi_bs', 'pi_bs', 'theta_bs',
            'psi_eve', 'delta_dom', 'delta_thr', 'delta_pk', 'true_crossing', 'v_bs', 'v_dl')  # fmt: skip
_EVE_ROWS = ('s_eve_true', 's_eve_dummy', 'sinr_eve_true', 'sinr_eve_dummy', 'eta_eve', 's_eve_off')


@numba.njit(cache=True)
def _abs2(z: complex) -> float:
    return z.real * z.real + z.imag * z.imag


@numba.njit(cache=True)
def _threshold(values, cells_weights, beta_th):
    """surrogates.threshold of one map: mean + beta_th * std over the weighted cells."""
    mean = 0.0
    for i in range(values.size):
        mean += values[i] * cells_weights[i]
    var = 0.0
    for i in range(values.size):
        d = values[i] - mean
        var += d * d * cells_weights[i]
    return mean + beta_th * math.sqrt(max(var, 0.0))


@numba.njit(cache=True)
def _surrogates(
    w, a_echo, echo_scales, si, weights, ul_power, ref_power, bs_code_power, eve_code_power, shift, cross,
    interference_true, interference_dum, off_true, off_true_weights, off_both, off_both_weights, t_cell, d_cell,
    eve_gain, eve_floor, dl_h, dl_ul_interference, dl_sensing, sinr_dl_min, p_sen, eps, beta_th, noise_power,
    sinr_bs_min,
):  # fmt: skip
    """A beamformer w (N_tx, K)'s surrogates: (15,) scalars (`_SCALARS`), (6, N_E) Eve rows
    (`_EVE_ROWS`), the DL SINRs (L, K). Shapes: a_echo, si (L, N_tx); echo_scales (2, L) the BS's
    and Eve's echo scale; weights (L,) the BS receiver's (ones: 'matched'); ul_power (L,);
    ref_power (L, D); the code powers (D*F,); cross (L, D*F); dl_h (L, K, N_tx)."""
    n_pulses, n_tx = a_echo.shape
    k_dl = w.shape[1]
    n_delays = ref_power.shape[1]
    n_cells = bs_code_power.size
    n_dopplers = n_cells // n_delays
    # the echo and direct symbols per pulse: scale[l] a_t^H(state) W, si[l] W (the BS's weighted)
    sym_echo = np.empty((k_dl, n_pulses), dtype=np.complex128)  # the BS's, weighted
    sym_direct = np.empty((k_dl, n_pulses), dtype=np.complex128)
    var_pulse = ul_power.copy()  # the BS's observation power per pulse
    eve_pulse = np.zeros(n_pulses)  # Eve's unit-gain echo power per pulse
    for l in range(n_pulses):
        for k in range(k_dl):
            beam = 0j
            direct = 0j
            for n in range(n_tx):
                beam += a_echo[l, n] * w[n, k]
                direct += si[l, n] * w[n, k]
            bs = echo_scales[0, l] * beam * weights[l]
            sym_echo[k, l] = bs
            sym_direct[k, l] = direct * weights[l]
            var_pulse[l] += _abs2(bs) + _abs2(direct * weights[l])
            eve_pulse[l] += _abs2(echo_scales[1, l] * beam)
    # the maps over the D x F cells: the code's part, the per-delay variance, the echo x direct pairs
    bs_map = bs_code_power.copy()
    eve_echo = eve_code_power.copy()
    for d in range(n_delays):
        bs_var = 0.0
        eve_var = 0.0
        for l in range(n_pulses):
            bs_var += var_pulse[l] * ref_power[l, d]
            eve_var += eve_pulse[l] * ref_power[l, d]
        for f in range(n_dopplers):
            bs_map[d * n_dopplers + f] += p_sen * bs_var
            eve_echo[d * n_dopplers + f] += p_sen * eve_var
    for l in range(n_pulses):
        pair = 0j
        for k in range(k_dl):
            pair += sym_echo[k, shift[l]] * np.conj(sym_direct[k, l])
        for c in range(n_cells):
            bs_map[c] += 2.0 * p_sen * (pair * cross[l, c]).real
    # the BS's surrogates
    s_bs_true = bs_map[t_cell]
    i_bs_true = 0.0
    for c in range(n_cells):
        i_bs_true += bs_map[c] * interference_true[c]
    sinr_bs_true = s_bs_true / (i_bs_true + noise_power)
    eta_bs = _threshold(bs_map, off_true_weights, beta_th)
    s_bs_off = -np.inf
    for c in off_true:
        s_bs_off = max(s_bs_off, bs_map[c])
    # Eve's, per grid point: gain * echo + her UL floor
    i_true = 0.0
    i_dum = 0.0
    for c in range(n_cells):
        i_true += eve_echo[c] * interference_true[c]
        i_dum += eve_echo[c] * interference_dum[c]
    eta_echo = _threshold(eve_echo, off_both_weights, beta_th)
    off_echo = -np.inf
    for c in off_both:
        off_echo = max(off_echo, eve_echo[c])
    n_eve = eve_gain.size
    eve = np.empty((6, n_eve))
    psi_eve = np.inf
    delta_dom = delta_thr = delta_pk = true_crossing = 0.0
    floor_true = 0.0
    floor_dum = 0.0
    for c in range(n_cells):
        floor_true += interference_true[c]
        floor_dum += interference_dum[c]
    for e in range(n_eve):
        g, floor = eve_gain[e], eve_floor[e]
        s_true = g * eve_echo[t_cell] + floor
        s_dum = g * eve_echo[d_cell] + floor
        sinr_true = s_true / (g * i_true + floor * floor_true + noise_power)
        sinr_dum = s_dum / (g * i_dum + floor * floor_dum + noise_power)
        eta = g * eta_echo + floor
        s_off = g * off_echo + floor
        eve[0, e], eve[1, e], eve[2, e] = s_true, s_dum, sinr_true
        eve[3, e], eve[4, e], eve[5, e] = sinr_dum, eta, s_off
        psi_eve = min(psi_eve, sinr_dum - sinr_true)
        delta_dom += (s_dum - s_true) / (s_dum + s_true + eps)
        delta_thr += (s_dum - eta) / (eta + eps)
        delta_pk += (s_dum - s_off) / (s_dum + s_off + eps)
        true_crossing += max((s_true - eta) / (eta + eps), 0.0)
    # the DL users' SINR per pulse, and the constraints' violations
    sinr_dl = np.empty((n_pulses, k_dl))
    v_dl = 0.0
    gains = np.empty(k_dl)
    for l in range(n_pulses):
        for k in range(k_dl):
            total = 0.0
            for m in range(k_dl):
                h_w = 0j
                for n in range(n_tx):
                    h_w += dl_h[l, k, n] * w[n, m]
                gains[m] = _abs2(h_w)
                total += gains[m]
            interference = total - gains[k] + dl_ul_interference[k] + dl_sensing[l, k]
            sinr_dl[l, k] = gains[k] / (interference + noise_power)
            v_dl += max(sinr_dl_min[k] - sinr_dl[l, k], 0.0)
    v_bs = max(sinr_bs_min - sinr_bs_true, 0.0)
    scalars = np.array([
        s_bs_true, i_bs_true, sinr_bs_true, eta_bs, s_bs_off,
        (s_bs_true - s_bs_off) / (s_bs_true + s_bs_off + eps),  # xi_bs
        s_bs_off / (s_bs_true + eps),  # pi_bs
        (s_bs_true - eta_bs) / (eta_bs + eps),  # theta_bs
        psi_eve, delta_dom / n_eve, delta_thr / n_eve, delta_pk / n_eve, true_crossing / n_eve, v_bs, v_dl,
    ])  # fmt: skip
    return scalars, eve, sinr_dl


@numba.njit(cache=True)
def _beam_surrogates(x, basis, budget, *arguments):
    """The beam block's point x -> (W, `_surrogates` of W): W = basis @ C, C (N_b, K) from x's
    real then imaginary halves, scaled onto `budget` when its power is above it."""
    n_tx, n_b = basis.shape
    half = x.size // 2
    k_dl = half // n_b
    w = np.zeros((n_tx, k_dl), dtype=np.complex128)
    power = 0.0
    for n in range(n_tx):
        for k in range(k_dl):
            acc = 0j
            for b in range(n_b):
                acc += basis[n, b] * complex(x[b * k_dl + k], x[half + b * k_dl + k])
            w[n, k] = acc
            power += _abs2(acc)
    if power > budget:
        w *= math.sqrt(budget / power)
    scalars, eve, sinr_dl = _surrogates(w, *arguments)
    return w, scalars, eve, sinr_dl

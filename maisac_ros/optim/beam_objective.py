"""The beam block's objective at fixed positions: `Evaluator.surrogates`'s numbers, to the last bit, faster.

In the beam block only W changes (the positions, hence the per-pulse channels, are fixed for the
whole Powell run), and Powell evaluates one W at a time, each point depending on the values
before it, so its candidates cannot be evaluated together without changing its path. What one
evaluation spends instead is mostly the fixed cost of ~150 small numpy calls, and much of it on
parts that do not depend on W. `BeamObjective` computes those once per beam block: the
probing-code part of the BS's and Eve's maps (``|(coefficients * c) @ phi|^2``), the UL powers
per pulse, Eve's UL floor, the DL users' sensing leak and UL interference, the products shared by
the BS's and Eve's echo (``a_t^H(state) W`` once for both). `BeamObjective.point` then evaluates a
W lazily: a surrogate is computed only when the stage's score reads it (HC reads Psi_E and the
constraints, not the Delta metrics; no stage reads every field).

Every W-dependent operation is the one `Evaluator.surrogates` performs (`signals.bs_model`,
`signals.eve_model`, `ddmap.expected_map[_parts]`, `surrogates.surrogates`), in the same order:
every matrix product on operands of the same shapes and layouts, every sum over the same axis of
the same layout, the elementwise operations on the same numbers (some of them stacked: Eve's true
and dummy bin as the two rows of one array; the BS's scalars as Python floats), so the values are
equal to the last bit (`tests/unit/test_beam_objective.py` checks every field and every stage's
score with ``==``) and Powell takes the same path with the same decisions. It applies to the
design model itself (no sampled world in the channels, `optim.robust` keeps its own surrogates),
the 'matched' and the 'aware' BS receiver, and the 'cyclic' signals before the CPI (Eve's floor
the same in every cell); `BeamObjective.applies` says when, and the beam block falls back to
`Evaluator.surrogates` otherwise.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Generic, NamedTuple, TypeVar

import numpy as np

from maisac_ros.model import channels as ch
from maisac_ros.model.arrays import abs2
from maisac_ros.model.bs_receiver import reference_weights
from maisac_ros.model.signals import PulseChannels, bs_echo_scale, echo_indices, eve_echo_scale, sensing_vector
from maisac_ros.model.surrogates import threshold
from maisac_ros.optim.evaluator import Evaluator

__all__ = ['BeamObjective', 'BeamPoint']

T = TypeVar('T')


class BeamObjective:
    """The W-independent parts of one design's maps and surrogates at fixed per-pulse channels `pc`."""

    @staticmethod
    def applies(ev: Evaluator, pc: PulseChannels) -> bool:
        """True when `point` gives `ev.surrogates(pc, w)`'s numbers: ev's surrogates are the
        design model's own (not a subclass's), pc is one design's channels without a sampled
        world, and Eve's floor is flat over the map ('cyclic' mode)."""
        return (
            type(ev).surrogates is Evaluator.surrogates
            and pc.a_t_h.ndim == 2
            and pc.bs_echo_h is None
            and pc.eve_echo_error is None
            and pc.reference_a_t_h is None
            and ev.kernel.uniform_reference
            and ev.config.sensing.bs_receiver in ('matched', 'aware')
        )

    def __init__(self, ev: Evaluator, pc: PulseChannels):
        if not self.applies(ev, pc):
            raise ValueError('BeamObjective: needs the design model, one design and cyclic signals (see applies)')
        sc, k = ev.sc, ev.kernel
        self.ev, self.pc, self.config = ev, pc, ev.config
        n_d, n_f = k.shape
        p = k.p_sen
        s_sen = sensing_vector(sc)
        state = echo_indices(sc)[2]
        # the echo's Tx state per receive pulse: the BS's and Eve's echo rows are both a_t^H there
        self.a_echo = pc.a_t_h[..., state, :]  # (L, N_tx)
        self.bs_scale = bs_echo_scale(sc)[:, None]
        self.eve_scale = eve_echo_scale(sc)[:, None]
        self.echo_scales = np.stack([self.bs_scale, self.eve_scale])  # (2, L, 1): the BS's, Eve's
        # BS (signals.bs_model; with 'aware', bs_receiver.weighted_observation by the weights v)
        code_echo = bs_echo_scale(sc) * (self.a_echo @ s_sen)
        code_direct = pc.si @ s_sen
        ul = np.swapaxes(pc.ul_bs, -1, -2)
        self.weights: np.ndarray | None = None
        if ev.config.sensing.bs_receiver == 'aware':
            v = np.asarray(reference_weights(pc.a_t_h, sc))
            self.weights = v[..., None, :]
            code_echo, code_direct, ul = code_echo * v, code_direct * v, ul * self.weights
        det = code_echo * k.echo_code + code_direct * k.code
        self.bs_code_power = (p * abs2(det @ k.phi)).reshape((n_d, n_f))
        self.bs_ul_power = np.sum(abs2(ul), axis=-2)
        # Eve (signals.eve_model, ddmap.expected_map_parts): the unit-gain echo and her UL floor
        g_code = eve_echo_scale(sc) * (self.a_echo @ s_sen)
        self.eve_code_power = (p * abs2((g_code * k.echo_code) @ k.phi)).reshape((n_d, n_f))
        eve_ul = np.broadcast_to(ev.eve.ul[..., None], ev.eve.ul.shape + (sc.n_pulses,))
        self.eve_floor = (p * (np.sum(abs2(eve_ul), axis=-2) @ k.ref_power))[..., 0]  # (N_E,) flat over the map
        self.eve_gain = abs2(ev.eve.target)
        # DL (surrogates.dl_sinr_from_channels): the sensing leak and the UL users' interference
        self.dl_ul_interference = ch.ul_interference_at_dl_users(sc)
        self.dl_sensing = abs2(pc.dl_h @ s_sen)
        # the cells and weights of surrogates.surrogates
        self.t_cell = sc.true_index[0] * n_f + sc.true_index[1]
        self.d_cell = sc.dummy_index[0] * n_f + sc.dummy_index[1]
        # the masks as indices: the same cells in the same order, a faster gather
        self.off_true = np.flatnonzero(ev.map_regions.off_true.ravel())
        self.off_both = np.flatnonzero(ev.map_regions.off_both.ravel())
        reg, sen = ev.map_regions, ev.config.sensing
        self.interference_true, self.interference_dum = reg.interference_true, reg.interference_dum
        self.cells = np.array([self.t_cell, self.d_cell])
        # f_r * sum of the weights, of the true bin's and of the dummy bin's
        self.eve_floors = self.eve_floor * np.stack([reg.interference_true.sum(), reg.interference_dum.sum()])[:, None]
        self.eps, self.beta_th, self.noise_power = sen.epsilon, sen.beta_th, sc.noise_power
        self.sinr_bs_min, self.sinr_dl_min = sen.sinr_bs_min, sen.sinr_dl_min
        self.inv_n_eve = 1.0 / self.eve_gain.shape[-1]
        # the same constants as numpy arrays (0-d; the DL users' SINR floors (K_dl,)), for the
        # operations on Eve's (N_E,) and the DL's (L, K_dl) arrays: a numpy operand costs less there
        # than converting a Python float
        self.arrays = _Scalars(
            p_sen=np.array(p),
            two_p_sen=np.array(2 * p),
            eps=np.array(self.eps),
            beta_th=np.array(self.beta_th),
            noise_power=np.array(self.noise_power),
            sinr_dl_min=np.asarray(self.sinr_dl_min),
            zero=np.array(0.0),
        )
        # the kernel's and the channels' arrays every point reads
        self.si, self.shift, self.cross, self.ref_power = pc.si, k.shift, k.cross, k.ref_power
        self.dl_rows = pc.dl_h.reshape(-1, pc.dl_h.shape[-1])  # (L K_dl, N_tx): the DL gains in one GEMM

    def point(self, w: np.ndarray) -> BeamPoint:
        """The surrogates of beamformer w (N_tx, K_dl), each computed when first read."""
        return BeamPoint(self, w)

    def scorer(self, read: Callable[[BeamPoint], T]) -> Callable[[np.ndarray], T]:
        """``read(point(w))`` as a function of w, for a `read` that reads the same fields at every
        point (a stage's score): the first call records which fields it reads, in the order
        their computations finish (a field after the fields it is computed from); every later
        call computes exactly those, in that order, before `read` runs (no lazy look-ups; a
        field read that was not recorded is still computed when read)."""
        return _RecordedScorer(self, read)


class _RecordedScorer(Generic[T]):
    """`BeamObjective.scorer`'s function: lazy at the first point, the recorded fields after it."""

    def __init__(self, objective: BeamObjective, read: Callable[[BeamPoint], T]):
        self.objective, self.read = objective, read
        self.steps: list[tuple[str, Callable[[BeamPoint], np.ndarray]]] | None = None

    def __call__(self, w: np.ndarray) -> T:
        if self.steps is None:
            order: list[str] = []
            out = self.read(BeamPoint(self.objective, w, record=order))
            self.steps = [(name, getattr(BeamPoint, '_calc_' + name)) for name in order]
            return out
        point = BeamPoint(self.objective, w)
        fields = point.__dict__
        for name, calc in self.steps:
            fields[name] = calc(point)
        return self.read(point)


class BeamPoint:
    """One W's surrogates, lazily: the fields of `model.surrogates.Surrogates` that a stage's
    score reads (`optim.stages.score` reads them by name), each as `surrogates.surrogates`
    computes it."""

    def __init__(self, objective: BeamObjective, w: np.ndarray, record: list[str] | None = None):
        self._o = objective
        self.w = w
        self._record = record  # names of the fields computed, in the order they finish

    def __getattr__(self, name: str) -> Any:  # an array, or a float (the BS's scalars)
        """A field not read before: computed by its ``_calc_<name>`` and kept (plain attributes
        after the first read: cheaper than functools.cached_property, which takes a lock)."""
        if name.startswith('_calc_'):
            raise AttributeError(name)
        try:
            calc = getattr(self, '_calc_' + name)
        except AttributeError:
            raise AttributeError(f'{type(self).__name__} has no field {name!r}') from None
        value = calc()
        setattr(self, name, value)
        if self._record is not None:
            self._record.append(name)
        return value

    # ---------------------------------------------------------------- maps
    def _calc__echo_rows(self) -> np.ndarray:
        """(2, L, K): the BS's and Eve's echo symbol rows (unweighted), scale[l] * a_t^H(state) W,
        elementwise as bs_model and eve_model form them, in one product."""
        return self._o.echo_scales * (self._o.a_echo @ self.w)

    def _calc__echo_power(self) -> np.ndarray:
        """(2, L): sum_k |row|^2 of both (the sum over the same contiguous K axis as theirs)."""
        return np.add.reduce(_abs2(self._echo_rows), axis=-1)

    def _calc__bs_flat(self) -> np.ndarray:
        """The BS's expected map (ddmap.expected_map of bs_map_model), flattened (D*F,)."""
        o = self._o
        sym_echo = self._echo_rows[0].swapaxes(-1, -2)
        direct = o.si @ self.w  # (L, K)
        sym_direct = direct.swapaxes(-1, -2)
        if o.weights is not None:
            sym_echo, sym_direct = sym_echo * o.weights, sym_direct * o.weights
            var_pulse = np.add.reduce(abs2(sym_echo), axis=-2) + o.bs_ul_power
            var_pulse = var_pulse + np.add.reduce(abs2(sym_direct), axis=-2)
        else:
            # the sum over K of the direct rows' (L, K) layout: the same cells in memory as the
            # (K, L) view's, the same sums
            var_pulse = self._echo_power[0] + o.bs_ul_power
            var_pulse = var_pulse + np.add.reduce(_abs2(direct), axis=-1)
        var_delay = var_pulse @ o.ref_power
        out = o.bs_code_power + o.arrays.p_sen * var_delay[:, None]
        pair = np.add.reduce(sym_echo[..., o.shift] * sym_direct.conj(), axis=-2)
        out = out + o.arrays.two_p_sen * (pair @ o.cross).real.reshape(o.bs_code_power.shape)
        return out.reshape(-1)

    def _calc__eve_echo(self) -> np.ndarray:
        """Eve's unit-gain echo map (ddmap.expected_map_parts), as surrogates._eve_stats shapes it: (1, D*F)."""
        o = self._o
        echo = o.eve_code_power + o.arrays.p_sen * (self._echo_power[1] @ o.ref_power)[:, None]
        return echo.reshape(-1)[None, :]

    # ---------------------------------------------------------------- BS
    # The BS's surrogates are scalars: Python floats (the same IEEE operations, without numpy's
    # scalar overhead)
    def _calc_s_bs_true(self) -> float:
        return float(self._bs_flat[self._o.t_cell])

    def _calc_i_bs_true(self) -> float:
        return float(self._bs_flat @ self._o.interference_true)

    def _calc_sinr_bs_true(self) -> float:
        return self.s_bs_true / (self.i_bs_true + self._o.noise_power)

    def _calc_eta_bs(self) -> float:
        o = self._o
        reg = o.ev.map_regions
        return float(
            threshold(self._bs_flat.reshape(o.bs_code_power.shape), reg.off_true, o.beta_th, reg.off_true_weights)
        )

    def _calc_s_bs_off(self) -> float:
        return float(np.maximum.reduce(self._bs_flat[self._o.off_true]))

    def _calc_xi_bs(self) -> float:
        s, off, eps = self.s_bs_true, self.s_bs_off, self._o.eps
        return (s - off) / (s + off + eps)

    def _calc_pi_bs(self) -> float:
        return self.s_bs_off / (self.s_bs_true + self._o.eps)

    def _calc_theta_bs(self) -> float:
        eta, eps = self.eta_bs, self._o.eps
        return (self.s_bs_true - eta) / (eta + eps)

    # ---------------------------------------------------------------- Eve
    def _calc__eve_pair(self) -> np.ndarray:
        """(2, N_E): S_E^true and S_E^dummy, gain * echo[cell] + floor (the same products, both rows at once)."""
        o = self._o
        return o.eve_gain * self._eve_echo[0, o.cells][:, None] + o.eve_floor

    def _calc_s_eve_true(self) -> np.ndarray:
        return self._eve_pair[0]

    def _calc_s_eve_dummy(self) -> np.ndarray:
        return self._eve_pair[1]

    def _calc__sinr_eve_pair(self) -> np.ndarray:
        """(2, N_E): Eve's SINR in the true and the dummy bin; each bin's interference its own product
        with the echo (one GEMV each, as surrogates._eve_stats), the rest for both rows at once."""
        o = self._o
        echo = self._eve_echo
        interference = np.concatenate((echo @ o.interference_true, echo @ o.interference_dum))[:, None]
        return self._eve_pair / (o.eve_gain * interference + o.eve_floors + o.arrays.noise_power)

    def _calc_sinr_eve_true(self) -> np.ndarray:
        return self._sinr_eve_pair[0]

    def _calc_sinr_eve_dummy(self) -> np.ndarray:
        return self._sinr_eve_pair[1]

    def _calc_eta_eve(self) -> np.ndarray:
        o, a = self._o, self._o.arrays
        echo, w_off = self._eve_echo, o.ev.map_regions.off_both_weights
        mean = echo @ w_off
        std = np.sqrt(np.maximum((echo - mean[..., None]) ** 2 @ w_off, a.zero))
        return o.eve_gain * (mean + a.beta_th * std) + o.eve_floor

    def _calc_s_eve_off(self) -> np.ndarray:
        o = self._o
        return o.eve_gain * np.maximum.reduce(self._eve_echo[..., o.off_both], axis=-1) + o.eve_floor

    def _calc_psi_eve(self) -> np.ndarray:
        sinr = self._sinr_eve_pair
        return np.minimum.reduce(sinr[1] - sinr[0], axis=-1)

    def _grid_mean(self, x: np.ndarray) -> np.ndarray:
        return np.add.reduce(x, axis=-1) * self._o.inv_n_eve

    def _calc_delta_dom(self) -> np.ndarray:
        s_ed, s_et = self.s_eve_dummy, self.s_eve_true
        return self._grid_mean((s_ed - s_et) / (s_ed + s_et + self._o.arrays.eps))

    def _calc_delta_thr(self) -> np.ndarray:
        eta = self.eta_eve
        return self._grid_mean((self.s_eve_dummy - eta) / (eta + self._o.arrays.eps))

    def _calc_delta_pk(self) -> np.ndarray:
        s_ed, off = self.s_eve_dummy, self.s_eve_off
        return self._grid_mean((s_ed - off) / (s_ed + off + self._o.arrays.eps))

    def _calc_true_crossing(self) -> np.ndarray:
        eta, a = self.eta_eve, self._o.arrays
        return self._grid_mean(np.maximum((self.s_eve_true - eta) / (eta + a.eps), a.zero))

    # ---------------------------------------------------------------- DL and the constraints
    def _calc_sinr_dl(self) -> np.ndarray:
        o = self._o
        # (L, K, M): |h_k^H w_m|^2, as arrays.matmul forms it (one GEMM over the stacked pulses)
        gain = _abs2((o.dl_rows @ self.w).reshape(o.pc.dl_h.shape[:-1] + (self.w.shape[-1],)))
        wanted = gain.diagonal(axis1=-2, axis2=-1)
        interference = np.add.reduce(gain, axis=-1) - wanted + o.dl_ul_interference + o.dl_sensing
        return wanted / (interference + o.arrays.noise_power)

    def _calc_v_bs(self) -> float:
        # np.maximum's value (x when x >= 0 or NaN, else 0) as a float's max
        return max(self._o.sinr_bs_min - self.sinr_bs_true, 0.0)

    def _calc_v_dl(self) -> np.ndarray:
        a = self._o.arrays
        return np.add.reduce(np.maximum(a.sinr_dl_min - self.sinr_dl, a.zero), axis=(-2, -1))


class _Scalars(NamedTuple):
    """`BeamObjective`'s constants as numpy arrays (0-d but for the DL users' SINR floors)."""

    p_sen: np.ndarray
    two_p_sen: np.ndarray
    eps: np.ndarray
    beta_th: np.ndarray
    noise_power: np.ndarray
    sinr_dl_min: np.ndarray
    zero: np.ndarray


def _abs2(z: np.ndarray) -> np.ndarray:
    """`arrays.abs2` of a C-contiguous complex array: one square of its float view (re, im
    interleaved), then re^2 + im^2 (the same numbers, the same layout)."""
    squares = np.square(z.view(np.float64))
    return squares[..., 0::2] + squares[..., 1::2]

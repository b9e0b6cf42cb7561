"""The gradient method's stage objective compiled (``optimizer.gradient.evaluation: compiled``):
`StageObjective`'s value, gradient and accept-rule surrogates to rounding, in one numba call.

A `StageObjective` evaluation is ~600 numpy calls on arrays of at most a few hundred numbers
(L = 16, N = M = 6, 49 cells): `forward`, `backward`, the PHR terms of the SINR floors and of
(1b)-(1e), the packing and the power limit spend their fixed cost, not arithmetic (README, "A
replan inside a CPI"). `CompiledStageObjective` runs all of it as loops over those numbers - the
unpacking of x, the power limit, `smooth_surrogates.forward` (the design model: no sampled
world) with its smoothing and the exact worst-case terms, the stage's Phi_s and PHR terms, their
adjoints, `smooth_surrogates.backward`, `DesignProblem.geometry_terms`, the packed gradient and
the accept rule's score (`stages.stage_scorer`) of the exact surrogates - and keeps the accept
rule's decision (`stages.better`), the multipliers and the counts in Python, as `StageObjective`
does. `two_loop_recursion` is L-BFGS's direction compiled likewise (`lbfgs.minimize_box(two_loop=)`).

Its sums run in another order than numpy's, so its numbers are `StageObjective`'s to ~1e-12
relative, not to the last bit (`tests/unit/test_gradient_kernel.py`); L-BFGS's path, and with it a
design, can then differ in the last digits, and after many iterations by more. Hence an option,
not the default: the default keeps every stored number. A robust design (sampled worlds) is
solved by `StageObjective` under either option.

The functions are cached on disk (numba's ``cache=True``): the first process on a machine
compiles them (~30 s), later ones load them (~0.6 s).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from maisac_ros.model.bs_receiver import reference_gain, reference_gain_vjp
from maisac_ros.model.surrogates import Surrogates
from maisac_ros.optim.compile_notice import notify_compiling
from maisac_ros.optim.gradient_method import Point, StageObjective
from maisac_ros.optim.smooth_surrogates import SurrogateModel
from maisac_ros.optim.stages import better

if TYPE_CHECKING:
    from maisac_ros.optim.gradient_method import DesignProblem

__all__ = ['CompiledStageObjective', 'CompiledSurrogates', 'two_loop_recursion']

notify_compiling(__name__, 'the compiled gradient objective (optimizer.gradient.evaluation: compiled)', '~30 s')

#: the stage terms the kernel scores, in its order (`optim.stages.STAGE_TERMS`' names; the last is
#: log1p(SINR_BS)); the first nine are the scalar surrogates `backward` takes adjoints for
_TERMS = (
    'psi_eve', 'delta_dom', 'delta_thr', 'delta_pk', 'true_crossing', 'sinr_bs_true', 'xi_bs', 'pi_bs', 'theta_bs',
    'log1p_sinr_bs',
)  # fmt: skip
#: the kernel's exact scalars, then Eve's rows (the fields of `Surrogates`)
_SCALARS = ('s_bs_true', 'i_bs_true', 'sinr_bs_true', 'eta_bs', 's_bs_off', 'xi_bs', 'pi_bs', 'theta_bs',
            'psi_eve', 'delta_dom', 'delta_thr', 'delta_pk', 'true_crossing', 'v_bs', 'v_dl')  # fmt: skip
_EVE_ROWS = ('s_eve_true', 's_eve_dummy', 'sinr_eve_true', 'sinr_eve_dummy', 'eta_eve', 's_eve_off')
#: what the accept rule's score reads: `_SCALARS`, then log1p(SINR_BS)
_SCORED = (*_SCALARS, 'log1p_sinr_bs')
#: the constraint groups in `StageObjective`'s order and names (a warm state's multipliers carry over)
_GEOMETRY_GROUPS = ('step0', 'space0', 'step1', 'space1')


def _surrogates_of(scalars: np.ndarray, eve: np.ndarray, sinr_dl: np.ndarray) -> Surrogates:
    """A `Surrogates` of one design from the kernel's exact outputs (its scalars as np.float64,
    as `smooth_surrogates.forward` gives them)."""
    s: dict[str, Any] = dict(zip(_SCALARS, (np.float64(v) for v in scalars.tolist()), strict=True))
    s.update(zip(_EVE_ROWS, eve, strict=True))
    return Surrogates(
        **{name: s[name] for name in Surrogates.__dataclass_fields__ if name != 'sinr_dl'}, sinr_dl=sinr_dl
    )


class CompiledSurrogates:
    """The design model of one `SurrogateModel` (a scene), as the kernel takes it."""

    def __init__(self, m: SurrogateModel):
        c = np.ascontiguousarray
        self.model = m
        self.arguments = (
            float(m.k0),
            c(m.u, dtype=float),
            float(m.amp),
            float(m.p_sen),
            float(m.noise),
            c(m.state, dtype=np.int64),
            c(m.shift, dtype=np.int64),
            c(m.bs_scale, dtype=complex),
            c(m.eve_scale, dtype=complex),
            c(m.code, dtype=complex),
            c(m.echo_code, dtype=complex),
            c(m.phi, dtype=complex),
            c(m.cross, dtype=complex),
            c(m.ref_power, dtype=float),
            c(m.dl_users, dtype=float),
            c(m.alpha_dl, dtype=complex),
            c(m.ul_users, dtype=float),
            c(m.alpha_ul, dtype=complex),
            c(m.ul_amp, dtype=float),
            c(m.dl_ul_interference, dtype=float),
            float(m.rho_si),
            c(m.eve_gain, dtype=float),
            c(m.eve_floor, dtype=float),
            bool(m.uniform_floor),
            int(m.t_cell),
            int(m.d_cell),
            c(m.int_true, dtype=float),
            c(m.int_dum, dtype=float),
            c(m.off_true, dtype=np.int64),
            c(m.off_both, dtype=np.int64),
            float(m.beta_th),
            float(m.epsilon),
            float(m.sinr_bs_min),
            c(m.sinr_dl_min, dtype=float),
        )

    def exact(self, w: np.ndarray, p_tx: np.ndarray, p_rx: np.ndarray, reference: np.ndarray) -> Surrogates:
        """`forward(m, w, p_tx, p_rx, EXACT, reference).surrogates` (to rounding)."""
        c = np.ascontiguousarray
        scalars, eve, sinr_dl = _exact(
            self.arguments, c(w, dtype=complex), c(p_tx, dtype=float), c(p_rx, dtype=float), c(reference, dtype=complex)
        )
        return _surrogates_of(scalars, eve, sinr_dl)


class CompiledStageObjective(StageObjective):
    """`StageObjective` whose evaluation is the compiled kernel's (the same constructor, multipliers,
    counts and accept rule; the pass `first_pass` primed is not needed: an evaluation is cheap)."""

    def __init__(self, problem: DesignProblem, *args, **kwargs):
        super().__init__(problem, *args, **kwargs)
        assert problem.compiled is not None  # DesignProblem.objective chooses this class only then
        self._surrogates = problem.compiled
        # Phi_s's terms (MWS's V_DL is a constraint here, as in StageObjective) and the scalar floors
        objective = {t: c for t, c in self.weights.items() if t != 'v_dl'}
        self._terms = (
            np.array([_TERMS.index(t) for t in objective], dtype=np.int64),
            np.array(list(objective.values()), dtype=float),
            np.array([_TERMS.index(t) for t, _, _ in self.scalar_terms], dtype=np.int64),
            np.array([f for _, f, _ in self.scalar_terms], dtype=float),
            np.array([s for _, _, s in self.scalar_terms], dtype=float),
        )
        geo = problem.config.geometry
        self._geometry = (
            float(geo.max_step_tx_m),
            float(geo.d_min_tx_m),
            float(geo.max_step_rx_m),
            float(geo.d_min_rx_m),
            float(problem.tol),
            problem.pairs_tx[0].astype(np.int64),
            problem.pairs_tx[1].astype(np.int64),
            problem.pairs_rx[0].astype(np.int64),
            problem.pairs_rx[1].astype(np.int64),
        )
        p = problem
        n_on = int(self.dl_on.sum())
        # the groups' shapes (their multipliers start at 0, as `StageObjective._penalty`'s)
        self._shapes = {
            'scalar': (len(self.scalar_terms),),
            'dl': (p.L * n_on,),
            'step0': (p.L - 1, p.n_tx),
            'space0': (p.L, p.pairs_tx[0].size),
            'step1': (p.L - 1, p.n_rx),
            'space1': (p.L, p.pairs_rx[0].size),
        }
        self._groups = (['scalar'] if self.scalar_terms else []) + (['dl'] if self.any_dl else [])
        if self.move_positions:
            self._groups += ['step0'] + (['space0'] if p.pairs_tx[0].size else [])
            self._groups += ['step1'] + (['space1'] if p.pairs_rx[0].size else [])
        self._reference = np.ascontiguousarray(p.model.reference)
        # the accept rule's score (`optim.stages.stage_scorer`: Phi_s with V_DL) on the exact surrogates
        opt, spec = p.config.optimizer, self.spec
        floors = spec.preserve_floor or {}
        self._score = (
            np.array([_SCORED.index(t) for t in self.weights], dtype=np.int64),
            np.array(list(self.weights.values()), dtype=float),
            float(opt.mu_bs),
            0.0 if spec.soft_dl_in_objective else float(opt.mu_dl),
            bool(spec.hard),
            np.array([_SCORED.index(t) for t in floors], dtype=np.int64),
            np.array(list(floors.values()), dtype=float),
        )
        self._static = (
            np.ascontiguousarray(self.start.p_tx, dtype=float),
            np.ascontiguousarray(self.start.p_rx, dtype=float),
            float(p.w_scale),
            float(p.budget),
            p.shape_w[1],
            bool(self.move_positions),
        )
        self._dl = (np.ascontiguousarray(self.dl_on, dtype=np.bool_), np.ascontiguousarray(self.gamma_dl, dtype=float))

    def _multipliers(self, name: str) -> np.ndarray:
        lam = self.lam.get(name)
        if lam is None:
            lam = self.lam[name] = np.zeros(self._shapes[name])
        return np.ascontiguousarray(lam, dtype=float)

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        problem = self.problem
        self.stats.evaluations += 1
        self.primed = None
        q = self._reference
        if problem.aware_bs:  # the aware BS's reference follows the point's P_t
            q = reference_gain(problem.unpack(x, self.start, self.move_positions)[1], problem.config.scenario)
        sm = self.smoothing
        lam = {name: self._multipliers(name) for name in self._groups}
        empty1, empty2 = np.zeros(0), np.zeros((0, 0))
        out = _stage(
            self._surrogates.arguments,
            np.ascontiguousarray(x, dtype=float),
            np.ascontiguousarray(q, dtype=complex),
            *self._static,
            float(sm.psi_temperature),
            float(sm.peak_order),
            float(sm.hinge_temperature),
            *self._terms,
            lam.get('scalar', empty1),
            *self._dl,
            lam.get('dl', empty1),
            float(self.margin),
            float(self.mu),
            *self._geometry,
            lam.get('step0', empty2),
            lam.get('space0', empty2),
            lam.get('step1', empty2),
            lam.get('space1', empty2),
            *self._score,
        )
        total, grad, w, p_tx, p_rx, scalars, eve, sinr_dl, g_q, groups, geometry_ok, scored = out
        for name, g in zip(('scalar', 'dl', *_GEOMETRY_GROUPS), groups, strict=True):
            if name in lam:
                self.terms[name] = g
        if problem.aware_bs and self.move_positions:  # dJ/dP_t through the reference (numpy, as before)
            n = 2 * problem.n_w
            g_ref = reference_gain_vjp(g_q, p_tx, problem.config.scenario)[..., :2].ravel() / problem.k0
            grad[n : n + g_ref.size] += g_ref
        if geometry_ok:  # the accept rule, on the exact surrogates
            phi, search, viol = scored
            if better(search, viol, self.best.search, self.best.violation):
                self.best = Point(w, p_tx, p_rx, _surrogates_of(scalars, eve, sinr_dl), phi, search, viol)
        return total, grad


def two_loop_recursion(pg: np.ndarray, s_hist: list, y_hist: list, rho_hist: list, first_step: float) -> np.ndarray:
    """`optim.lbfgs.two_loop_recursion` compiled (the same direction to rounding): what L-BFGS spends
    besides the objective is ~40 numpy calls of its pairs an iteration, as many as the kernel's."""
    if not s_hist:
        return _two_loop(pg, np.zeros((0, pg.size)), np.zeros((0, pg.size)), np.zeros(0), first_step)
    return _two_loop(pg, np.array(s_hist), np.array(y_hist), np.array(rho_hist), first_step)


# ----------------------------------------------------------------------------- the compiled kernel
@numba.njit(cache=True)
def _dot(a, b):
    total = 0.0
    for i in range(a.size):
        total += a[i] * b[i]
    return total


@numba.njit(cache=True)
def _two_loop(pg, s, y, rho, first_step):
    """-H pg of the pairs s, y (m, n) (oldest first) with rho (m,) = 1 / (s . y)."""
    m, n = s.shape
    d = -pg
    alphas = np.empty(m)
    for k in range(m - 1, -1, -1):
        a = rho[k] * _dot(s[k], d)
        alphas[k] = a
        for i in range(n):
            d[i] -= a * y[k, i]
    if m:
        scale = _dot(s[m - 1], y[m - 1]) / _dot(y[m - 1], y[m - 1])
    else:
        top = 0.0
        for i in range(n):
            top = max(top, abs(d[i]))
        scale = first_step / max(top, 1e-300)
    for i in range(n):
        d[i] *= scale
    for k in range(m):
        b = rho[k] * _dot(y[k], d)
        for i in range(n):
            d[i] += (alphas[k] - b) * s[k, i]
    return d


@numba.njit(cache=True)
def _abs2(z):
    return z.real * z.real + z.imag * z.imag


@numba.njit(cache=True)
def _unit(phase):
    """exp(j phase) of a real phase (numpy's exp of 1j * phase: cos + j sin, without exp(0))."""
    return complex(math.cos(phase), math.sin(phase))


@numba.njit(cache=True)
def _threshold(x, beta):
    """mean + beta std (population) of x (n,) and its weights d/dx (`smooth_surrogates._threshold`)."""
    n = x.size
    mean = 0.0
    for i in range(n):
        mean += x[i]
    mean /= n
    var = 0.0
    for i in range(n):
        var += (x[i] - mean) ** 2
    std = math.sqrt(var / n)
    weights = np.empty(n)
    for i in range(n):
        weights[i] = 1.0 / n + (beta / (n * std)) * (x[i] - mean) if std > 0 else 1.0 / n
    return mean + beta * std, weights


@numba.njit(cache=True)
def _soft_max(x, order):
    """p-norm soft-max of x (n,) >= 0 and its weights (`smooth_surrogates._soft_max`); inf: max, one-hot."""
    n = x.size
    i_top = 0
    for i in range(n):
        if x[i] > x[i_top]:
            i_top = i
    top = x[i_top]
    weights = np.zeros(n)
    if math.isinf(order):
        weights[i_top] = 1.0
        return top, weights
    scale = max(top, 2.2250738585072014e-308)
    total = 0.0
    for i in range(n):
        ratio = x[i] / scale
        weights[i] = ratio ** (order - 1)
        total += weights[i] * ratio
    factor = total ** (1 / order - 1)
    for i in range(n):
        weights[i] *= factor
    return scale * total ** (1 / order), weights


@numba.njit(cache=True)
def _soft_min(x, temperature):
    """-T log sum exp(-x / T) and its weights (`smooth_surrogates._soft_min`); T = 0: min, one-hot."""
    n = x.size
    weights = np.zeros(n)
    if temperature <= 0:
        i_min = 0
        for i in range(n):
            if x[i] < x[i_min]:
                i_min = i
        weights[i_min] = 1.0
        return x[i_min], weights
    top = -np.inf
    for i in range(n):
        top = max(top, -x[i] / temperature)
    total = 0.0
    for i in range(n):
        weights[i] = math.exp(-x[i] / temperature - top)
        total += weights[i]
    for i in range(n):
        weights[i] /= total
    return -temperature * (top + math.log(total)), weights


@numba.njit(cache=True)
def _soft_plus(z, temperature):
    """T log(1 + exp(z / T)) and its derivative (`smooth_surrogates._soft_plus`); T = 0: the hinge."""
    n = z.size
    value = np.empty(n)
    slope = np.empty(n)
    for i in range(n):
        if temperature <= 0:
            value[i] = max(z[i], 0.0)
            slope[i] = 1.0 if z[i] > 0 else 0.0
        else:
            s = z[i] / temperature
            value[i] = temperature * (max(s, 0.0) + math.log1p(math.exp(-abs(s))))
            slope[i] = 0.5 * (1 + math.tanh(s / 2))
    return value, slope


@numba.njit(cache=True)
def _forward(model, w, p_tx, p_rx, q, psi_t, peak_order, hinge_t):
    """`smooth_surrogates.forward` of the design model: the tape `_backward` needs, the smoothed
    scalars (the first nine of `_TERMS`), and the exact surrogates (`_SCALARS`, `_EVE_ROWS`, SINR_DL)."""
    (k0, u, amp, p_sen, sig2, state, shift, bs_scale, eve_scale, code, echo_code, phi, cross, ref_power,
     dl_users, alpha_dl, ul_users, alpha_ul, ul_amp, dl_ul_interference, rho_si, eve_gain, eve_floor,
     uniform_floor, t_cell, d_cell, int_true, int_dum, off_true, off_both, beta_th, eps, sinr_bs_min,
     sinr_dl_min) = model  # fmt: skip
    n_pulses, n_tx = p_tx.shape[0], p_tx.shape[1]
    n_rx = p_rx.shape[1]
    k_dl = w.shape[1]
    n_ul = ul_users.shape[0]
    n_cells = phi.shape[1]
    n_delay = ref_power.shape[1]
    n_f = n_cells // n_delay
    n_eve = eve_gain.size
    inv_sqrt_m = 1.0 / math.sqrt(n_rx)
    # channels: steering rows, the DL users' and the Rx antennas' spherical waves, the UL channels
    a = np.empty((n_pulses, n_tx), dtype=np.complex128)
    cb = np.empty((n_pulses, n_rx), dtype=np.complex128)
    n_pts = k_dl + n_rx
    dv_tx = np.empty((n_pulses, n_pts, n_tx, 3))
    d_tx = np.empty((n_pulses, n_pts, n_tx))
    dlh = np.empty((n_pulses, k_dl, n_tx), dtype=np.complex128)
    h_si = np.empty((n_pulses, n_rx, n_tx), dtype=np.complex128)
    dv_ul = np.empty((n_pulses, n_ul, n_rx, 3))
    d_ul = np.empty((n_pulses, n_ul, n_rx))
    h_ul = np.empty((n_pulses, n_ul, n_rx), dtype=np.complex128)
    for l in range(n_pulses):
        for n in range(n_tx):
            a[l, n] = _unit(k0 * (p_tx[l, n, 0] * u[0] + p_tx[l, n, 1] * u[1] + p_tx[l, n, 2] * u[2]))
            for p in range(n_pts):
                d2 = 0.0
                for i in range(3):
                    point = dl_users[p, i] if p < k_dl else p_rx[l, p - k_dl, i]
                    dv = p_tx[l, n, i] - point
                    dv_tx[l, p, n, i] = dv
                    d2 += dv * dv
                d = math.sqrt(d2)
                d_tx[l, p, n] = d
                wave = _unit(-(k0 * d))
                if p < k_dl:
                    dlh[l, p, n] = alpha_dl[p] * wave
                else:
                    h_si[l, p - k_dl, n] = rho_si * wave
        for i in range(n_rx):
            cb[l, i] = _unit(k0 * (p_rx[l, i, 0] * u[0] + p_rx[l, i, 1] * u[1] + p_rx[l, i, 2] * u[2]))
            cb[l, i] *= inv_sqrt_m
            for j in range(n_ul):
                d2 = 0.0
                for x in range(3):
                    dv = p_rx[l, i, x] - ul_users[j, x]
                    dv_ul[l, j, i, x] = dv
                    d2 += dv * dv
                d = math.sqrt(d2)
                d_ul[l, j, i] = d
                h_ul[l, j, i] = alpha_ul[j] * _unit(k0 * d)
    # the per-pulse rows and symbols of the BS's observation
    si = np.zeros((n_pulses, n_tx), dtype=np.complex128)
    ulb = np.zeros((n_pulses, n_ul), dtype=np.complex128)
    aw = np.zeros((n_pulses, k_dl), dtype=np.complex128)
    sw = np.zeros((n_pulses, k_dl), dtype=np.complex128)
    a_st = np.empty((n_pulses, n_tx), dtype=np.complex128)
    a_s = np.zeros(n_pulses, dtype=np.complex128)
    det = np.empty(n_pulses, dtype=np.complex128)
    var = np.zeros(n_pulses)
    e_var = np.zeros(n_pulses)
    for l in range(n_pulses):
        for n in range(n_tx):
            acc = 0j
            for i in range(n_rx):
                acc += cb[l, i] * h_si[l, i, n]
            si[l, n] = acc
        for j in range(n_ul):
            acc = 0j
            for i in range(n_rx):
                acc += h_ul[l, j, i] * cb[l, i]
            ulb[l, j] = ul_amp[j] * acc
        si_s = 0j
        for n in range(n_tx):
            a_st[l, n] = a[state[l], n]
            a_s[l] += a_st[l, n]
            si_s += si[l, n]
        a_s[l] *= amp
        si_s *= amp
        for k in range(k_dl):
            acc = 0j
            acc_si = 0j
            for n in range(n_tx):
                acc += a_st[l, n] * w[n, k]
                acc_si += si[l, n] * w[n, k]
            aw[l, k] = acc
            sw[l, k] = acc_si
        det[l] = bs_scale[l] * a_s[l] * echo_code[l] + si_s * code[l]
        power_aw = 0.0
        for k in range(k_dl):
            power_aw += _abs2(aw[l, k])
        v = _abs2(bs_scale[l]) * power_aw
        for k in range(k_dl):
            v += _abs2(sw[l, k])
        for j in range(n_ul):
            v += _abs2(ulb[l, j])
        var[l] = v
        e_var[l] = _abs2(eve_scale[l]) * power_aw
    e_sh = np.empty((n_pulses, k_dl), dtype=np.complex128)
    pair = np.zeros(n_pulses, dtype=np.complex128)
    q_pair = np.empty(n_pulses, dtype=np.complex128)
    for l in range(n_pulses):
        for k in range(k_dl):
            e_sh[l, k] = bs_scale[shift[l]] * aw[shift[l], k]
            pair[l] += e_sh[l, k] * np.conj(sw[l, k])
        q_pair[l] = np.conj(q[shift[l]]) * q[l]
    # the BS's map in the reference q and Eve's echo map
    amp_bs = np.zeros(n_cells, dtype=np.complex128)
    amp_eve = np.zeros(n_cells, dtype=np.complex128)
    bs = np.zeros(n_cells)
    for l in range(n_pulses):
        det_q = det[l] * np.conj(q[l])
        pair_q = pair[l] * q_pair[l]
        e_code = eve_scale[l] * a_s[l] * echo_code[l]
        for c in range(n_cells):
            amp_bs[c] += det_q * phi[l, c]
            amp_eve[c] += e_code * phi[l, c]
            bs[c] += 2 * (pair_q * cross[l, c]).real
    echo = np.empty(n_cells)
    for d in range(n_delay):
        bs_var = 0.0
        eve_var = 0.0
        for l in range(n_pulses):
            bs_var += var[l] * _abs2(q[l]) * ref_power[l, d]
            eve_var += e_var[l] * ref_power[l, d]
        for f in range(n_f):
            c = d * n_f + f
            bs[c] += _abs2(amp_bs[c]) + bs_var
            echo[c] = p_sen * (_abs2(amp_eve[c]) + eve_var)
    maps = np.empty((n_eve, n_cells))
    for r in range(n_eve):
        for c in range(n_cells):
            maps[r, c] = eve_gain[r] * echo[c] + (eve_floor[r, 0] if uniform_floor else eve_floor[r, c // n_f])
    # the BS's surrogates
    s_bs = bs[t_cell]
    i_bs = 0.0
    for c in range(n_cells):
        i_bs += bs[c] * int_true[c]
    sinr_bs = s_bs / (i_bs + sig2)
    bs_off = bs[off_true]
    eta_bs, w_eta_bs = _threshold(bs_off, beta_th)
    theta = (s_bs - eta_bs) / (eta_bs + eps)
    s_off, w_off = _soft_max(bs_off, peak_order)
    off_max = bs_off.max()
    # Eve's, per grid point
    n_b = off_both.size
    s_et = np.empty(n_eve)
    s_ed = np.empty(n_eve)
    i_et = np.zeros(n_eve)
    i_ed = np.zeros(n_eve)
    eta_e = np.empty(n_eve)
    s_eoff = np.empty(n_eve)
    eoff_max = np.empty(n_eve)
    w_eta_e = np.empty((n_eve, n_b))  # one row for all points when the floor is uniform
    w_eoff = np.empty((n_eve, n_b))
    eta_echo = off_echo = echo_max = 0.0
    w_eta_1 = np.zeros(n_b)
    w_eoff_1 = np.zeros(n_b)
    if uniform_floor:
        echo_off = echo[off_both]
        eta_echo, w_eta_1 = _threshold(echo_off, beta_th)
        off_echo, w_eoff_1 = _soft_max(echo_off, peak_order)
        echo_max = echo_off.max()
    for r in range(n_eve):
        s_et[r] = maps[r, t_cell]
        s_ed[r] = maps[r, d_cell]
        for c in range(n_cells):
            i_et[r] += maps[r, c] * int_true[c]
            i_ed[r] += maps[r, c] * int_dum[c]
        if uniform_floor:
            eta_e[r] = eve_gain[r] * eta_echo + eve_floor[r, 0]
            s_eoff[r] = eve_gain[r] * off_echo + eve_floor[r, 0]
            eoff_max[r] = eve_gain[r] * echo_max + eve_floor[r, 0]
            w_eta_e[r] = w_eta_1
            w_eoff[r] = w_eoff_1
        else:
            row = maps[r][off_both]
            eta_r, w_eta_r = _threshold(row, beta_th)
            eoff_r, w_eoff_r = _soft_max(row, peak_order)
            eta_e[r] = eta_r
            s_eoff[r] = eoff_r
            w_eta_e[r] = w_eta_r
            w_eoff[r] = w_eoff_r
            eoff_max[r] = row.max()
    sinr_et = s_et / (i_et + sig2)
    sinr_ed = s_ed / (i_ed + sig2)
    psi, w_psi = _soft_min(sinr_ed - sinr_et, psi_t)
    psi_x = (sinr_ed - sinr_et).min()
    cross_z = (s_et - eta_e) / (eta_e + eps)
    crossing_r, w_cross = _soft_plus(cross_z, hinge_t)
    dom = thr = pk = pk_x = crossing = crossing_x = 0.0
    for r in range(n_eve):
        dom += (s_ed[r] - s_et[r]) / (s_ed[r] + s_et[r] + eps)
        thr += (s_ed[r] - eta_e[r]) / (eta_e[r] + eps)
        pk += (s_ed[r] - s_eoff[r]) / (s_ed[r] + s_eoff[r] + eps)
        pk_x += (s_ed[r] - eoff_max[r]) / (s_ed[r] + eoff_max[r] + eps)
        crossing += crossing_r[r]
        crossing_x += max(cross_z[r], 0.0)
    dom /= n_eve
    thr /= n_eve
    pk /= n_eve
    pk_x /= n_eve
    crossing /= n_eve
    crossing_x /= n_eve
    # DL SINR, eq. (5)
    hw = np.empty((n_pulses, k_dl, k_dl), dtype=np.complex128)
    wanted = np.empty((n_pulses, k_dl))
    s_dl = np.empty((n_pulses, k_dl), dtype=np.complex128)
    den_dl = np.empty((n_pulses, k_dl))
    sinr_dl = np.empty((n_pulses, k_dl))
    v_dl = 0.0
    for l in range(n_pulses):
        for k in range(k_dl):
            total = 0.0
            for mm in range(k_dl):
                acc = 0j
                for n in range(n_tx):
                    acc += dlh[l, k, n] * w[n, mm]
                hw[l, k, mm] = acc
                total += _abs2(acc)
            acc = 0j
            for n in range(n_tx):
                acc += dlh[l, k, n]
            s_dl[l, k] = amp * acc
            wanted[l, k] = _abs2(hw[l, k, k])
            den_dl[l, k] = total - wanted[l, k] + dl_ul_interference[k] + _abs2(s_dl[l, k]) + sig2
            sinr_dl[l, k] = wanted[l, k] / den_dl[l, k]
            v_dl += max(sinr_dl_min[k] - sinr_dl[l, k], 0.0)
    v_bs = max(sinr_bs_min - sinr_bs, 0.0)
    smoothed = np.array([
        psi, dom, thr, pk, crossing, sinr_bs,
        (s_bs - s_off) / (s_bs + s_off + eps), s_off / (s_bs + eps), theta,
    ])  # fmt: skip
    exact = np.array([
        s_bs, i_bs, sinr_bs, eta_bs, off_max,
        (s_bs - off_max) / (s_bs + off_max + eps), off_max / (s_bs + eps), theta,
        psi_x, dom, thr, pk_x, crossing_x, v_bs, v_dl,
    ])  # fmt: skip
    eve = np.empty((6, n_eve))
    eve[0] = s_et
    eve[1] = s_ed
    eve[2] = sinr_et
    eve[3] = sinr_ed
    eve[4] = eta_e
    eve[5] = eoff_max
    tape = (a, a_st, dv_tx, d_tx, dlh, cb, h_si, si, dv_ul, d_ul, h_ul, ulb, aw, sw, det, var, e_sh, pair, q_pair,
            amp_bs, amp_eve, s_bs, i_bs, eta_bs, w_eta_bs, s_off, w_off, s_et, s_ed, i_et, i_ed, eta_e, w_eta_e,
            s_eoff, w_eoff, w_psi, w_cross, hw, wanted, s_dl, den_dl)  # fmt: skip
    return tape, smoothed, exact, eve, sinr_dl


@numba.njit(cache=True)
def _backward(model, tape, w, q, adjoint, g_sinr_dl):
    """`smooth_surrogates.backward` of the design model: adjoint (9,) of the first nine of `_TERMS`,
    g_sinr_dl (L, K) -> dJ/dW (N, K), dJ/dP_t (L, N, 3), dJ/dP_r (L, M, 3), dJ/dq (L,)."""
    (
        k0,
        u,
        amp,
        p_sen,
        sig2,
        state,
        shift,
        bs_scale,
        eve_scale,
        code,
        echo_code,
        phi,
        cross,
        ref_power,
        _,
        _,
        _,
        _,
        ul_amp,
        _,
        _,
        eve_gain,
        _,
        uniform_floor,
        t_cell,
        d_cell,
        int_true,
        int_dum,
        off_true,
        off_both,
        _,
        eps,
        _,
        _,
    ) = model  # fmt: skip  (the channels' inputs are the tape's already)
    (a, a_st, dv_tx, d_tx, dlh, cb, h_si, si, dv_ul, d_ul, h_ul, ulb, aw, sw, det, var, e_sh, pair, q_pair,
     amp_bs, amp_eve, s_bs, i_bs, eta_bs, w_eta_bs, s_off, w_off, s_et, s_ed, i_et, i_ed, eta_e, w_eta_e,
     s_eoff, w_eoff, w_psi, w_cross, hw, wanted, s_dl, den_dl) = tape  # fmt: skip
    a_psi, a_dom, a_thr, a_pk, a_cross, a_sinr, a_xi, a_pi, a_theta = adjoint
    n_pulses, n_tx = a.shape
    n_rx = cb.shape[1]
    k_dl = w.shape[1]
    n_ul = ulb.shape[1]
    n_cells = phi.shape[1]
    n_delay = ref_power.shape[1]
    n_f = n_cells // n_delay
    n_eve = eve_gain.size
    n_b = off_both.size
    # Eve's surrogates -> her maps (R, C) -> the echo map E (C,)
    g_s_ed = np.zeros(n_eve)
    g_s_et = np.zeros(n_eve)
    g_eta = np.zeros(n_eve)
    g_s_eoff = np.zeros(n_eve)
    g_maps = np.zeros((n_eve, n_cells))
    for r in range(n_eve):
        g_x = a_psi * w_psi[r]
        den_t, den_d = i_et[r] + sig2, i_ed[r] + sig2
        g_s_ed[r] = g_x / den_d
        g_i_ed = -g_x * s_ed[r] / den_d**2
        g_s_et[r] = -g_x / den_t
        g_i_et = g_x * s_et[r] / den_t**2
        c = a_dom / n_eve
        den = s_ed[r] + s_et[r] + eps
        g_s_ed[r] += c * (2 * s_et[r] + eps) / den**2
        g_s_et[r] -= c * (2 * s_ed[r] + eps) / den**2
        c = a_thr / n_eve
        g_s_ed[r] += c / (eta_e[r] + eps)
        g_eta[r] -= c * (s_ed[r] + eps) / (eta_e[r] + eps) ** 2
        c = a_pk / n_eve
        den = s_ed[r] + s_eoff[r] + eps
        g_s_ed[r] += c * (2 * s_eoff[r] + eps) / den**2
        g_s_eoff[r] -= c * (2 * s_ed[r] + eps) / den**2
        g_z = a_cross / n_eve * w_cross[r]
        g_s_et[r] += g_z / (eta_e[r] + eps)
        g_eta[r] -= g_z * (s_et[r] + eps) / (eta_e[r] + eps) ** 2
        for cc in range(n_cells):
            g_maps[r, cc] = g_i_et * int_true[cc] + g_i_ed * int_dum[cc]
        g_maps[r, t_cell] += g_s_et[r]
        g_maps[r, d_cell] += g_s_ed[r]
    g_echo = np.zeros(n_cells)
    if uniform_floor:
        for r in range(n_eve):
            for cc in range(n_cells):
                g_echo[cc] += eve_gain[r] * g_maps[r, cc]
        g_eta_all = 0.0
        g_off_all = 0.0
        for r in range(n_eve):
            g_eta_all += eve_gain[r] * g_eta[r]
            g_off_all += eve_gain[r] * g_s_eoff[r]
        for i in range(n_b):
            g_echo[off_both[i]] += g_eta_all * w_eta_e[0, i] + g_off_all * w_eoff[0, i]
    else:
        for r in range(n_eve):
            for i in range(n_b):
                g_maps[r, off_both[i]] += g_eta[r] * w_eta_e[r, i] + g_s_eoff[r] * w_eoff[r, i]
            for cc in range(n_cells):
                g_echo[cc] += eve_gain[r] * g_maps[r, cc]
    # the BS's surrogates -> its map (C,)
    s = s_bs
    den = i_bs + sig2
    g_s = a_sinr / den
    g_i = -a_sinr * s / den**2
    d = s + s_off + eps
    g_s += a_xi * (2 * s_off + eps) / d**2
    g_off = -a_xi * (2 * s + eps) / d**2
    g_s -= a_pi * s_off / (s + eps) ** 2
    g_off += a_pi / (s + eps)
    g_s += a_theta / (eta_bs + eps)
    g_eta_bs = -a_theta * (s + eps) / (eta_bs + eps) ** 2
    g_bs = np.empty(n_cells)
    for cc in range(n_cells):
        g_bs[cc] = g_i * int_true[cc]
    g_bs[t_cell] += g_s
    for i in range(off_true.size):
        g_bs[off_true[i]] += g_eta_bs * w_eta_bs[i] + g_off * w_off[i]
    # the maps -> the per-pulse symbols
    g_echo_delay = np.zeros(n_delay)
    g_bs_delay = np.zeros(n_delay)
    for dd in range(n_delay):
        for f in range(n_f):
            g_echo_delay[dd] += g_echo[dd * n_f + f]
            g_bs_delay[dd] += g_bs[dd * n_f + f]
    g_aw = np.empty((n_pulses, k_dl), dtype=np.complex128)
    g_a_s = np.empty(n_pulses, dtype=np.complex128)
    g_det = np.empty(n_pulses, dtype=np.complex128)
    g_var = np.empty(n_pulses)
    g_pair = np.empty(n_pulses, dtype=np.complex128)
    g_q = np.empty(n_pulses, dtype=np.complex128)
    g_pair_q_all = np.empty(n_pulses, dtype=np.complex128)
    for l in range(n_pulses):
        g_e_var = 0.0
        g_var_q = 0.0
        for dd in range(n_delay):
            g_e_var += ref_power[l, dd] * (p_sen * g_echo_delay[dd])
            g_var_q += ref_power[l, dd] * g_bs_delay[dd]
        acc_eve = 0j
        g_det_q = 0j
        g_pair_q = 0j
        for cc in range(n_cells):
            ph = np.conj(phi[l, cc])
            acc_eve += (2 * p_sen * amp_eve[cc] * g_echo[cc]) * ph
            g_det_q += (2 * amp_bs[cc] * g_bs[cc]) * ph
            g_pair_q += g_bs[cc] * np.conj(cross[l, cc])
        g_pair_q *= 2
        g_pair_q_all[l] = g_pair_q
        g_a_s[l] = np.conj(eve_scale[l] * echo_code[l]) * acc_eve
        for k in range(k_dl):
            g_aw[l, k] = 2 * aw[l, k] * (_abs2(eve_scale[l]) * g_e_var)
        g_det[l] = q[l] * g_det_q
        g_var[l] = _abs2(q[l]) * g_var_q
        g_pair[l] = np.conj(q_pair[l]) * g_pair_q
        g_q[l] = (
            np.conj(g_det_q) * det[l] + 2 * q[l] * var[l] * g_var_q + np.conj(pair[l] * np.conj(q[shift[l]])) * g_pair_q
        )
    for l in range(n_pulses):
        g_q[shift[l]] += np.conj(g_pair_q_all[l]) * pair[l] * q[l]
    # the BS's echo is Eve's row a_t^H: one gradient for both
    for l in range(n_pulses):
        g_a_s[l] += np.conj(bs_scale[l] * echo_code[l]) * g_det[l]
        for k in range(k_dl):
            g_aw[l, k] += 2 * aw[l, k] * (_abs2(bs_scale[l]) * g_var[l])
    for l in range(n_pulses):
        for k in range(k_dl):
            g_aw[shift[l], k] += np.conj(bs_scale[shift[l]]) * (sw[l, k] * g_pair[l])
    g_sw = np.empty((n_pulses, k_dl), dtype=np.complex128)
    for l in range(n_pulses):
        for k in range(k_dl):
            g_sw[l, k] = 2 * sw[l, k] * g_var[l] + np.conj(g_pair[l]) * e_sh[l, k]
    # W and the per-pulse channel rows
    g_w = np.zeros((n_tx, k_dl), dtype=np.complex128)
    g_a = np.empty((n_pulses, n_tx), dtype=np.complex128)
    g_si = np.empty((n_pulses, n_tx), dtype=np.complex128)
    for l in range(n_pulses):
        g_si_s = np.conj(code[l]) * g_det[l]
        for n in range(n_tx):
            acc_a = 0j
            acc_si = 0j
            for k in range(k_dl):
                g_w[n, k] += np.conj(a_st[l, n]) * g_aw[l, k] + np.conj(si[l, n]) * g_sw[l, k]
                acc_a += g_aw[l, k] * np.conj(w[n, k])
                acc_si += g_sw[l, k] * np.conj(w[n, k])
            g_a[state[l], n] = acc_a + amp * g_a_s[l]
            g_si[l, n] = acc_si + amp * g_si_s
    g_ptx = np.zeros((n_pulses, n_tx, 3))
    g_prx = np.zeros((n_pulses, n_rx, 3))
    for l in range(n_pulses):
        for n in range(n_tx):
            c = k0 * -(np.conj(g_a[l, n]) * a[l, n]).imag
            for x in range(3):
                g_ptx[l, n, x] = c * u[x]
    # the DL SINRs -> W and the DL channel rows
    g_dlh = np.zeros((n_pulses, k_dl, n_tx), dtype=np.complex128)
    for l in range(n_pulses):
        for k in range(k_dl):
            g_wanted = g_sinr_dl[l, k] / den_dl[l, k]
            g_den = -g_sinr_dl[l, k] * wanted[l, k] / den_dl[l, k] ** 2
            for mm in range(k_dl):
                g_hw = 2 * hw[l, k, mm] * (g_wanted if mm == k else g_den)
                for n in range(n_tx):
                    g_w[n, mm] += np.conj(dlh[l, k, n]) * g_hw
                    g_dlh[l, k, n] += g_hw * np.conj(w[n, mm])
            for n in range(n_tx):
                g_dlh[l, k, n] += amp * 2 * s_dl[l, k] * g_den
    # the Rx side: the SI row and the UL coefficients through the combiner and the distances
    g_cb = np.zeros((n_pulses, n_rx), dtype=np.complex128)
    for l in range(n_pulses):
        for p in range(k_dl + n_rx):
            for n in range(n_tx):
                if p < k_dl:
                    h = dlh[l, p, n]
                    g_d = k0 * (np.conj(g_dlh[l, p, n]) * h).imag
                else:
                    i = p - k_dl
                    h = h_si[l, i, n]
                    g_cb[l, i] += np.conj(h) * g_si[l, n]
                    g_d = k0 * (np.conj(np.conj(cb[l, i]) * g_si[l, n]) * h).imag
                g_d /= d_tx[l, p, n]
                for x in range(3):
                    g_ptx[l, n, x] += g_d * dv_tx[l, p, n, x]
                    if p >= k_dl:
                        g_prx[l, p - k_dl, x] -= g_d * dv_tx[l, p, n, x]
        for j in range(n_ul):
            g_ulb = 2 * ulb[l, j] * g_var[l]
            for i in range(n_rx):
                g_h_ul = ul_amp[j] * np.conj(cb[l, i]) * g_ulb
                g_cb[l, i] += ul_amp[j] * np.conj(h_ul[l, j, i]) * g_ulb
                g_d = -k0 * (np.conj(g_h_ul) * h_ul[l, j, i]).imag / d_ul[l, j, i]
                for x in range(3):
                    g_prx[l, i, x] += g_d * dv_ul[l, j, i, x]
        for i in range(n_rx):
            c = k0 * -(np.conj(g_cb[l, i]) * cb[l, i]).imag
            for x in range(3):
                g_prx[l, i, x] += c * u[x]
    return g_w, g_ptx, g_prx, g_q


@numba.njit(cache=True)
def _exact(model, w, p_tx, p_rx, q):
    """The exact surrogates of one design: (15,) `_SCALARS`, (6, R) `_EVE_ROWS`, SINR_DL (L, K)."""
    _, _, exact, eve, sinr_dl = _forward(model, w, p_tx, p_rx, q, 0.0, np.inf, 0.0)
    return exact, eve, sinr_dl


@numba.njit(cache=True)
def _phr(g, lam, mu):
    """`gradient_method._constraint_penalty`: the PHR term of g >= 0 and d/dg (flat arrays)."""
    total = 0.0
    dpen = np.empty(g.size)
    for i in range(g.size):
        active = max(lam[i] - mu * g[i], 0.0)
        total += active * active - lam[i] * lam[i]
        dpen[i] = -active
    return total / (2 * mu), dpen


@numba.njit(cache=True)
def _geometry(xy, g_xy, step, d_min, pairs_i, pairs_j, margin, tol, mu, lam_step, lam_space):
    """`DesignProblem.geometry_terms` of one array's xy (L, N, 2) and their PHR terms, whose
    gradients are added to g_xy: (penalty, g of the steps (L-1, N), g of the spacings (L, P), exact)."""
    n_pulses, n = xy.shape[0], xy.shape[1]
    inv = 1 / max(step, 1e-3) ** 2
    g_step = np.empty((n_pulses - 1, n))
    exact = True
    c2 = (step * (1 - margin)) ** 2
    for l in range(n_pulses - 1):
        for i in range(n):
            d2 = (xy[l + 1, i, 0] - xy[l, i, 0]) ** 2 + (xy[l + 1, i, 1] - xy[l, i, 1]) ** 2
            g_step[l, i] = (c2 - d2) * inv
            exact &= d2 <= (step + tol) ** 2
    penalty, dpen = _phr(g_step.ravel(), lam_step.ravel(), mu)
    for l in range(n_pulses - 1):
        for i in range(n):
            c = (-2 * inv) * dpen[l * n + i]
            for x in range(2):
                gd = c * (xy[l + 1, i, x] - xy[l, i, x])
                g_xy[l + 1, i, x] += gd
                g_xy[l, i, x] -= gd
    n_pairs = pairs_i.size
    g_space = np.empty((n_pulses, n_pairs))
    if n_pairs:
        inv = 1 / max(d_min, 1e-3) ** 2
        c2 = (d_min * (1 + margin)) ** 2
        floor2 = max(d_min - tol, 0.0) ** 2
        for l in range(n_pulses):
            for p in range(n_pairs):
                e2 = 0.0
                for x in range(2):
                    e2 += (xy[l, pairs_i[p], x] - xy[l, pairs_j[p], x]) ** 2
                g_space[l, p] = (e2 - c2) * inv
                exact &= e2 >= floor2
        pen, dpen = _phr(g_space.ravel(), lam_space.ravel(), mu)
        penalty += pen
        for l in range(n_pulses):
            for p in range(n_pairs):
                c = (2 * inv) * dpen[l * n_pairs + p]
                for x in range(2):
                    e = c * (xy[l, pairs_i[p], x] - xy[l, pairs_j[p], x])
                    g_xy[l, pairs_i[p], x] += e
                    g_xy[l, pairs_j[p], x] -= e
    return penalty, g_step, g_space, exact


@numba.njit(cache=True)
def _stage(
    model, x, q, start_tx, start_rx, w_scale, budget, k_dl, move, psi_t, peak_order, hinge_t,
    objective_terms, objective_weights, scalar_terms, scalar_floors, scalar_scales, lam_scalar,
    dl_on, gamma_dl, lam_dl, margin, mu, step_tx, d_min_tx, step_rx, d_min_rx, tol,
    pairs_tx_i, pairs_tx_j, pairs_rx_i, pairs_rx_j, lam_step0, lam_space0, lam_step1, lam_space1,
    score_terms, score_weights, mu_bs, mu_dl, hard, floor_terms, floor_values,
):  # fmt: skip
    """`StageObjective.__call__` at the packed point x: (f, df/dx, W, P_t, P_r, the exact scalars,
    Eve's rows, SINR_DL, dJ/dq, the constraint groups' g (scalar, dl, step0, space0, step1, space1),
    whether (1b)-(1e) hold exactly, the accept rule's (phi, search, violation) of the exact surrogates)."""
    n_tx = start_tx.shape[1]
    n_pulses, n_rx = start_rx.shape[0], start_rx.shape[1]
    n_w = n_tx * k_dl
    # unpack: V from x, the positions' x/y (z from the start), W = V rescaled onto the budget
    v = np.empty((n_tx, k_dl), dtype=np.complex128)
    power = 0.0
    for i in range(n_w):
        v[i // k_dl, i % k_dl] = complex(x[i], x[n_w + i]) * w_scale
        power += _abs2(v[i // k_dl, i % k_dl])
    factor = 1.0
    if power > budget:
        factor = math.sqrt(budget / power)
    w = v * factor
    p_tx = start_tx.copy()
    p_rx = start_rx.copy()
    k0_inv = 1.0 / model[0]
    if move:
        base = 2 * n_w
        for l in range(n_pulses):
            for n in range(n_tx):
                for xy in range(2):
                    p_tx[l, n, xy] = x[base + (l * n_tx + n) * 2 + xy] * k0_inv
        base += 2 * n_pulses * n_tx
        for l in range(n_pulses):
            for i in range(n_rx):
                for xy in range(2):
                    p_rx[l, i, xy] = x[base + (l * n_rx + i) * 2 + xy] * k0_inv
    tape, smoothed, exact, eve, sinr_dl = _forward(model, w, p_tx, p_rx, q, psi_t, peak_order, hinge_t)
    # the stage's Phi_s and its adjoints (log1p of SINR_BS is the tenth term)
    terms = np.empty(10)
    terms[:9] = smoothed
    terms[9] = math.log1p(smoothed[5])
    value = 0.0
    adjoint = np.zeros(9)
    for i in range(objective_terms.size):
        t, c = objective_terms[i], objective_weights[i]
        value += c * terms[t]
        if t == 9:
            adjoint[5] -= c / (1 + smoothed[5])
        else:
            adjoint[t] -= c
    total = -value
    # the SINR_BS and BCP floors, then the DL floors: PHR terms of the normalised g >= 0
    g_scalar = np.empty(scalar_terms.size)
    for i in range(scalar_terms.size):
        g_scalar[i] = (terms[scalar_terms[i]] - scalar_floors[i]) * scalar_scales[i] - margin
    if scalar_terms.size:
        pen, dpen = _phr(g_scalar, lam_scalar, mu)
        total += pen
        for i in range(scalar_terms.size):
            adjoint[scalar_terms[i]] += dpen[i] * scalar_scales[i]
    g_sinr_dl = np.zeros(sinr_dl.shape)
    n_on = gamma_dl.size
    g_dl = np.empty(n_pulses * n_on)
    if n_on:
        for l in range(n_pulses):
            j = 0
            for k in range(k_dl):
                if dl_on[k]:
                    g_dl[l * n_on + j] = sinr_dl[l, k] / gamma_dl[j] - 1 - margin
                    j += 1
        pen, dpen = _phr(g_dl, lam_dl, mu)
        total += pen
        for l in range(n_pulses):
            j = 0
            for k in range(k_dl):
                if dl_on[k]:
                    g_sinr_dl[l, k] = dpen[l * n_on + j] / gamma_dl[j]
                    j += 1
    g_w, g_ptx, g_prx, g_q = _backward(model, tape, w, q, adjoint, g_sinr_dl)
    # dJ/dV through the power limit (W = c V / ||V|| on the sphere: the radial part removed)
    if factor != 1.0:
        norm = math.sqrt(power)
        radial = 0.0
        for n in range(n_tx):
            for k in range(k_dl):
                radial += (np.conj(v[n, k] / norm) * g_w[n, k]).real
        for n in range(n_tx):
            for k in range(k_dl):
                g_w[n, k] = factor * (g_w[n, k] - radial * (v[n, k] / norm))
    n_x = x.size
    grad = np.empty(n_x)
    for i in range(n_w):
        g = g_w[i // k_dl, i % k_dl] * w_scale
        grad[i] = g.real
        grad[n_w + i] = g.imag
    g_step0 = np.zeros((0, 0))
    g_space0 = np.zeros((0, 0))
    g_step1 = np.zeros((0, 0))
    g_space1 = np.zeros((0, 0))
    geometry_ok = True
    if move:
        g_tx = np.ascontiguousarray(g_ptx[:, :, :2])
        g_rx = np.ascontiguousarray(g_prx[:, :, :2])
        pen, g_step0, g_space0, ok0 = _geometry(
            np.ascontiguousarray(p_tx[:, :, :2]), g_tx, step_tx, d_min_tx, pairs_tx_i, pairs_tx_j, margin, tol, mu,
            lam_step0, lam_space0,
        )  # fmt: skip
        total += pen
        pen, g_step1, g_space1, ok1 = _geometry(
            np.ascontiguousarray(p_rx[:, :, :2]), g_rx, step_rx, d_min_rx, pairs_rx_i, pairs_rx_j, margin, tol, mu,
            lam_step1, lam_space1,
        )  # fmt: skip
        total += pen
        geometry_ok = ok0 and ok1
        base = 2 * n_w
        flat_tx = g_tx.ravel()
        for i in range(flat_tx.size):
            grad[base + i] = flat_tx[i] * k0_inv
        base += flat_tx.size
        flat_rx = g_rx.ravel()
        for i in range(flat_rx.size):
            grad[base + i] = flat_rx[i] * k0_inv
    groups = (g_scalar, g_dl, g_step0, g_space0, g_step1, g_space1)
    return (
        total,
        grad,
        w,
        p_tx,
        p_rx,
        exact,
        eve,
        sinr_dl,
        g_q,
        groups,
        geometry_ok,
        _score(exact, score_terms, score_weights, mu_bs, mu_dl, hard, floor_terms, floor_values),
    )


@numba.njit(cache=True)
def _score(exact, terms, weights, mu_bs, mu_dl, hard, floor_terms, floor_values):
    """`optim.stages.stage_scorer` of one design's exact surrogates (`_SCALARS`, log1p(SINR_BS) as
    `_SCORED`'s last): (phi, search value, violation); mu_dl 0 where V_DL is part of Phi (MWS)."""
    scored = np.empty(exact.size + 1)
    scored[: exact.size] = exact
    scored[exact.size] = math.log1p(exact[2])
    v_bs, v_dl = exact[13], exact[14]
    phi = 0.0
    for i in range(terms.size):
        phi += weights[i] * scored[terms[i]]
    penalty = mu_bs * v_bs + mu_dl * v_dl
    violation = v_bs + v_dl if hard else 0.0
    if floor_terms.size:
        short = 0.0
        for i in range(floor_terms.size):
            short += max(floor_values[i] - scored[floor_terms[i]], 0.0)
        violation += short
        penalty += mu_bs * short
    return phi, phi - penalty, violation

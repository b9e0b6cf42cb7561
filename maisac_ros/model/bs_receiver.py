"""The BS's DD matched filter: the paper's code reference, or the trajectory-aware one (docs/model.md §9).

``matched`` (the paper): A_BS(l_tau, f) = sum_l ybar[l] exp(-j2pi f l T_r) conj(s_ref[l - l_tau]),
s_ref = ||s_sen|| c.

``aware``: the BS knows its antenna states, so it correlates with the reference its own echo
carries toward the target, A_BS(l_tau, f) = sum_l ybar[l] exp(-j2pi f l T_r) conj(g[l] c[l - l_tau]),
g[l] = kappa a_t^H(P_t[l]) s_sen with the state of the echo at receive pulse l (the receive pulse,
or the transmit pulse with ``scenario.echo_tx_state: tx``), exactly as the echo of `signals.bs_model`.

Normalisation. The raw a_t^H(P_t) s_sen is the array factor of the uniform sensing vector
toward the target. For a static array it is one complex number, of modulus between 0 and
sqrt(N_tx) ||s_sen|| (= sqrt(N_tx) ||s_sen|| only broadside, u ⊥ the array plane; the paper's
target lies in the arrays' plane, so a static layout's modulus depends on where the antennas
are). We take kappa = ||s_sen|| sqrt(L / sum_l |a_t^H(P_t[l]) s_sen|^2), so that

* sum_l |g[l]|^2 = L ||s_sen||^2, the energy of the matched reference: every cell's noise
  floor sigma^2 sum_l |g[l]|^2 is the matched receiver's (in 'cyclic' mode), so SINR_BS and its
  requirement Gamma_BS mean the same under both receivers;
* a static array (any layout, any direction) gives g[l] = ||s_sen|| e^{j theta}, a constant
  phase that drops out of |A|^2: the aware receiver *is* the matched one, map for map
  (static and broadside, g = ||s_sen|| exactly).

kappa depends on the design but not on the signal, so A_BS stays linear in the observation:
A_BS is the matched statistic of the reweighted observation ybar[l] v[l], v[l] = conj(g[l]) / ||s_sen||.
That is how every map below is formed: the sampled map multiplies the observation by v before
`ddmap`'s code correlation, the closed form scales every coefficient of the observation model
(and the per-pulse noise variance) by v. The code kernels (`ddmap.DDKernel`) stay the same.
"""

from __future__ import annotations

import numpy as np

from maisac_ros.config import BS_RECEIVERS, Config, Scenario
from maisac_ros.model import channels as ch
from maisac_ros.model.arrays import abs2
from maisac_ros.model.ddmap import SampledMapReference
from maisac_ros.model.signals import ObservationModel, PulseChannels, bs_model, echo_indices, sensing_vector

__all__ = [
    'BS_RECEIVERS',
    'bs_map_model',
    'bs_sampled_reference',
    'echo_array_factor',
    'reference_gain',
    'reference_gain_vjp',
    'reference_weights',
    'weight_scale',
    'weighted_observation',
]


def echo_array_factor(a_t_h: np.ndarray, sc: Scenario) -> np.ndarray:
    """a_t^H(P_t) s_sen at the echo's state of each receive pulse: a_t_h (..., L, N_tx) -> (..., L) complex.

    a_t_h is a_t^H per pulse of the trajectory (`signals.PulseChannels.a_t_h`); the echo at
    receive pulse l uses the state `signals.echo_indices(sc)[2][l]`.
    """
    return a_t_h[..., echo_indices(sc)[2], :] @ sensing_vector(sc)


def weight_scale(energy: np.ndarray | float, sc: Scenario) -> np.ndarray:
    """sqrt(L / energy), the factor of v = conj(a_t^H s_sen) * factor; energy = sum_l |a_t^H s_sen|^2.

    A reference of zero energy (no sensing power toward the target at any pulse) gives v = 0 and
    an all-zero BS map rather than a division by zero.
    """
    return np.sqrt(sc.n_pulses / np.maximum(energy, np.finfo(float).tiny))


def reference_weights(a_t_h: np.ndarray, sc: Scenario) -> np.ndarray:
    """The aware receiver's per-pulse weights v[l] = conj(g[l]) / ||s_sen||: (..., L, N_tx) -> (..., L).

    sum_l |v[l]|^2 = L (module docstring: the normalisation and why).
    """
    af = echo_array_factor(a_t_h, sc)
    return np.conj(af) * weight_scale(np.sum(abs2(af), axis=-1), sc)[..., None]


def weighted_observation(model: ObservationModel, weights: np.ndarray) -> ObservationModel:
    """The observation r'[l] = v[l] r[l]: every coefficient and the noise variance scaled per pulse.

    model : a model without observer_gain (the BS's); weights : (..., L), broadcasting with the
    model's batch axes. The noise becomes per pulse: noise_power (..., L) = sigma^2 |v[l]|^2.
    """
    if model.observer_gain is not None:
        raise ValueError('weighted_observation needs a single-observer model (the BS)')
    v = np.asarray(weights)
    vk = v[..., None, :]  # over the symbol / UL-user axis
    return ObservationModel(
        code_echo=model.code_echo * v,
        code_direct=None if model.code_direct is None else model.code_direct * v,
        sym_echo=model.sym_echo * vk,
        sym_direct=None if model.sym_direct is None else model.sym_direct * vk,
        ul=model.ul * vk,
        noise_power=model.noise_power * abs2(v),
    )


def reference_gain(p_tx: np.ndarray, sc: Scenario) -> np.ndarray:
    """The aware BS's per-pulse reference g[l] (= ||s_sen|| conj(v[l])): p_tx (L, N_tx, 3) [m] -> (L,).

    What `optim.smooth_surrogates.forward` takes as ``reference`` (its q[l]; the matched receiver's
    is ||s_sen|| at every pulse).
    """
    a_t_h = ch.steering_h(np.asarray(p_tx, float), ch.target_direction(sc), ch.wavenumber(sc.wavelength_m))
    return np.sqrt(sc.p_sen) * np.conj(reference_weights(a_t_h, sc))


def reference_gain_vjp(grad_g: np.ndarray, p_tx: np.ndarray, sc: Scenario) -> np.ndarray:
    """dJ/dP_t through `reference_gain`: grad_g (L,) = dJ/dRe g + j dJ/dIm g -> (L, N_tx, 3) [1/m].

    g = kappa F with F[l] = a_t^H(P_t[s(l)]) s_sen (s: the echo's state pulse) and
    kappa = ||s_sen|| sqrt(L / E), E = sum_l |F[l]|^2. Then dJ/dF = kappa G - (kappa S / E) F with
    S = sum_l Re(conj(G[l]) F[l]), and with a = exp(j 2pi/lambda u.p) (the elements of a_t^H),
    dJ/dp[s(l), n] = -(2pi/lambda) sqrt(P_sen / N_tx) Im(conj(dJ/dF[l]) a[s(l), n]) u.
    """
    u, k0 = ch.target_direction(sc), ch.wavenumber(sc.wavelength_m)
    a_t_h = ch.steering_h(np.asarray(p_tx, float), u, k0)  # (L, N)
    state = echo_indices(sc)[2]
    f = a_t_h[state] @ sensing_vector(sc)  # (L,)
    energy = float(np.sum(abs2(f)))
    kappa = float(np.sqrt(sc.p_sen) * weight_scale(energy, sc))
    g = np.asarray(grad_g)
    grad_f = kappa * g - (kappa * float(np.sum(np.real(np.conj(g) * f))) / max(energy, np.finfo(float).tiny)) * f
    by_state = np.empty_like(grad_f)
    by_state[state] = grad_f  # the echo at receive pulse l uses state s(l): a permutation
    amp = np.sqrt(sc.p_sen / sc.n_tx)
    return (-k0 * amp * np.imag(np.conj(by_state)[:, None] * a_t_h))[..., None] * u


def bs_map_model(pc: PulseChannels, w: np.ndarray, sc: Scenario, receiver: str) -> ObservationModel:
    """The model whose matched (code) map is the BS's map under `receiver`.

    pc : per-pulse channels, batch shape (...); w : (..., N_tx, K_dl). 'matched' is
    `signals.bs_model` itself; 'aware' reweights it by `reference_weights`.
    """
    model = bs_model(pc, w, sc)
    if receiver == 'matched':
        return model
    if receiver != 'aware':
        raise ValueError(f'unknown BS receiver {receiver!r} (one of {BS_RECEIVERS})')
    return weighted_observation(model, reference_weights(pc.a_t_h, sc))


def bs_sampled_reference(
    code: np.ndarray, p_tx: np.ndarray, config: Config, receiver: str | None = None
) -> SampledMapReference:
    """`ddmap.SampledMapReference` of the BS for one design: code (L,), p_tx (L, N_tx, 3) [m].

    receiver : 'matched' | 'aware' | None (= config.sensing.bs_receiver). 'matched' ignores p_tx
    (the paper's reference); 'aware' folds v[l] into the reference, so ``.map(ybar)`` is A_BS of
    the module docstring for the combined BS samples ybar (..., L).
    """
    sc = config.scenario
    receiver = config.sensing.bs_receiver if receiver is None else receiver
    if receiver == 'matched':
        return SampledMapReference.build(code, sc)
    if receiver != 'aware':
        raise ValueError(f'unknown BS receiver {receiver!r} (one of {BS_RECEIVERS})')
    a_t_h = ch.steering_h(np.asarray(p_tx, float), ch.target_direction(sc), ch.wavenumber(sc.wavelength_m))
    return SampledMapReference.build(code, sc, pulse_weights=reference_weights(a_t_h, sc))

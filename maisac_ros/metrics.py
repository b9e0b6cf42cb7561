"""Detector-oriented surrogates of the paper's §III-§IV on expected (noise-free) DD maps.

Everything is vectorised over leading batch axes (candidate designs). Eve quantities carry an
extra Eve-grid axis before the map axes.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from . import channels as ch
from .config import Config, Scenario, SensingConfig
from .ddmap import region_masks
from .signals import sensing_vector

__all__ = ['Surrogates', 'surrogates', 'dl_sinr', 'dl_sinr_from_channels', 'threshold', 'MapRegions', 'map_regions']


@dataclass(frozen=True)
class MapRegions:
    """Masks (n_delay, n_doppler) the surrogates and the paper's detectors use."""
    true_guard: np.ndarray
    true_ring: np.ndarray
    true_rem: np.ndarray
    dum_guard: np.ndarray
    dum_ring: np.ndarray
    dum_rem: np.ndarray
    eve_off: np.ndarray    # Omega \ (G_true u G_dum): Eve's threshold / off-peak set
    bs_off: np.ndarray     # Omega \ G_true: the BS's


def map_regions(sc: Scenario, sensing: SensingConfig) -> MapRegions:
    shape = (sc.delay_bins.size, sc.doppler_bins_hz.size)
    t = region_masks(sc.true_index, shape, sensing.guard, sensing.ring)
    d = region_masks(sc.dummy_index, shape, sensing.guard, sensing.ring)
    return MapRegions(t.guard, t.ring, t.remainder, d.guard, d.ring, d.remainder,
                      eve_off=~(t.guard | d.guard), bs_off=~t.guard)


def _masked_mean(maps: np.ndarray, mask: np.ndarray) -> np.ndarray:
    if not mask.any():     # an empty region (tiny grid) contributes no interference
        return np.zeros(maps.shape[:-2])
    return maps[..., mask].mean(axis=-1)


def threshold(maps: np.ndarray, mask: np.ndarray, beta_th: float) -> np.ndarray:
    """Detection threshold mean + beta_th * std (population) over the masked cells: (...,)."""
    cells = maps[..., mask]
    return cells.mean(axis=-1) + beta_th * cells.std(axis=-1)


@dataclass(frozen=True)
class Surrogates:
    """Surrogates of one design (or a batch: every field has the batch's leading axes).

    Eve fields with a trailing N_E axis are per grid point; the rest are scalars per design.
    """
    s_bs_true: np.ndarray
    i_bs_true: np.ndarray
    sinr_bs_true: np.ndarray
    eta_bs: np.ndarray
    s_bs_off: np.ndarray
    xi_bs: np.ndarray
    pi_bs: np.ndarray
    theta_bs: np.ndarray
    s_eve_true: np.ndarray       # (..., N_E)
    s_eve_dummy: np.ndarray      # (..., N_E)
    sinr_eve_true: np.ndarray    # (..., N_E)
    sinr_eve_dummy: np.ndarray   # (..., N_E)
    eta_eve: np.ndarray          # (..., N_E)  dummy-detection threshold
    s_eve_off: np.ndarray        # (..., N_E)  strongest off-bin competitor
    psi_eve: np.ndarray
    delta_dom: np.ndarray
    delta_thr: np.ndarray
    delta_pk: np.ndarray
    true_crossing: np.ndarray    # mean_r [(S_E^true - eta_E) / (eta_E + eps)]_+ (EDD penalty)
    sinr_dl: np.ndarray          # (..., L, K_dl)
    v_bs: np.ndarray
    v_dl: np.ndarray

    def to_json(self) -> dict:
        """Plain lists/floats for a single design (design-file metrics, CLI JSON)."""
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in fields(self)}

    def take(self, index) -> 'Surrogates':
        """The surrogates of batch entry `index`."""
        return Surrogates(**{f.name: np.asarray(getattr(self, f.name))[index] for f in fields(self)})


def dl_sinr(w: np.ndarray, p_tx: np.ndarray, sc: Scenario) -> np.ndarray:
    """SINR_k^dl(W, P_t[l]) of eq. (5): w (..., N_tx, K), p_tx (..., L, N_tx, 3) -> (..., L, K)."""
    return dl_sinr_from_channels(np.conj(ch.dl_channels(p_tx, sc)), w, sc)


def dl_sinr_from_channels(dl_h: np.ndarray, w: np.ndarray, sc: Scenario) -> np.ndarray:
    """Eq. (5) from h_dl,k^H per pulse: dl_h (..., L, K, N_tx), w (..., N_tx, K) -> (..., L, K)."""
    gain = np.abs(dl_h @ w[..., None, :, :]) ** 2                   # (..., L, K, M): |h_k^H w_m|^2
    wanted = np.diagonal(gain, axis1=-2, axis2=-1)
    h_jk = ch.point_gain(sc.ul_users_m[None, :, :], sc.dl_users_m[:, None, :], sc)   # (K, J)
    ul_interf = np.sum(sc.ul_power * np.abs(h_jk) ** 2, axis=-1)                     # (K,)
    sens = np.abs(dl_h @ sensing_vector(sc)) ** 2                   # |h^H s_sen c[l]|^2, |c| = 1
    return wanted / (gain.sum(axis=-1) - wanted + ul_interf + sens + sc.noise_power)


def surrogates(bs_map: np.ndarray, eve_maps: np.ndarray, sinr_dl: np.ndarray, config: Config,
               regions: MapRegions | None = None) -> Surrogates:
    """All surrogates from noise-free expected maps.

    bs_map : (..., D, F); eve_maps : (..., N_E, D, F); sinr_dl : (..., L, K).
    """
    sc, sen = config.scenario, config.sensing
    reg = regions if regions is not None else map_regions(sc, sen)
    eps, omega, sigma2 = sen.epsilon, sen.omega, sc.noise_power
    ti, di = sc.true_index, sc.dummy_index

    s_bs = bs_map[..., ti[0], ti[1]]
    i_bs = omega * _masked_mean(bs_map, reg.true_ring) + (1 - omega) * _masked_mean(bs_map, reg.true_rem)
    sinr_bs = s_bs / (i_bs + sigma2)
    eta_bs = threshold(bs_map, reg.bs_off, sen.beta_th)
    s_bs_off = bs_map[..., reg.bs_off].max(axis=-1)
    xi = (s_bs - s_bs_off) / (s_bs + s_bs_off + eps)
    pi = s_bs_off / (s_bs + eps)
    theta = (s_bs - eta_bs) / (eta_bs + eps)

    s_et = eve_maps[..., ti[0], ti[1]]
    s_ed = eve_maps[..., di[0], di[1]]
    i_et = omega * _masked_mean(eve_maps, reg.true_ring) + (1 - omega) * _masked_mean(eve_maps, reg.true_rem)
    i_ed = omega * _masked_mean(eve_maps, reg.dum_ring) + (1 - omega) * _masked_mean(eve_maps, reg.dum_rem)
    sinr_et = s_et / (i_et + sigma2)
    sinr_ed = s_ed / (i_ed + sigma2)
    eta_e = threshold(eve_maps, reg.eve_off, sen.beta_th)
    s_eoff = eve_maps[..., reg.eve_off].max(axis=-1)
    psi = np.min(sinr_ed - sinr_et, axis=-1)
    dom = np.mean((s_ed - s_et) / (s_ed + s_et + eps), axis=-1)
    thr = np.mean((s_ed - eta_e) / (eta_e + eps), axis=-1)
    pk = np.mean((s_ed - s_eoff) / (s_ed + s_eoff + eps), axis=-1)
    crossing = np.mean(np.maximum((s_et - eta_e) / (eta_e + eps), 0.0), axis=-1)

    v_bs = np.maximum(sen.sinr_bs_min - sinr_bs, 0.0)
    v_dl = np.sum(np.maximum(sen.sinr_dl_min - sinr_dl, 0.0), axis=(-2, -1))
    return Surrogates(s_bs, i_bs, sinr_bs, eta_bs, s_bs_off, xi, pi, theta, s_et, s_ed, sinr_et, sinr_ed,
                      eta_e, s_eoff, psi, dom, thr, pk, crossing, sinr_dl, v_bs, v_dl)

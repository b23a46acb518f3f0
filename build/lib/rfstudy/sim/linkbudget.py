r"""The link budget of the paper's numbers (docs/decisions.md, "The system and the link budget").

A target at distance d, illuminated by one beam v_m = a_t(theta) of power P_m, with unit mean
reflectivity E[A^2] = 1, gives per receive antenna and slot the mean power
:math:`|\beta|^2 |a_t^H s|^2 / N_r = 10^{\Delta_\mathrm{dB}/10} g^2 P_m / N_r`,
:math:`g = (\lambda/4\pi d)^2`. Coherent integration over the N slots and the N_r receive antennas
(a matched filter on a_r(theta) and the known symbols) multiplies it by :math:`N N_r`, so

.. math:: \mathrm{SNR}(d) = 10^{\Delta_\mathrm{dB}/10}\,\frac{g(d)^2 P_m N}{\sigma_r^2}.

With 43 dBm over M_s = 8 beams at 28 GHz and sigma_r^2 = -90 dBm this is about -21 dB at 10 m and
-49 dB at 50 m, while the clutter is about +35 dB above the noise per antenna and slot: per sample
the target sits about 89 dB (10 m) to 117 dB (50 m) below the clutter.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from rfstudy.core.params import dbm_to_w
from rfstudy.sim.scene import two_way_attenuation

_ILLUMINATION = ("beam", "full")


def illumination_power(params, *, illumination: str = "beam") -> float:
    """Power on the target [W]: one of M_s equal beams, P_Tx / M_s (``beam``), or all of P_Tx (``full``)."""
    if illumination == "beam":
        return params.tx_power_w / params.system.n_beams
    if illumination == "full":
        return params.tx_power_w
    raise ValueError(f"unknown illumination {illumination!r}; known: {_ILLUMINATION}")


def target_snr_db(params, distance, *, illumination: str = "beam", integrated: bool = True) -> np.ndarray:
    r"""Per-target SNR [dB] against distance d [m] for a perfectly illuminated target.

    ``integrated=True``: after coherent integration over N slots and N_r antennas,
    :math:`10\log_{10}(10^{\Delta/10} g^2 P N / \sigma_r^2)`; ``False``: per antenna and slot,
    :math:`10\log_{10}(10^{\Delta/10} g^2 P / (N_r \sigma_r^2))`. The reflectivity offset
    :math:`\Delta` = ``system.reflectivity_offset_db`` is included.
    """
    sy = params.system
    g = two_way_attenuation(distance, params.wavelength)
    p = illumination_power(params, illumination=illumination)
    gain = sy.n_slots if integrated else 1.0 / sy.n_rx
    snr = g ** 2 * p * gain / params.noise_power_w
    return 10.0 * np.log10(snr) + sy.reflectivity_offset_db


def clutter_to_noise_db(params) -> float:
    """Clutter-to-noise ratio [dB] per receive antenna and slot: total clutter power over sigma_r^2."""
    return float(10.0 * np.log10(dbm_to_w(params.clutter.total_power_dbm) / params.noise_power_w))


def signal_to_clutter_db(params, distance, *, illumination: str = "beam") -> np.ndarray:
    """Target-to-clutter ratio [dB] per receive antenna and slot: the per-sample target power over
    the total clutter power (``clutter.total_power_dbm``). Coherent integration raises target and
    clutter alike, so this is what an estimator without clutter suppression faces."""
    snr = target_snr_db(params, distance, illumination=illumination, integrated=False)
    return snr - clutter_to_noise_db(params)


def link_budget_table(params, distances=None, *, n_points: int = 81) -> pd.DataFrame:
    """Tidy link-budget table over distance (default: ``n_points`` in [r_min, R_cell]).

    Columns: distance_m, snr_beam_db (integrated, P_Tx/M_s), snr_full_db (integrated, P_Tx),
    snr_sample_db (per antenna and slot, P_Tx/M_s), cnr_db (constant), scr_sample_db (target to
    total clutter per antenna and slot, P_Tx/M_s).
    """
    sy = params.system
    d = np.linspace(sy.r_min_m, sy.r_cell_m, n_points) if distances is None else np.asarray(distances, float)
    return pd.DataFrame(dict(
        distance_m=d,
        snr_beam_db=target_snr_db(params, d, illumination="beam"),
        snr_full_db=target_snr_db(params, d, illumination="full"),
        snr_sample_db=target_snr_db(params, d, illumination="beam", integrated=False),
        cnr_db=np.full(d.shape, clutter_to_noise_db(params)),
        scr_sample_db=signal_to_clutter_db(params, d),
    ))

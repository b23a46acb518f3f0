"""The notebooks' numbers: each notebook records a few summary values with
``rfstudy.study.notebooks.record_summary`` (``<results>/tables/<notebook>.summary.json``).

Two kinds of checks:

* **Regression** (ci profile): the values measured on the ci profile (``EXPECTED``), under the
  portable arithmetic that tests/conftest.py and ``python -m rfstudy`` pin (rfstudy.core.runtime), with
  a relative tolerance per notebook set from the *measured* spread of its numbers over every
  arithmetic setting that can differ between machines (tests/ci_spread.json, written by
  ``python tests/arithmetic_spread.py --write tests/ci_spread.json``): ``SAFETY`` times the
  largest relative deviation any setting caused, and ``EXACT`` where no setting moved a digit.
  The same script shows that the tolerances still catch a real change (one more epoch, another
  seed stream, another conditioner-drop probability or learning rate).
* **Physics** that holds on any profile: the d^-4 link budget, powers adding up, the reflectivity
  offset moving only the targets, common random numbers making beam statistics independent of the
  method, and MUSIC finding a lit, strong, clutter-free target.

The tests run after the notebook tests (tests/conftest.py orders them) and read the session's
results folder; a notebook whose summary is missing is executed here first. To check a finished
``python -m rfstudy regenerate --profile ci --out DIR`` instead:
``RFSTUDY_CI_RESULTS=DIR python -m pytest tests/test_notebook_numbers.py``.
"""
from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd
import papermill as pm
import pytest

from rfstudy.study.notebooks import NOTEBOOKS, read_summary
from rfstudy.core.params import load

NAMES = [nb.name for nb in NOTEBOOKS]
SPREAD_FILE = Path(__file__).with_name("ci_spread.json")
SAFETY = 10.0        # tolerance = SAFETY x the relative deviation measured over the arithmetic settings
EXACT = 1e-12        # where no arithmetic setting moved a digit
FLIP = 1e-6          # above: a discrete decision changed (a bound turning infinite), not rounding


def tolerance(name: str, key: str, spread: dict | None = None) -> float:
    """The relative tolerance of ci number ``name.key``: ``SAFETY`` times the larger of the key's own
    measured spread and its notebook's rounding level (the largest spread of the notebook's keys
    that moved by rounding only, below ``FLIP``), so a key that no setting happened to move still
    gets the rounding its neighbours showed; ``EXACT`` where nothing in the notebook moved."""
    if spread is None:
        spread = json.loads(SPREAD_FILE.read_text())["spread"]
    keys = spread[name]
    rounding = max((v for v in keys.values() if v < FLIP), default=0.0)
    worst = max(float(keys.get(key, 0.0)), rounding)
    return EXACT if worst == 0.0 else max(EXACT, SAFETY * worst)


# Measured on the ci profile under the portable arithmetic (python -m rfstudy regenerate --profile ci;
# tables/*.summary.json), 2026-12-21 (notebooks 06 and 07 re-recorded with cv.range_rate: doppler and plus.distance_from: base, issue 21),
# AMD EPYC (AVX2); python tests/arithmetic_spread.py re-measures them.
EXPECTED: dict[str, dict[str, float | None]] = {
    '01_system_model': {
        'clutter_to_noise_db': 35.0,
        'echo_dbm_targets_noise_boosted': -89.53922326380217,
        'echo_dbm_with_targets': -59.075237426254034,
        'echo_dbm_without_targets': -59.07523825594602,
        'scene_max_abs_angle_deg': 59.93626194856208,
        'scene_mean_distance_m': 32.526829267609706,
        'target_snr_db_r_cell': -51.72008795761664,
        'target_snr_db_r_min': -23.76128778417589,
    },
    '01b_classical_estimators': {
        'clutter_dbm_offset+0': -59.071213237013396,
        'clutter_dbm_offset+40': -59.071213237013396,
        'esprit_offset+0_gospa': 16.326321858734953,
        'esprit_offset+0_rsse_angle_deg': 11.079864957194793,
        'esprit_offset+0_rsse_distance_m': 27.71812090896935,
        'esprit_offset+40_gospa': 16.3262811039868,
        'esprit_offset+40_rsse_angle_deg': 11.08554178718806,
        'esprit_offset+40_rsse_distance_m': 27.71812090896935,
        'music_offset+0_gospa': 16.306516054050302,
        'music_offset+0_rsse_angle_deg': 20.344670841277836,
        'music_offset+0_rsse_distance_m': 27.71812090896935,
        'music_offset+40_gospa': 16.30641166518826,
        'music_offset+40_rsse_angle_deg': 20.345456758022934,
        'music_offset+40_rsse_distance_m': 27.71812090896935,
        'noise_dbm_offset+0': -90.0,
        'noise_dbm_offset+40': -90.0,
        'targets_dbm_offset+0': -161.65655111459714,
        'targets_dbm_offset+40': -121.65655111459716,
    },
    '02_vae': {
        'final_elbo_offset_buffer': -729.566162109375,
        'final_elbo_offset_held-out': -729.5746459960938,
        'final_elbo_paper_buffer': -729.4027709960938,
        'final_elbo_paper_held-out': -730.164794921875,
        'mean_energy_db_offset+0': -86.09196516351369,
        'mean_energy_db_offset+100': -85.88607968407273,
    },
    '03_ddpm': {
        'final_train_loss_offset': 1.0185378789901733,
        'final_train_loss_paper': 1.0152671337127686,
        'first_train_loss_offset': 0.7175394892692566,
        'first_train_loss_paper': 0.7175394892692566,
        'guided_rsse_angle_deg_offset': 14.054211266366185,
        'guided_rsse_angle_deg_paper': 14.147027190553692,
        'inference_rsse_angle_deg_offset': 14.032643157100688,
        'inference_rsse_angle_deg_paper': 14.12955462558634,
        'inference_rsse_distance_m_offset': 1.1447260446197638,
        'inference_rsse_distance_m_paper': 1.1505413554265373,
        'reference_rsse_angle_deg_offset': 13.91380004899625,
        'reference_rsse_angle_deg_paper': 13.91380004899625,
    },
    '04_beam_selection': {
        'ddpm_fixed_beam_hit_rate': 0.38888888888888884,
        'ddpm_fixed_illumination_db': -11.883347270840117,
        'ddpm_fixed_rsse_angle_deg': 9.967185064204743,
        'ddpm_fixed_rsse_distance_m': 0.7281253681349945,
        'ddpm_oracle_beam_hit_rate': 0.6666666666666666,
        'ddpm_oracle_illumination_db': -8.194608191022683,
        'ddpm_oracle_rsse_angle_deg': 9.782569040188406,
        'ddpm_oracle_rsse_distance_m': 0.726258988758414,
        'ddpm_predicted_beam_hit_rate': 0.47222222222222215,
        'ddpm_predicted_illumination_db': -9.676258176424575,
        'ddpm_predicted_rsse_angle_deg': 9.84398108059517,
        'ddpm_predicted_rsse_distance_m': 0.7242293381834123,
        'ddpm_random_beam_hit_rate': 0.3055555555555555,
        'ddpm_random_illumination_db': -14.033452866184914,
        'ddpm_random_rsse_angle_deg': 9.889438486991763,
        'ddpm_random_rsse_distance_m': 0.7274040761333472,
        'kf_fixed_beam_hit_rate': 0.38888888888888884,
        'kf_fixed_illumination_db': -11.883347270840117,
        'kf_fixed_rsse_angle_deg': 9.319390457334928,
        'kf_fixed_rsse_distance_m': 1.2785079112160609,
        'kf_oracle_beam_hit_rate': 0.6666666666666666,
        'kf_oracle_illumination_db': -8.194608191022683,
        'kf_oracle_rsse_angle_deg': 9.772116080461855,
        'kf_oracle_rsse_distance_m': 1.2785079112160609,
        'kf_predicted_beam_hit_rate': 0.47222222222222215,
        'kf_predicted_illumination_db': -9.64754691581323,
        'kf_predicted_rsse_angle_deg': 9.789128449887604,
        'kf_predicted_rsse_distance_m': 1.2785079112160609,
        'kf_random_beam_hit_rate': 0.3055555555555555,
        'kf_random_illumination_db': -14.033452866184914,
        'kf_random_rsse_angle_deg': 9.4256751502547,
        'kf_random_rsse_distance_m': 1.2785079112160609,
    },
    '05_evaluation': {
        'cnn_gospa': 9.458498766171042,
        'cnn_rsse_angle_deg': 9.588666632279908,
        'cnn_rsse_distance_m': 0.7606273011455863,
        'ddpm_gospa': 9.656215308860709,
        'ddpm_rsse_angle_deg': 9.84398108059517,
        'ddpm_rsse_distance_m': 0.7242293381834123,
        'esprit_gospa': 15.583670056087668,
        'esprit_rsse_angle_deg': 45.52452933352628,
        'esprit_rsse_distance_m': 27.22226282908312,
        'kf_gospa': 8.214610548459115,
        'kf_rsse_angle_deg': 9.789128449887604,
        'kf_rsse_distance_m': 1.2785079112160609,
        'music_gospa': 15.625436324618272,
        'music_rsse_angle_deg': 10.325106386085475,
        'music_rsse_distance_m': 27.22226282908312,
        'second_cnn_rsse_angle_deg': 9.624916132974834,
        'second_cnn_rsse_distance_m': 0.7582586641111129,
        'second_ddpm_rsse_angle_deg': 9.88601241130653,
        'second_ddpm_rsse_distance_m': 0.7178733276073799,
        'second_esprit_rsse_angle_deg': 67.86019286887712,
        'second_esprit_rsse_distance_m': 17.330254291507092,
        'second_kf_rsse_angle_deg': 9.86076143203748,
        'second_kf_rsse_distance_m': 1.2624368825622458,
        'second_music_found_rate_chance': 0.09670370370370374,
        'second_music_found_rate_lit': 0.7857142857142857,
        'second_music_found_rate_unlit': 0.25,
        'second_music_rsse_angle_deg': 26.458037570873284,
        'second_music_rsse_distance_m': 10.38114128954921,
        'second_stonesoup_gnn_rsse_angle_deg': 75.63490503970164,
        'second_stonesoup_gnn_rsse_distance_m': 15.622410917987544,
        'second_stonesoup_jpda_rsse_angle_deg': 77.22077378202735,
        'second_stonesoup_jpda_rsse_distance_m': 13.270111105915609,
        'stonesoup_gnn_gospa': 14.565576080986398,
        'stonesoup_gnn_rsse_angle_deg': 78.51172565764456,
        'stonesoup_gnn_rsse_distance_m': 22.753053678441628,
        'stonesoup_jpda_gospa': 14.565576080986398,
        'stonesoup_jpda_rsse_angle_deg': 78.51170121186915,
        'stonesoup_jpda_rsse_distance_m': 22.75305367844162,
    },
    '06_sensing_regimes': {
        'clutter_ge_noise_share': 1.0,
        'crb_fitted_gap_db.cnn.-55 dBm': 24.987285184524403,
        'crb_fitted_gap_db.cnn_plus.-55 dBm': 25.744467212785725,
        'crb_fitted_gap_db.ddpm.-55 dBm': 25.06020723694793,
        'crb_fitted_gap_db.ddpm_plus.-55 dBm': 25.614939482922882,
        'crb_fitted_gap_db.esprit.-55 dBm': 41.48395042191989,
        'crb_fitted_gap_db.kf.-55 dBm': 24.62998375984732,
        'crb_fitted_gap_db.music.-55 dBm': 33.63795734942024,
        'crb_fitted_gap_db.music_clutter.-55 dBm': 49.5040604536476,
        'crb_fitted_gap_db.stonesoup_gnn.-55 dBm': 39.07553309724631,
        'crb_fitted_gap_db.stonesoup_jpda.-55 dBm': 39.93131837253254,
        'crb_fitted_no_info_share.cnn.-55 dBm': 0.058823529411764705,
        'crb_fitted_no_info_share.cnn_plus.-55 dBm': 0.0625,
        'crb_fitted_no_info_share.ddpm.-55 dBm': 0.058823529411764705,
        'crb_fitted_no_info_share.ddpm_plus.-55 dBm': 0.0625,
        'crb_fitted_no_info_share.esprit.-55 dBm': 0.05555555555555555,
        'crb_fitted_no_info_share.kf.-55 dBm': 0.058823529411764705,
        'crb_fitted_no_info_share.music.-55 dBm': 0.03571428571428571,
        'crb_fitted_no_info_share.music_clutter.-55 dBm': 0.0,
        'crb_fitted_no_info_share.stonesoup_gnn.-55 dBm': 0.041666666666666664,
        'crb_fitted_no_info_share.stonesoup_jpda.-55 dBm': 0.041666666666666664,
        'crb_fitted_over_known_db.cnn.-55 dBm': 15.569158754345608,
        'crb_fitted_over_known_db.cnn_plus.-55 dBm': 14.750224146324271,
        'crb_fitted_over_known_db.ddpm.-55 dBm': 15.553726528210115,
        'crb_fitted_over_known_db.ddpm_plus.-55 dBm': 14.750224146324271,
        'crb_fitted_over_known_db.esprit.-55 dBm': 15.765249611294633,
        'crb_fitted_over_known_db.kf.-55 dBm': 15.557313659695701,
        'crb_fitted_over_known_db.music.-55 dBm': 15.725037086344598,
        'crb_fitted_over_known_db.music_clutter.-55 dBm': 1.5730944647435208,
        'crb_fitted_over_known_db.stonesoup_gnn.-55 dBm': 15.336151810743925,
        'crb_fitted_over_known_db.stonesoup_jpda.-55 dBm': 15.336151810743925,
        'crb_gap_db.cnn.-55 dBm': 47.46113748297837,
        'crb_gap_db.cnn.none': 65.72246178253393,
        'crb_gap_db.cnn_plus.-55 dBm': 48.245963235799316,
        'crb_gap_db.cnn_plus.none': 21.43533297812121,
        'crb_gap_db.ddpm.-55 dBm': 47.625508586554076,
        'crb_gap_db.ddpm.none': 66.10110381344326,
        'crb_gap_db.ddpm_plus.-55 dBm': 48.17848254711158,
        'crb_gap_db.ddpm_plus.none': 32.14890494622662,
        'crb_gap_db.esprit.-55 dBm': 65.91930272545818,
        'crb_gap_db.esprit.none': 49.2689434762778,
        'crb_gap_db.kf.-55 dBm': 48.3618764047841,
        'crb_gap_db.kf.none': 65.35506228612131,
        'crb_gap_db.music.-55 dBm': 57.68874273535925,
        'crb_gap_db.music.none': 49.323657158217,
        'crb_gap_db.music_clutter.-55 dBm': 76.90622311587111,
        'crb_gap_db.stonesoup_gnn.-55 dBm': 62.82240921556799,
        'crb_gap_db.stonesoup_gnn.none': 30.816690153977135,
        'crb_gap_db.stonesoup_jpda.-55 dBm': 62.85982709423323,
        'crb_gap_db.stonesoup_jpda.none': 30.818344660268767,
        'first_below_ref_db.cnn.-55 dBm': 100.0,
        'first_below_ref_db.cnn.none': 100.0,
        'first_below_ref_db.cnn_plus.-55 dBm': None,
        'first_below_ref_db.cnn_plus.none': 100.0,
        'first_below_ref_db.ddpm.-55 dBm': None,
        'first_below_ref_db.ddpm.none': None,
        'first_below_ref_db.ddpm_plus.-55 dBm': None,
        'first_below_ref_db.ddpm_plus.none': 100.0,
        'first_below_ref_db.esprit.-55 dBm': None,
        'first_below_ref_db.esprit.none': 100.0,
        'first_below_ref_db.kf.-55 dBm': None,
        'first_below_ref_db.kf.none': 0.0,
        'first_below_ref_db.music.-55 dBm': None,
        'first_below_ref_db.music.none': 100.0,
        'first_below_ref_db.music_clutter.-55 dBm': None,
        'first_below_ref_db.stonesoup_gnn.-55 dBm': None,
        'first_below_ref_db.stonesoup_gnn.none': 100.0,
        'first_below_ref_db.stonesoup_jpda.-55 dBm': None,
        'first_below_ref_db.stonesoup_jpda.none': 100.0,
        'full_le_rx_share': 1.0,
        'n_block_rows': 996.0,
        'n_regimes': 4.0,
        'n_target_rows': 936.0,
        'ref_grid_deg': 26.734408556679085,
        'ref_train_mean_deg': 9.687988778641136,
        'rsse_angle_assign.cnn.-55 dBm.100': 9.624916132974834,
        'rsse_angle_assign.cnn.none.100': 9.5341889445429,
        'rsse_angle_assign.cnn_plus.-55 dBm.100': 10.511514613050087,
        'rsse_angle_assign.cnn_plus.none.100': 0.05909981449978624,
        'rsse_angle_assign.ddpm.-55 dBm.100': 9.88601241130653,
        'rsse_angle_assign.ddpm.none.100': 9.927175680129386,
        'rsse_angle_assign.ddpm_plus.-55 dBm.100': 10.511514613050087,
        'rsse_angle_assign.ddpm_plus.none.100': 0.2028919032641384,
        'rsse_angle_assign.esprit.-55 dBm.0': 45.52452933352628,
        'rsse_angle_assign.esprit.-55 dBm.100': 67.86019286887712,
        'rsse_angle_assign.esprit.none.0': 37.13622649561241,
        'rsse_angle_assign.esprit.none.100': 1.5677770553337733,
        'rsse_angle_assign.grid.-55 dBm.0': 26.734408556679085,
        'rsse_angle_assign.grid.-55 dBm.100': 26.734408556679085,
        'rsse_angle_assign.grid.none.0': 26.734408556679085,
        'rsse_angle_assign.grid.none.100': 26.734408556679085,
        'rsse_angle_assign.kf.-55 dBm.0': 9.789128449887604,
        'rsse_angle_assign.kf.-55 dBm.100': 9.86076143203748,
        'rsse_angle_assign.kf.none.0': 9.448426740823392,
        'rsse_angle_assign.kf.none.100': 9.316305690770136,
        'rsse_angle_assign.music.-55 dBm.0': 10.325106386085475,
        'rsse_angle_assign.music.-55 dBm.100': 26.458037570873284,
        'rsse_angle_assign.music.none.0': 38.982542200951464,
        'rsse_angle_assign.music.none.100': 1.571083690332827,
        'rsse_angle_assign.music_clutter.-55 dBm.0': 43.40710946871633,
        'rsse_angle_assign.music_clutter.-55 dBm.100': 49.167176145670176,
        'rsse_angle_assign.persistence.-55 dBm.0': 1.5686691671990598,
        'rsse_angle_assign.persistence.-55 dBm.100': 1.5686691671990598,
        'rsse_angle_assign.persistence.none.0': 1.5686691671990598,
        'rsse_angle_assign.persistence.none.100': 1.5686691671990598,
        'rsse_angle_assign.stonesoup_gnn.-55 dBm.100': 53.78751436436047,
        'rsse_angle_assign.stonesoup_gnn.none.100': 0.17404196441136963,
        'rsse_angle_assign.stonesoup_jpda.-55 dBm.100': 55.17790794829367,
        'rsse_angle_assign.stonesoup_jpda.none.100': 0.17407511944371065,
        'rsse_angle_assign.train-mean.-55 dBm.0': 9.687988778641136,
        'rsse_angle_assign.train-mean.-55 dBm.100': 9.687988778641136,
        'rsse_angle_assign.train-mean.none.0': 9.687988778641136,
        'rsse_angle_assign.train-mean.none.100': 9.687988778641136,
        'rsse_angle_assign.truth_cv.-55 dBm.0': 0.29240234254900493,
        'rsse_angle_assign.truth_cv.-55 dBm.100': 0.29240234254900493,
        'rsse_angle_assign.truth_cv.none.0': 0.29240234254900493,
        'rsse_angle_assign.truth_cv.none.100': 0.29240234254900493,
    },
    '07_beyond_the_paper': {
        'a_claim_all': 0.0,
        'a_cnn_plus_gospa': 0.14369453012865208,
        'a_cnn_plus_rsse_angle_deg_assign': 0.1258654021953455,
        'a_cv_gospa': 0.1407509470933711,
        'a_cv_rsse_angle_deg_assign': 0.11772698777143961,
        'a_cv_unit_reflectivity_gospa': 0.45442231510376513,
        'a_cv_unit_reflectivity_rsse_angle_deg_assign': 0.1177259617579231,
        'a_cv_without_doppler_gospa': 1.4873099212772454,
        'a_cv_without_doppler_rsse_angle_deg_assign': 0.11474580326370634,
        'a_ddpm_plus_gospa': 0.18252856766633357,
        'a_ddpm_plus_rsse_angle_deg_assign': 0.16881373303436664,
        'a_echo_used': 1.0,
        'a_esprit_gospa': 12.970902118408466,
        'a_esprit_rsse_angle_deg_assign': 0.9690902570774862,
        'a_genie_cv_gospa': 0.1407509470933711,
        'a_genie_cv_rsse_angle_deg_assign': 0.11772698777143961,
        'a_grid_gospa': 17.263530360815285,
        'a_grid_rsse_angle_deg_assign': 18.75525051555102,
        'a_kf_gospa': 2.6078918853134097,
        'a_kf_rsse_angle_deg_assign': 2.801310070483266,
        'a_music_gospa': 12.95942173955658,
        'a_music_rsse_angle_deg_assign': 0.9510440633594455,
        'a_n_seeds': 4.0,
        'a_paired_cnn_plus_gospa_better': 1.0,
        'a_paired_cnn_plus_gospa_hi': 0.14120145452901317,
        'a_paired_cnn_plus_gospa_lo': -0.0635333794536502,
        'a_paired_cnn_plus_gospa_mean': 0.038834037537681484,
        'a_paired_cnn_plus_rsse_angle_deg_assign_better': 1.0,
        'a_paired_cnn_plus_rsse_angle_deg_assign_hi': 0.16233549268538847,
        'a_paired_cnn_plus_rsse_angle_deg_assign_lo': -0.07643883100734619,
        'a_paired_cnn_plus_rsse_angle_deg_assign_mean': 0.04294833083902114,
        'a_paired_cv_gospa_better': 0.0,
        'a_paired_cv_gospa_hi': 0.08849464240266336,
        'a_paired_cv_gospa_lo': -0.004939401256738411,
        'a_paired_cv_gospa_mean': 0.04177762057296247,
        'a_paired_cv_rsse_angle_deg_assign_better': 0.0,
        'a_paired_cv_rsse_angle_deg_assign_hi': 0.11944551746723156,
        'a_paired_cv_rsse_angle_deg_assign_lo': -0.017272026941377548,
        'a_paired_cv_rsse_angle_deg_assign_mean': 0.05108674526292701,
        'a_paired_cv_unit_reflectivity_gospa_better': 3.0,
        'a_paired_cv_unit_reflectivity_gospa_hi': 0.438793020658779,
        'a_paired_cv_unit_reflectivity_gospa_lo': -0.9825805155336421,
        'a_paired_cv_unit_reflectivity_gospa_mean': -0.27189374743743155,
        'a_paired_cv_unit_reflectivity_rsse_angle_deg_assign_better': 0.0,
        'a_paired_cv_unit_reflectivity_rsse_angle_deg_assign_hi': 0.1194494629597955,
        'a_paired_cv_unit_reflectivity_rsse_angle_deg_assign_lo': -0.0172739204069084,
        'a_paired_cv_unit_reflectivity_rsse_angle_deg_assign_mean': 0.051087771276443546,
        'a_paired_cv_without_doppler_gospa_better': 4.0,
        'a_paired_cv_without_doppler_gospa_hi': 0.3051422213305037,
        'a_paired_cv_without_doppler_gospa_lo': -2.9147049285523274,
        'a_paired_cv_without_doppler_gospa_mean': -1.3047813536109119,
        'a_paired_cv_without_doppler_rsse_angle_deg_assign_better': 0.0,
        'a_paired_cv_without_doppler_rsse_angle_deg_assign_hi': 0.1164516153568782,
        'a_paired_cv_without_doppler_rsse_angle_deg_assign_lo': -0.008315755815557622,
        'a_paired_cv_without_doppler_rsse_angle_deg_assign_mean': 0.05406792977066029,
        'a_paired_esprit_gospa_better': 4.0,
        'a_paired_esprit_gospa_hi': -10.547683552623653,
        'a_paired_esprit_gospa_lo': -15.029063548860613,
        'a_paired_esprit_gospa_mean': -12.788373550742133,
        'a_paired_esprit_rsse_angle_deg_assign_better': 4.0,
        'a_paired_esprit_rsse_angle_deg_assign_hi': -0.07607449444512693,
        'a_paired_esprit_rsse_angle_deg_assign_lo': -1.5244785536411123,
        'a_paired_esprit_rsse_angle_deg_assign_mean': -0.8002765240431197,
        'a_paired_genie_cv_gospa_better': 0.0,
        'a_paired_genie_cv_gospa_hi': 0.08849464240266336,
        'a_paired_genie_cv_gospa_lo': -0.004939401256738411,
        'a_paired_genie_cv_gospa_mean': 0.04177762057296247,
        'a_paired_genie_cv_rsse_angle_deg_assign_better': 0.0,
        'a_paired_genie_cv_rsse_angle_deg_assign_hi': 0.11944551746723156,
        'a_paired_genie_cv_rsse_angle_deg_assign_lo': -0.017272026941377548,
        'a_paired_genie_cv_rsse_angle_deg_assign_mean': 0.05108674526292701,
        'a_paired_kf_gospa_better': 4.0,
        'a_paired_kf_gospa_hi': 2.8134414868477107,
        'a_paired_kf_gospa_lo': -7.664168122141862,
        'a_paired_kf_gospa_mean': -2.4253633176470757,
        'a_paired_kf_rsse_angle_deg_assign_better': 4.0,
        'a_paired_kf_rsse_angle_deg_assign_hi': 4.27531236442033,
        'a_paired_kf_rsse_angle_deg_assign_lo': -9.540305039318127,
        'a_paired_kf_rsse_angle_deg_assign_mean': -2.632496337448899,
        'a_paired_music_gospa_better': 4.0,
        'a_paired_music_gospa_hi': -10.575197331420789,
        'a_paired_music_gospa_lo': -14.978589012359702,
        'a_paired_music_gospa_mean': -12.776893171890245,
        'a_paired_music_rsse_angle_deg_assign_better': 4.0,
        'a_paired_music_rsse_angle_deg_assign_hi': -0.03772838708943416,
        'a_paired_music_rsse_angle_deg_assign_lo': -1.5267322735607234,
        'a_paired_music_rsse_angle_deg_assign_mean': -0.7822303303250788,
        'a_paired_persistence_gospa_better': 4.0,
        'a_paired_persistence_gospa_hi': -0.30574286593930944,
        'a_paired_persistence_gospa_lo': -1.4484492322689175,
        'a_paired_persistence_gospa_mean': -0.8770960491041135,
        'a_paired_persistence_rsse_angle_deg_assign_better': 4.0,
        'a_paired_persistence_rsse_angle_deg_assign_hi': -0.01272687674290307,
        'a_paired_persistence_rsse_angle_deg_assign_lo': -1.5322084231132558,
        'a_paired_persistence_rsse_angle_deg_assign_mean': -0.7724676499280794,
        'a_paired_stonesoup_gnn_gospa_better': 4.0,
        'a_paired_stonesoup_gnn_gospa_hi': 0.3985404733825051,
        'a_paired_stonesoup_gnn_gospa_lo': -2.1939319444710996,
        'a_paired_stonesoup_gnn_gospa_mean': -0.8976957355442972,
        'a_paired_stonesoup_gnn_relax_calibrated_gospa_better': 4.0,
        'a_paired_stonesoup_gnn_relax_calibrated_gospa_hi': 0.14920547421089347,
        'a_paired_stonesoup_gnn_relax_calibrated_gospa_lo': -2.280333032376403,
        'a_paired_stonesoup_gnn_relax_calibrated_gospa_mean': -1.0655637790827548,
        'a_paired_stonesoup_gnn_relax_calibrated_rsse_angle_deg_assign_better': 0.0,
        'a_paired_stonesoup_gnn_relax_calibrated_rsse_angle_deg_assign_hi': 0.11809494688097569,
        'a_paired_stonesoup_gnn_relax_calibrated_rsse_angle_deg_assign_lo': -0.01299320901846638,
        'a_paired_stonesoup_gnn_relax_calibrated_rsse_angle_deg_assign_mean': 0.05255086893125465,
        'a_paired_stonesoup_gnn_relax_gospa_better': 4.0,
        'a_paired_stonesoup_gnn_relax_gospa_hi': 0.3938418692674317,
        'a_paired_stonesoup_gnn_relax_gospa_lo': -2.1940820903925964,
        'a_paired_stonesoup_gnn_relax_gospa_mean': -0.9001201105625825,
        'a_paired_stonesoup_gnn_relax_rsse_angle_deg_assign_better': 0.0,
        'a_paired_stonesoup_gnn_relax_rsse_angle_deg_assign_hi': 0.11972569216184575,
        'a_paired_stonesoup_gnn_relax_rsse_angle_deg_assign_lo': -0.017561400390825717,
        'a_paired_stonesoup_gnn_relax_rsse_angle_deg_assign_mean': 0.051082145885510015,
        'a_paired_stonesoup_gnn_rsse_angle_deg_assign_better': 0.0,
        'a_paired_stonesoup_gnn_rsse_angle_deg_assign_hi': 0.11520726427156214,
        'a_paired_stonesoup_gnn_rsse_angle_deg_assign_lo': 0.0049421463217794795,
        'a_paired_stonesoup_gnn_rsse_angle_deg_assign_mean': 0.06007470529667081,
        'a_paired_stonesoup_jpda_gospa_better': 4.0,
        'a_paired_stonesoup_jpda_gospa_hi': 0.3985366132123398,
        'a_paired_stonesoup_jpda_gospa_lo': -2.1939385664136966,
        'a_paired_stonesoup_jpda_gospa_mean': -0.8977009766006785,
        'a_paired_stonesoup_jpda_rsse_angle_deg_assign_better': 0.0,
        'a_paired_stonesoup_jpda_rsse_angle_deg_assign_hi': 0.11521148806559292,
        'a_paired_stonesoup_jpda_rsse_angle_deg_assign_lo': 0.004936515036885851,
        'a_paired_stonesoup_jpda_rsse_angle_deg_assign_mean': 0.06007400155123938,
        'a_persistence_gospa': 1.059624616770447,
        'a_persistence_rsse_angle_deg_assign': 0.9412813829624461,
        'a_point_point_vs_cnn_plus_gospa_better': 1.0,
        'a_point_point_vs_cnn_plus_gospa_hi': 0.14120145452901317,
        'a_point_point_vs_cnn_plus_gospa_lo': -0.0635333794536502,
        'a_point_point_vs_cnn_plus_gospa_mean': 0.038834037537681484,
        'a_point_point_vs_cnn_plus_rsse_angle_deg_assign_better': 1.0,
        'a_point_point_vs_cnn_plus_rsse_angle_deg_assign_hi': 0.16233549268538847,
        'a_point_point_vs_cnn_plus_rsse_angle_deg_assign_lo': -0.07643883100734619,
        'a_point_point_vs_cnn_plus_rsse_angle_deg_assign_mean': 0.04294833083902114,
        'a_point_point_vs_sample_mean_gospa_better': 2.0,
        'a_point_point_vs_sample_mean_gospa_hi': 0.022547300425186597,
        'a_point_point_vs_sample_mean_gospa_lo': -0.0129591665495308,
        'a_point_point_vs_sample_mean_gospa_mean': 0.004794066937827898,
        'a_point_point_vs_sample_mean_rsse_angle_deg_assign_better': 2.0,
        'a_point_point_vs_sample_mean_rsse_angle_deg_assign_hi': 0.025406291452607015,
        'a_point_point_vs_sample_mean_rsse_angle_deg_assign_lo': -0.013884337712780009,
        'a_point_point_vs_sample_mean_rsse_angle_deg_assign_mean': 0.005760976869913503,
        'a_point_sample_mean_vs_cnn_plus_gospa_better': 1.0,
        'a_point_sample_mean_vs_cnn_plus_gospa_hi': 0.14658396325783402,
        'a_point_sample_mean_vs_cnn_plus_gospa_lo': -0.07850402205812686,
        'a_point_sample_mean_vs_cnn_plus_gospa_mean': 0.034039970599853586,
        'a_point_sample_mean_vs_cnn_plus_rsse_angle_deg_assign_better': 1.0,
        'a_point_sample_mean_vs_cnn_plus_rsse_angle_deg_assign_hi': 0.16873440596608738,
        'a_point_sample_mean_vs_cnn_plus_rsse_angle_deg_assign_lo': -0.09435969802787211,
        'a_point_sample_mean_vs_cnn_plus_rsse_angle_deg_assign_mean': 0.037187353969107634,
        'a_stonesoup_gnn_gospa': 1.0802243032106307,
        'a_stonesoup_gnn_relax_calibrated_gospa': 1.2480923467490883,
        'a_stonesoup_gnn_relax_calibrated_rsse_angle_deg_assign': 0.11626286410311198,
        'a_stonesoup_gnn_relax_gospa': 1.082648678228916,
        'a_stonesoup_gnn_relax_rsse_angle_deg_assign': 0.11773158714885662,
        'a_stonesoup_gnn_rsse_angle_deg_assign': 0.10873902773769584,
        'a_stonesoup_jpda_gospa': 1.0802295442670122,
        'a_stonesoup_jpda_rsse_angle_deg_assign': 0.10873973148312727,
        'a_train-mean_gospa': 9.423237594772466,
        'a_train-mean_rsse_angle_deg_assign': 8.953174906863406,
        'a_truth_cv_gospa': 0.09416524847331631,
        'a_truth_cv_rsse_angle_deg_assign': 0.081550170327667,
        'b_cnn_plus_gospa': 10.099784401139166,
        'b_cnn_plus_rsse_angle_deg_assign': 10.511514613050087,
        'b_cv_gospa': 8.36911486098659,
        'b_cv_rsse_angle_deg_assign': 54.44299183628743,
        'b_ddpm_plus_gospa': 10.099784401139166,
        'b_ddpm_plus_rsse_angle_deg_assign': 10.511514613050087,
        'b_echo_used': 0.0,
        'b_esprit_gospa': 14.926817624569367,
        'b_esprit_rsse_angle_deg_assign': 67.86019286887712,
        'b_genie_cv_gospa': 9.491899255326171,
        'b_genie_cv_rsse_angle_deg_assign': 50.124651401841675,
        'b_grid_gospa': 17.320508075688775,
        'b_grid_rsse_angle_deg_assign': 26.734408556679085,
        'b_kf_gospa': 8.310710183594828,
        'b_kf_rsse_angle_deg_assign': 9.86076143203748,
        'b_music_gospa': 13.189636897052123,
        'b_music_rsse_angle_deg_assign': 26.458037570873284,
        'b_persistence_gospa': 1.5807569328644677,
        'b_persistence_rsse_angle_deg_assign': 1.5686691671990598,
        'b_stonesoup_gnn_gospa': 9.731088624132255,
        'b_stonesoup_gnn_rsse_angle_deg_assign': 53.78751436436047,
        'b_stonesoup_jpda_gospa': 10.825791476406122,
        'b_stonesoup_jpda_rsse_angle_deg_assign': 55.17790794829367,
        'b_train-mean_gospa': 9.523475020243334,
        'b_train-mean_rsse_angle_deg_assign': 9.687988778641136,
        'b_truth_cv_gospa': 0.29718217754267867,
        'b_truth_cv_rsse_angle_deg_assign': 0.29240234254900493,
        'c_cnn_plus_gospa': 10.099784401139166,
        'c_cnn_plus_rsse_angle_deg_assign': 10.511514613050087,
        'c_cv_gospa': 14.56559129119635,
        'c_cv_rsse_angle_deg_assign': 78.13922874952134,
        'c_ddpm_plus_gospa': 10.099784401139166,
        'c_ddpm_plus_rsse_angle_deg_assign': 10.511514613050087,
        'c_echo_used': 0.0,
        'c_esprit_gospa': 15.583670056087668,
        'c_esprit_rsse_angle_deg_assign': 45.52452933352628,
        'c_genie_cv_gospa': 14.56559129119635,
        'c_genie_cv_rsse_angle_deg_assign': 78.37700864198305,
        'c_grid_gospa': 17.320508075688775,
        'c_grid_rsse_angle_deg_assign': 26.734408556679085,
        'c_kf_gospa': 8.214610548459115,
        'c_kf_rsse_angle_deg_assign': 9.789128449887604,
        'c_music_gospa': 15.625436324618272,
        'c_music_rsse_angle_deg_assign': 10.325106386085475,
        'c_persistence_gospa': 1.5807569328644677,
        'c_persistence_rsse_angle_deg_assign': 1.5686691671990598,
        'c_stonesoup_gnn_gospa': 14.565576080986398,
        'c_stonesoup_gnn_rsse_angle_deg_assign': 78.51172565764456,
        'c_stonesoup_jpda_gospa': 14.565576080986398,
        'c_stonesoup_jpda_rsse_angle_deg_assign': 78.51170121186915,
        'c_train-mean_gospa': 9.523475020243334,
        'c_train-mean_rsse_angle_deg_assign': 9.687988778641136,
        'c_truth_cv_gospa': 0.29718217754267867,
        'c_truth_cv_rsse_angle_deg_assign': 0.29240234254900493,
    },
}


def _summary(name: str, results) -> dict:
    path = results / "tables" / f"{name}.summary.json"
    if not path.exists():                     # run alone: execute the notebook first
        nb = next(n for n in NOTEBOOKS if n.name == name)
        out_nb = results / "notebooks" / f"{name}.ipynb"
        out_nb.parent.mkdir(parents=True, exist_ok=True)
        pm.execute_notebook(str(nb.path), str(out_nb), kernel_name="python3", cwd=str(nb.path.parent),
                            progress_bar=False, parameters={"profile": "ci", "out_dir": str(results)})
    return read_summary(results, name)


@pytest.fixture(scope="module")
def results(session_results):
    """The session's results folder, or ``$RFSTUDY_CI_RESULTS`` (a finished ``regenerate --profile
    ci --out DIR``) to check an existing run without executing the notebooks again."""
    env = os.environ.get("RFSTUDY_CI_RESULTS")
    return Path(env) if env else session_results


class _Summaries(dict):
    """Each notebook's summary, read (or produced) when a test first asks for it."""

    def __init__(self, results):
        super().__init__()
        self.results = results

    def __missing__(self, name):
        self[name] = _summary(name, self.results)
        return self[name]


@pytest.fixture(scope="module")
def summaries(results):
    return _Summaries(results)


@pytest.mark.notebooks
@pytest.mark.parametrize("name", NAMES)
def test_summary_matches_the_ci_measurement(summaries, name):
    if name not in EXPECTED:
        pytest.skip(f"no ci values recorded for {name}: add its record_summary keys to EXPECTED")
    got, want = summaries[name], EXPECTED[name]
    assert set(got) == set(want), f"{name}: keys changed: {sorted(set(got) ^ set(want))}"
    for key, value in want.items():
        if value is None:
            assert got[key] is None, f"{name}.{key}"
        else:
            rel = tolerance(name, key)
            assert got[key] == pytest.approx(value, rel=rel, abs=1e-12), f"{name}.{key} (rel {rel:.1e})"


# Physics, on the recorded numbers (any profile) ---------------------------------------------------
@pytest.mark.notebooks
def test_link_budget_and_echo_powers(summaries):
    s, P = summaries["01_system_model"], load("ci")
    # SNR ~ g^2 ~ d^-4 after integration: 40 log10(R_cell / r_min) dB from r_min to R_cell
    assert s["target_snr_db_r_min"] - s["target_snr_db_r_cell"] == pytest.approx(
        40 * math.log10(P.system.r_cell_m / P.system.r_min_m), rel=1e-12)
    # on the profile's link budget (offset 0) the targets add nothing visible to clutter + noise,
    # which is above the noise floor; boosted targets without clutter are above the noise too
    assert P.system.reflectivity_offset_db == 0.0
    assert s["echo_dbm_with_targets"] == pytest.approx(s["echo_dbm_without_targets"], abs=0.01)
    assert s["echo_dbm_without_targets"] > P.system.noise_power_dbm + 10
    assert s["echo_dbm_targets_noise_boosted"] > P.system.noise_power_dbm
    assert s["scene_max_abs_angle_deg"] <= P.system.sector_half_width_deg + 1e-9
    assert P.system.r_min_m <= s["scene_mean_distance_m"] <= P.system.r_cell_m


@pytest.mark.notebooks
def test_offset_moves_only_the_targets(summaries):
    s = summaries["01b_classical_estimators"]
    offsets = sorted({k.split("_offset")[1] for k in s if k.startswith("targets_dbm_offset")}, key=float)
    lo, hi = offsets[0], offsets[-1]
    assert s[f"targets_dbm_offset{hi}"] - s[f"targets_dbm_offset{lo}"] == pytest.approx(float(hi) - float(lo), rel=1e-9)
    assert s[f"clutter_dbm_offset{hi}"] == pytest.approx(s[f"clutter_dbm_offset{lo}"], rel=1e-12)


@pytest.mark.notebooks
def test_the_offset_changes_the_echo_not_the_scene(summaries):
    """The echo-free reference (the running mean of the training states, Norm_x) is the same in
    both scenarios of notebook 03: the reflectivity offset changes the echo only."""
    s = summaries["03_ddpm"]
    assert s["reference_rsse_angle_deg_offset"] == s["reference_rsse_angle_deg_paper"]


@pytest.mark.notebooks
def test_beam_statistics_do_not_depend_on_the_method_under_prediction_free_policies(results):
    """Common random numbers: under fixed / random / oracle beams the probed beams, and so the beam
    hit rate and the illumination, are the same for every method."""
    t = pd.read_csv(results / "tables" / "beam_policies.csv")
    for policy, g in t[t["policy"] != "predicted"].groupby("policy"):
        assert g["beam_hit_rate"].nunique() == 1 and np.ptp(g["illumination_db"]) < 1e-9, policy


@pytest.mark.notebooks
def test_every_method_sees_the_same_scene(results):
    t = pd.read_parquet(results / "tables" / "closed_loop.parquet")
    truth = t.groupby(["seed", "Q", "block"])[["true_angles_deg", "true_distances_m"]].nunique()
    assert (truth == 1).all().all()


@pytest.mark.notebooks
def test_lit_targets_are_found_more_often_than_chance(summaries):
    s = summaries["05_evaluation"]
    if "second_music_found_rate_lit" in s and s["second_music_found_rate_lit"] is not None:
        assert s["second_music_found_rate_lit"] >= s["second_music_found_rate_chance"]


# Physics of the estimators on any profile (no notebook) -------------------------------------------
@pytest.mark.parametrize("profile", ["ci", "quick", "paper"])
def test_music_finds_a_lit_strong_clutter_free_target(profile):
    """One target, no clutter, reflectivity raised 60 dB, a beam pointed at it: MUSIC's estimate is
    within 2 deg (on the paper's link budget the same target is 21 dB under the noise at 10 m)."""
    from rfstudy.estimators import doa
    from rfstudy.sim.array import codebook_angles
    from rfstudy.sim.echo import equal_powers
    from rfstudy.sim.scene import Scene, simulate_block

    P = load(profile, **{"clutter.n_patches": 0, "system.reflectivity_offset_db": 60.0})
    scene = Scene(P, 1, seed=3)
    theta = scene.truth().angles[0]
    beams = np.argsort(np.abs(codebook_angles(P.system.codebook_size) - theta))[:P.system.n_beams]
    blk = simulate_block(scene, np.sort(beams), equal_powers(P))
    est = doa.music(blk.echo, 1, grid=P.doa.music_grid, sector=P.sector_half_width)
    assert abs(np.degrees(est[0] - theta)) < 2.0


def test_paper_link_budget():
    """The paper's literal numbers: a perfectly illuminated target at 10 m is -20.8 dB after
    coherent integration, -48.7 dB at 50 m; the clutter is 35 dB above the noise."""
    from rfstudy.sim import linkbudget

    P = load("paper")
    np.testing.assert_allclose(linkbudget.target_snr_db(P, [10.0, 50.0]), [-20.751, -48.710], atol=1e-3)
    assert linkbudget.clutter_to_noise_db(P) == pytest.approx(35.0, abs=1e-9)


@pytest.mark.notebooks
def test_06_sensing_regimes_numbers(summaries):
    """The sensing-regime map on ci: the bounds' ordering on every block, the references' and the
    first-offset keys, and the subspace methods reading a strong, clutter-free echo."""
    from rfstudy.study import sweep

    P = load("ci")
    s = summaries["06_sensing_regimes"]
    assert s["n_regimes"] == len(sweep.regimes(P))
    assert s["full_le_rx_share"] == 1.0 and s["clutter_ge_noise_share"] == 1.0
    grid = set(P.sweep.offsets_db) | set(P.sweep.coarse_offsets_db)
    firsts = {k: v for k, v in s.items() if k.startswith("first_below_ref_db.")}
    assert len(firsts) == len({(m, r["clutter_dbm"]) for r in sweep.regimes(P) for m in r["methods"]})
    assert all(v is None or v in grid for v in firsts.values())
    hi, lo = max(P.sweep.offsets_db), min(P.sweep.offsets_db)
    ref = min(s["ref_train_mean_deg"], s["ref_grid_deg"])
    for m in ("music", "esprit"):
        assert s[f"rsse_angle_assign.{m}.none.{hi:g}"] < ref
        assert s[f"rsse_angle_assign.{m}.none.{hi:g}"] < s[f"rsse_angle_assign.{m}.none.{lo:g}"]
        assert s[f"first_below_ref_db.{m}.none"] is not None and s[f"first_below_ref_db.{m}.none"] <= hi
        if hi == 100.0:
            gap = s.get(f"crb_gap_db.{m}.none")
            assert gap is not None and math.isfinite(gap) and gap > 0


@pytest.mark.notebooks
def test_07_beyond_the_paper_numbers(summaries):
    s = summaries["07_beyond_the_paper"]
    assert s["a_n_seeds"] == 4.0                                   # ci: seed 0 plus extra_seeds = 3
    assert all(v is not None and math.isfinite(v) for v in s.values())
    assert s["a_claim_all"] in (0.0, 1.0)
    # without clutter at +100 dB the echo carries the targets: ESPRIT beats the uniform grid that
    # never looks at the echo (ci's ddpm_plus, 2 pre-training epochs on 48 blocks, is not asked to)
    assert s["a_esprit_rsse_angle_deg_assign"] < s["a_grid_rsse_angle_deg_assign"]
    for r in "abc":                                                # angles inside the sector
        assert 0.0 < s[f"{r}_ddpm_plus_rsse_angle_deg_assign"] < 120.0 * 3 ** 0.5
        for m in ("ddpm_plus", "cnn_plus", "esprit"):              # GOSPA <= sqrt(Q c^2), Q = 3, c = 10
            assert 0.0 <= s[f"{r}_{m}_gospa"] <= 10.0 * 3 ** 0.5 * 1.01


_NUMBER = re.compile(r"[−-]?\d+(?:\.\d+)?")


def _numbers_within_print_precision(got: str, want: str) -> bool:
    """The same text, with every printed number equal or one unit of its last digit apart (a ci
    number on a rounding boundary may print one digit off on another CPU, inside its tolerance)."""
    a, b = _NUMBER.split(got), _NUMBER.split(want)
    if a != b:
        return False
    for x, y in zip(_NUMBER.findall(got), _NUMBER.findall(want)):
        if x != y:
            unit = 10.0 ** -len(x.split(".")[1]) if "." in x else 1.0
            if abs(float(x.replace("−", "-")) - float(y.replace("−", "-"))) > unit * 1.0001:
                return False
    return True


@pytest.mark.notebooks
def test_the_committed_findings_are_the_ci_tables(summaries, results):
    """docs/findings.md is docs/findings.template.md rendered from the recorded ci numbers
    (``EXPECTED``; python -m rfstudy report --profile ci --results DIR --write docs/findings.md on
    the run they were recorded from), and the template renders from this session's tables too.
    This session's numbers are held to ``EXPECTED`` within their measured tolerances by
    test_summary_matches_the_ci_measurement, not to the findings' print precision: where the
    arithmetic of another CPU flips a discrete decision of a closed loop (tests/ci_spread.json) a
    printed digit may differ, inside the tolerance."""
    from rfstudy.study import report

    for name in NAMES:                       # every notebook's summary, produced if missing
        summaries[name]
    report.report(results, load("ci"))      # every placeholder has its number in these tables
    recorded = report.report_from(EXPECTED, load("ci"))
    committed = (report.REPO / "docs" / "findings.md").read_text(encoding="utf-8")
    assert recorded == committed or _numbers_within_print_precision(recorded, committed), (
        "docs/findings.md is not the recorded ci numbers: regenerate it with python -m rfstudy report --profile ci "
        "--results <ci results> --write docs/findings.md from the run EXPECTED was recorded from")


def test_the_findings_template_types_no_result_by_hand():
    """Outside its placeholders the template holds no decimal number: results come from the tables."""
    from rfstudy.study import report

    text = re.sub(r"\{\{.*?\}\}", "", report.TEMPLATE.read_text(encoding="utf-8"), flags=re.S)
    assert not re.findall(r"(?<![\w.])\d+\.\d+(?![\w.-]*e)", text)

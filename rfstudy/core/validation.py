"""The rules of a parameter tree, in one place: every range (:data:`SIZE_RANGES`,
:data:`LIST_RANGES`, :data:`FLOAT_RANGES`), every relation between keys, section by section
(:data:`SECTION_CHECKS`), the allowed values of every option, read from the module that uses them
(:data:`CHOICES`), and the memory estimate (:mod:`rfstudy.core.budget`). Each typed section of
:mod:`rfstudy.core.settings` checks itself with :func:`section_problems`;
:func:`rfstudy.core.settings.validate` builds them all and raises
:class:`~rfstudy.core.checks.ParamsError` naming the file and the key.
"""
from __future__ import annotations

import re
from typing import Any, Callable, Iterator

from rfstudy.core.checks import scheduler_problem, short

# Allowed values of the options -------------------------------------------------------------------
# Each option's allowed values are exported once, by the module that uses them; validation reads
# them from there by name ("module:NAME", resolved when a profile is validated), so this module
# imports nothing of the library at import time. A list-valued key (run.methods) must hold only
# allowed values; a dict (METHODS) allows its keys.
CHOICES: dict[str, str] = {
    "system.symbols": "rfstudy.sim.echo:SYMBOLS",
    "system.initial_beams": "rfstudy.sim.scene:INITIAL_BEAMS",
    "scene.log_amp_noise": "rfstudy.sim.scene:LOG_AMP_NOISE",
    "clutter.power_reference": "rfstudy.sim.scene:POWER_REFERENCES",
    "features.echo_input": "rfstudy.estimators.features:ECHO_INPUTS",
    "ddpm.sigma": "rfstudy.models.ddpm:SIGMAS",
    "ddpm.device": "rfstudy.models:DEVICES",
    "cnn.device": "rfstudy.models:DEVICES",
    "beams.weight": "rfstudy.estimators.beams:WEIGHTS",
    "beams.policy": "rfstudy.estimators.beams:POLICIES",
    "beams.score_over": "rfstudy.estimators.beams:SCORE_OVER",
    "kf.mode": "rfstudy.trackers.kalman:MODES",
    "doa.esprit": "rfstudy.estimators.doa:ESPRIT_METHODS",
    "doa.clutter_suppression": "rfstudy.estimators.doa:CLUTTER_SUPPRESSIONS",
    "run.methods": "rfstudy.trackers:METHODS",
    "run.executor": "rfstudy.study.executor:EXECUTORS",
    "optim.adam": "rfstudy.models:ADAM_KINDS",
    "ddpm.sampler": "rfstudy.models.sampling:SAMPLERS",
    "run.extra_methods": "rfstudy.trackers:METHODS",
    "sweep.fine_methods": "rfstudy.trackers:METHODS",
    "sweep.clutter_methods": "rfstudy.trackers:METHODS",
    "run.beyond_methods": "rfstudy.trackers:METHODS",
    "plus.subspace": "rfstudy.trackers.plus.components:SUBSPACES",
    "plus.pretrain_beams": "rfstudy.trackers.plus:PRETRAIN_BEAMS",
    "plus.base_tracker": "rfstudy.trackers.plus.history:BASE_TRACKERS",
    "plus.distance_from": "rfstudy.trackers.plus.history:DISTANCES_FROM",
    "ddpm_plus.sigma": "rfstudy.models.ddpm:SIGMAS",
    "ddpm_plus.point": "rfstudy.core.types:POINT_RULES",
    "ddpm_plus.device": "rfstudy.models:DEVICES",
    "cnn_plus.device": "rfstudy.models:DEVICES",
    "cnn_plus.loss": "rfstudy.models.cnn:LOSSES",
    "stonesoup.detector": "rfstudy.trackers.stonesoup:DETECTORS",
    "cv.detector": "rfstudy.trackers.cv:DETECTORS",
    "cv.association": "rfstudy.trackers.cv:ASSOCIATIONS",
    "cv.range_rate": "rfstudy.trackers.cv:RANGE_RATES",
    "cv.motion": "rfstudy.trackers.kalman:MOTIONS",
    "stonesoup.coordinates": "rfstudy.trackers.stonesoup:COORDINATES",
    "stonesoup.updater": "rfstudy.trackers.stonesoup:UPDATERS",
}


def allowed(key: str) -> tuple:
    """The allowed values of option ``key`` (a key of :data:`CHOICES`), from the owning module."""
    import importlib

    module, name = CHOICES[key].split(":")
    values = getattr(importlib.import_module(module), name)
    return tuple(values)


def _get(d: dict, dotted: str):
    for part in dotted.split("."):
        d = d[part]
    return d


# Validation of ranges and relations, section by section -------------------------------------------
# SECTION_CHECKS[name](name, m, d) yields (dotted key, ok, message) for section ``m`` of the full
# tree ``d`` (a relation to another section reads it from ``d``). Each typed section of
# rfstudy.core.settings runs its own when it is built; :func:`section_problems` is what it calls.
SECTION_CHECKS: dict[str, Callable[[str, dict, dict], Iterator[tuple[str, bool, str]]]] = {}


def _section(*names: str):
    def register(check):
        for name in names:
            SECTION_CHECKS[name] = check
        return check
    return register


@_section("system")
def _system(_, s: dict, d: dict):
    yield "system.n_tx", s["n_tx"] >= 2, "must be at least 2"
    yield "system.n_rx", s["n_rx"] >= 2, "must be at least 2"
    yield "system.n_slots", s["n_slots"] >= 1, "must be at least 1"
    yield "system.carrier_hz", s["carrier_hz"] > 0, "must be positive"
    yield "system.slot_duration_s", s["slot_duration_s"] > 0, "must be positive"
    yield "system.n_blocks", s["n_blocks"] >= 2, "must be at least 2"
    yield "system.n_train_blocks", 1 <= s["n_train_blocks"], "must be at least 1"
    yield "system.n_train_blocks", s["n_train_blocks"] <= s["n_blocks"], \
        f"L_train = {s['n_train_blocks']} exceeds L = system.n_blocks = {s['n_blocks']}"
    yield "system.n_beams", 1 <= s["n_beams"] <= s["n_tx"], "M_s must be in [1, n_tx]"
    yield "system.codebook_size", s["codebook_size"] >= s["n_beams"], \
        f"codebook of {s['codebook_size']} beams is smaller than M_s = system.n_beams = {s['n_beams']}"
    yield "system.r_min_m", s["r_min_m"] > 0, "must be positive"
    yield "system.r_min_m", s["r_min_m"] < s["r_cell_m"], \
        f"r_min = {s['r_min_m']} m must be below R_cell = system.r_cell_m = {s['r_cell_m']} m"
    yield "system.sector_half_width_deg", 0 < s["sector_half_width_deg"] < 90, "must be in (0, 90)"


@_section("scene")
def _scene(_, sc: dict, d: dict):
    yield "scene.n_targets", sc["n_targets"] >= 1, "Q must be at least 1"
    yield "scene.q_values", len(sc["q_values"]) >= 1 and all(q >= 1 for q in sc["q_values"]), \
        "every Q must be at least 1"
    yield "scene.q_values", all(q < d["system"]["n_rx"] for q in sc["q_values"] + [sc["n_targets"]]), \
        "subspace methods need Q < n_rx"
    yield "scene.log_amp_ar", 0 <= sc["log_amp_ar"] < 1, "must be in [0, 1)"
    yield "scene.turn_duration_blocks", sc["turn_duration_blocks"] >= 1, "must be at least 1"
    yield "scene.heading_follow", 0 < sc["heading_follow"] <= 1, "must be in (0, 1]"
    for name, t in sc["types"].items():
        for key in ("turn_prob", "glint_prob", "sign_flip_prob"):
            yield f"scene.types.{name}.{key}", 0 <= t[key] <= 1, "a probability must be in [0, 1]"
        yield f"scene.types.{name}.phase_ar", 0 <= t["phase_ar"] < 1, "must be in [0, 1)"
        for key in ("speed_mps", "turn_std_deg", "log_amp_std_db", "phase_velocity_std_deg"):
            yield f"scene.types.{name}.{key}", t[key] >= 0, "must not be negative"


@_section("clutter")
def _clutter(_, cl: dict, d: dict):
    yield "clutter.n_patches", cl["n_patches"] >= 0, "must not be negative"
    yield "clutter.ar_coef", 0 <= cl["ar_coef"] < 1, "must be in [0, 1)"
    yield "clutter.doppler_std_hz", cl["doppler_std_hz"] >= 0, "must not be negative"


@_section("features")
def _features(_, f: dict, d: dict):
    yield "features.ema_rate", 0 < f["ema_rate"] <= 1, "must be in (0, 1]"


def _training(sec: str, m: dict):
    """Checks of every trained model's section (``vae``, ``ddpm``, ``cnn``, ``ddpm_plus``, ``cnn_plus``)."""
    yield f"{sec}.lr", m["lr"] > 0, "must be positive"
    yield f"{sec}.epochs_per_block", m["epochs_per_block"] >= 0, "must not be negative"
    yield f"{sec}.buffer_size", m["buffer_size"] >= 1, "must be at least 1"
    yield f"{sec}.batch_size", m["batch_size"] >= 1, "must be at least 1"


def _diffusion(sec: str, m: dict):
    """Checks shared by the two diffusion sections (``ddpm``, ``ddpm_plus``)."""
    yield f"{sec}.n_steps", m["n_steps"] >= 1, "T_d must be at least 1"
    yield f"{sec}.n_samples", m["n_samples"] >= 1, "K must be at least 1"
    yield f"{sec}.guidance_weight", 0 <= m["guidance_weight"] <= 1e6, "w must be in [0, 1e6]"
    yield f"{sec}.tau_start", 0 < m["tau_start"] < 1, "must be in (0, 1)"
    yield f"{sec}.tau_end", m["tau_start"] <= m["tau_end"] < 1, "must be in [tau_start, 1)"
    yield f"{sec}.p_drop", 0 <= m["p_drop"] <= 1, "must be in [0, 1]"
    yield f"{sec}.hidden", m["hidden"] >= 2 ** m["n_levels"], "too small for n_levels halvings"


@_section("vae")
def _vae(sec: str, m: dict, d: dict):
    yield from _training(sec, m)
    yield "vae.latent_dim", m["latent_dim"] >= 1, "must be at least 1"


@_section("ddpm")
def _ddpm(sec: str, m: dict, d: dict):
    yield from _training(sec, m)
    yield from _diffusion(sec, m)
    yield "ddpm.sample_steps", 0 <= m["sample_steps"] <= m["n_steps"], "must be in 0..ddpm.n_steps (0 = T_d)"
    yield "ddpm.ddim_eta", 0 <= m["ddim_eta"] <= 1, "must be in [0, 1]"


@_section("cnn")
def _cnn(sec: str, m: dict, d: dict):
    yield from _training(sec, m)
    yield "cnn.kernel_size", m["kernel_size"] % 2 == 1, "must be odd ('same' padding)"


@_section("kf")
def _kf(_, k: dict, d: dict):
    yield "kf.gate_prob", 0 <= k["gate_prob"] < 1, "must be in [0, 1) (0 = no gate)"


@_section("cv")
def _cv(_, c: dict, d: dict):
    yield "cv.gate_prob", 0 < c["gate_prob"] <= 1, "must be in (0, 1] (1 = no gate)"
    yield "cv.calibrated_std_distance_m", c["calibrated_std_distance_m"] > 0, "must be positive"
    yield "cv.restart_window_deg", c["restart_window_deg"] >= 0, "must not be negative (0 = no limit)"
    yield "cv.doppler_std_mps", c["doppler_std_mps"] > 0, "must be positive"
    yield "cv.doppler_unwrap_sigmas", c["doppler_unwrap_sigmas"] > 0, "must be positive"
    yield "cv.doppler_distance_std_m", c["doppler_distance_std_m"] > 0, "must be positive"
    yield "cv.doppler_association_std_mps", c["doppler_association_std_mps"] == 0 or (
        c["doppler_association_std_mps"] > 0 and c["association"] == "mahalanobis"), \
        "must be 0 or positive with cv.association mahalanobis"
    yield "cv.level_refit_blocks", c["level_refit_blocks"] == 0 or (
        c["level_refit_blocks"] >= 4 and c["range_rate"] == "doppler" and c["detector"] == "relax"
        and c["calibration_blocks"] > 0), \
        "must be 0 or at least 4 with cv.range_rate doppler, cv.detector relax and cv.calibration_blocks > 0"
    yield "cv.doppler_gate_mps", c["doppler_gate_mps"] >= 0, "must not be negative (0 = no gate)"
    yield "cv.doppler_bounce_mps", c["doppler_bounce_mps"] >= 0, "must not be negative (0 = off)"
    yield "cv.merge_deg", c["merge_deg"] >= 0, "must not be negative (0 = off)"
    yield "cv.merge_step_deg", c["merge_step_deg"] >= 0, "must not be negative"
    yield "cv.merge_rate_mps", c["merge_rate_mps"] >= 0, "must not be negative (0 = any Doppler)"
    yield "cv.merge_blocks", c["merge_blocks"] >= 1, "must be at least 1"
    yield "cv.level_refit_span_m", c["level_refit_span_m"] > 0, "must be positive"
    yield "cv.level_refit_min_db", c["level_refit_min_db"] >= 0, "must not be negative"
    yield "cv.level_refit_sigmas", c["level_refit_sigmas"] >= 0, "must not be negative"


@_section("stonesoup")
def _stonesoup(_, st: dict, d: dict):
    for key in ("meas_std_angle_deg", "meas_std_distance_m", "truth_meas_std_angle_deg",
                "truth_meas_std_distance_m", "init_rate_std_angle_deg_s", "init_rate_std_distance_mps",
                "init_speed_std_mps", "calibrated_std_distance_m"):
        yield f"stonesoup.{key}", st[key] > 0, "must be positive"
    for key in ("accel_std_angle_deg_s2", "accel_std_distance_mps2", "accel_std_xy_mps2"):
        yield f"stonesoup.{key}", st[key] >= 0, "must not be negative"
    yield "stonesoup.gate_prob", 0 < st["gate_prob"] <= 1, "must be in (0, 1] (1 = no gate)"
    yield "stonesoup.prob_detect", 0 < st["prob_detect"] < 1, "must be in (0, 1)"
    yield "stonesoup.confirm_m", 1 <= st["confirm_m"] <= st["confirm_n"], "M must be in [1, confirm_n]"
    yield "stonesoup.delete_misses", st["delete_misses"] >= 1, "must be at least 1"
    yield "stonesoup.jpda_max_q", st["jpda_max_q"] >= 0, "must not be negative (0 = no limit)"
    yield "stonesoup.duplicate_blocks", st["duplicate_blocks"] >= 0, "must not be negative (0 = no test)"
    yield "stonesoup.duplicate_gate_prob", 0 < st["duplicate_gate_prob"] < 1, "must be in (0, 1)"
    yield "stonesoup.reflect_at_edges", not st["reflect_at_edges"] or st["coordinates"] == "polar", \
        "reflects in (theta, d): needs stonesoup.coordinates: polar (set it false for cartesian)"


@_section("doa")
def _doa(_, o: dict, d: dict):
    yield "doa.music_grid", o["music_grid"] >= 16, "must be at least 16"
    yield "doa.cancel_doppler_bins", 0 <= o["cancel_doppler_bins"] and (o["clutter_suppression"] != "cancel" or
        (2 * o["cancel_doppler_bins"] + 1) * d["system"]["n_beams"] < d["system"]["n_slots"]), \
        "(2K + 1) M_s regressors must be fewer than the N slots of a block"
    yield "doa.monostatic_terms", 1 <= o["monostatic_terms"] <= d["system"]["n_slots"] and (
        o["clutter_suppression"] != "monostatic" or o["monostatic_terms"]
        * (d["system"]["n_rx"] + d["system"]["n_tx"] - 1) < d["system"]["n_rx"] * d["system"]["n_slots"]), \
        "must be at least 1, and K (N_r + N_t - 1) regressors fewer than the N_r N values of an echo"
    yield "doa.monostatic_iterations", o["monostatic_iterations"] >= 0, "must not be negative"


@_section("metrics")
def _metrics(_, m: dict, d: dict):
    yield "metrics.eta", m["eta"] >= 0, "must not be negative"
    yield "metrics.gospa_c_deg", m["gospa_c_deg"] > 0, "must be positive"
    yield "metrics.gospa_p", m["gospa_p"] >= 1, "must be at least 1"


@_section("sweep")
def _sweep(_, sw: dict, d: dict):
    yield "sweep.offsets_db", len(sw["offsets_db"]) >= 1, "needs at least one offset"
    yield "sweep.clutter_dbm", len(sw["clutter_dbm"]) >= 1, "needs at least one clutter power"
    for key in ("offsets_db", "coarse_offsets_db", "clutter_dbm"):
        yield f"sweep.{key}", len(set(sw[key])) == len(sw[key]), "values must be distinct"
    yield "sweep.detection_tol_deg", sw["detection_tol_deg"] > 0, "must be positive"
    yield "sweep.crb_every", sw["crb_every"] >= 1, "must be at least 1"


@_section("plus")
def _plus(_, m: dict, d: dict):
    """What the two trackers beyond the paper share (``plus``: rows, tracks, echo gate, pre-training)."""
    yield "plus.gate_deg", m["gate_deg"] > 0, "must be positive"
    yield "plus.reacquire_blocks", m["reacquire_blocks"] >= 0, "must not be negative"
    yield "plus.reacquire_illumination", m["reacquire_illumination"] >= 0, "must not be negative"
    lo_hi = m["prior_noise_deg"]
    yield "plus.prior_noise_deg", len(lo_hi) == 2 and 0 <= lo_hi[0] <= lo_hi[1], \
        "must be [low, high] with 0 <= low <= high"
    yield "plus.prior_noise_m", m["prior_noise_m"] >= 0, "must not be negative"
    yield "plus.prior_correlation", -1 <= m["prior_correlation"] <= 1, "must be in [-1, 1]"
    yield "plus.prior_scenes", m["prior_scenes"] >= 1, "must be at least 1"
    yield "plus.pretrain_scenes", m["pretrain_scenes"] >= 0, "must not be negative"
    yield "plus.pretrain_seed", (m["pretrain_scenes"] == 0 and not m["validate_echo"]) or m["pretrain_seed"] > max(d["seeds"]), \
        "pre-training and prior scenes must have seeds above every evaluation seed"
    yield "plus.pretrain_blocks", m["pretrain_blocks"] >= 0, "must not be negative"
    yield "plus.pretrain_epochs", m["pretrain_epochs"] >= 0, "must not be negative"
    yield "plus.pretrain_rollouts", m["pretrain_rollouts"] >= 0, "must not be negative"
    for model in ("ddpm_plus", "cnn_plus"):     # the rehearsal rows fill each model's replay buffer
        size = d[model]["buffer_size"]          # (a bad size is named by its own section's check)
        yield "plus.rehearsal_rows", m["rehearsal_rows"] >= 0 and (size < 1 or m["rehearsal_rows"] <= size), \
            f"must be in 0..{model}.buffer_size"
    yield "plus.history_blocks", m["history_blocks"] >= 0, "must not be negative"
    yield "plus.base_tracker", m["base_tracker"] == "none" or not m["recurrent"], \
        "cv builds the rows on the cv tracks: needs plus.recurrent: false"


@_section("ddpm_plus", "cnn_plus")
def _plus_model(sec: str, m: dict, d: dict):
    """The model sections of the two trackers beyond the paper (``ddpm_plus``, ``cnn_plus``)."""
    yield from _training(sec, m)
    if sec == "ddpm_plus":
        yield from _diffusion(sec, m)
    else:
        yield "cnn_plus.kernel_size", m["kernel_size"] % 2 == 1, "must be odd and positive"


@_section("run")
def _run(_, r: dict, d: dict):
    both = sorted(set(r["methods"]) & set(r["extra_methods"]))
    yield "run.extra_methods", not both, f"method(s) {both} already in run.methods"
    yield "run.checkpoint_every", r["checkpoint_every"] >= 1, "must be at least 1"
    yield "run.keep_checkpoints", r["keep_checkpoints"] >= 1, "must be at least 1"
    yield "run.workers", r["workers"] >= 0, "must not be negative (0 = one per core)"
    problem = scheduler_problem(r["scheduler"])
    yield "run.scheduler", problem is None, problem


def _root(d: dict):
    """The keys outside every section: ``seeds`` and ``profile``."""
    yield "seeds", len(d["seeds"]) >= 1, "needs at least one seed"
    name = d.get("profile")
    yield "profile", isinstance(name, str) and bool(PROFILE_NAME.fullmatch(name)) and ".." not in name, \
        (f"must be a plain name (letters, digits, _ . + -; no path separators, no '..'), got {short(name)}; "
         "it names the output folder results/<profile>/")


def _generic(prefix: str, d: dict, values) -> Iterator[tuple[str, bool, str]]:
    """The checks every key gets from the tables below: its range, a set's distinct values, an
    option's allowed values (from the module that uses it), for the keys under ``prefix``."""
    yield from _range_checks(values, prefix)
    for key in DISTINCT_LISTS:               # lists that are sets: a repeated entry would repeat runs
        if _under(key, prefix):
            values_ = _get(d, key)
            twice = sorted({v for v in values_ if values_.count(v) > 1}, key=str)
            yield key, not twice, f"values must be distinct, got {short(twice[0] if len(twice) == 1 else twice)} twice"
    for key in CHOICES:                      # option values: the owning module's list (CHOICES)
        if not _under(key, prefix):
            continue
        value, known = _get(d, key), allowed(key)
        options = value if isinstance(value, list) else [value]
        bad = [v for v in options if v not in known]
        if isinstance(value, list):
            yield key, not bad, f"unknown value(s) {bad}; known: {', '.join(map(str, known))}"
        else:
            yield key, not bad, f"must be one of {', '.join(map(str, known))}, got {value!r}"


def _under(key: str, prefix: str) -> bool:
    return key.startswith(prefix) if prefix else "." not in key


def section_problems(name: str, d: dict) -> Iterator[tuple[str, bool, str]]:
    """Every check of section ``name`` of the full tree ``d`` (``""``: the keys outside the
    sections): the ranges, distinct lists and allowed values of its keys, then its relations."""
    if not name:
        yield from _generic("", d, {k: v for k, v in d.items() if not isinstance(v, dict)})
        yield from _root(d)
        return
    yield from _generic(name + ".", d, d[name])
    yield from SECTION_CHECKS.get(name, lambda *_: iter(()))(name, d[name], d)


# Every size has a range. STUDY DECISION: the upper bounds lie far above any study of the paper's
# kind and below what would exhaust a machine or never end; rfstudy.core.budget then estimates the run's
# memory against this machine's RAM. Sizes are integers; seeds are 32-bit non-negative integers.
SIZE_RANGES: dict[str, tuple[int, int]] = {
    "system.n_tx": (2, 4096), "system.n_rx": (2, 4096), "system.n_slots": (1, 65536),
    "system.n_blocks": (2, 1_000_000), "system.n_train_blocks": (1, 1_000_000),
    "system.n_beams": (1, 4096), "system.codebook_size": (1, 65536),
    "scene.n_targets": (1, 1000), "scene.turn_duration_blocks": (1, 1_000_000),
    "clutter.n_patches": (0, 100_000),
    "vae.latent_dim": (1, 65536), "vae.hidden": (1, 65536), "vae.epochs_per_block": (0, 10_000),
    "vae.buffer_size": (1, 10_000_000), "vae.batch_size": (1, 1_000_000),
    "ddpm.hidden": (1, 65536), "ddpm.n_levels": (1, 16), "ddpm.epochs_per_block": (0, 10_000),
    "ddpm.n_steps": (1, 100_000), "ddpm.n_samples": (1, 1_000_000),
    "ddpm.buffer_size": (1, 10_000_000), "ddpm.batch_size": (1, 1_000_000),
    "ddpm.time_embed_dim": (1, 65536),
    "cnn.epochs_per_block": (0, 10_000), "cnn.batch_size": (1, 1_000_000),
    "cnn.buffer_size": (1, 10_000_000), "cnn.kernel_size": (1, 1025),
    "doa.music_grid": (16, 1 << 24), "metrics.gospa_p": (1, 100),
    "run.checkpoint_every": (1, 1_000_000), "run.keep_checkpoints": (1, 1000),
    "run.torch_threads": (0, 1024), "run.workers": (0, 1024),
}
LIST_RANGES: dict[str, tuple[int, int, int]] = {   # key: (min length, max length, max element)
    "seeds": (1, 1000, 2**32 - 1), "scene.q_values": (1, 100, 1000),
}
DEFAULT_SIZE_RANGE = (0, 1_000_000)   # an integer parameter not listed above (added later)
# Physical values: finite (every float is, see _merge) and within these bounds.
FLOAT_RANGES: dict[str, tuple[float, float]] = {
    "system.carrier_hz": (1.0, 1e15), "system.slot_duration_s": (1e-12, 1e3),
    "system.tx_power_dbm": (-300.0, 300.0), "system.noise_power_dbm": (-300.0, 300.0),
    "system.reflectivity_offset_db": (-300.0, 300.0), "clutter.total_power_dbm": (-300.0, 300.0),
    "system.r_cell_m": (0.0, 1e7), "scene.acceleration_std_mps2": (0.0, 1e4),
    "scene.heading_jitter_deg": (0.0, 360.0), "scene.glint_aspect_deg": (0.0, 180.0),
    "features.ema_eps": (1e-30, 1.0), "cv.gate_deg": (0.0, 180.0),
    "cv.max_step_deg": (0.0, 180.0), "stonesoup.max_step_deg": (0.0, 180.0),
}
PROFILE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,63}")
# Lists that are sets (which runs exist, which methods run): each value at most once. A repeated
# seed would double every row of the study table, a repeated Q or method every run of it.
# (sweep.offsets_db, sweep.coarse_offsets_db and sweep.clutter_dbm are checked with the sweep.)
DISTINCT_LISTS = ("seeds", "scene.q_values", "run.methods", "run.extra_methods", "run.beyond_methods",
                  "sweep.fine_methods", "sweep.clutter_methods")

def leaves(tree: dict, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(dotted key, value)`` of every leaf of a nested parameter mapping."""
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _range_checks(tree: dict, prefix: str = "") -> Iterator[tuple[str, bool, str]]:
    """Ranges of every size (integer), list and physical value under ``prefix`` of ``tree``."""
    for dotted, value in leaves(tree, prefix):
        if isinstance(value, int) and not isinstance(value, bool):
            lo, hi = SIZE_RANGES.get(dotted, DEFAULT_SIZE_RANGE)
            yield dotted, lo <= value <= hi, f"must be in [{lo}, {hi}], got {short(value)}"
        elif dotted in LIST_RANGES:
            lo, hi, top = LIST_RANGES[dotted]
            yield dotted, lo <= len(value) <= hi, f"needs {lo} to {hi} entries, got {len(value)}"
            bad = [v for v in value if not 0 <= v <= top]
            yield dotted, not bad, f"every entry must be in [0, {top}], got {short(bad[0] if bad else None)}"
        elif dotted in FLOAT_RANGES:
            lo, hi = FLOAT_RANGES[dotted]
            yield dotted, lo <= value <= hi, f"must be in [{lo:g}, {hi:g}], got {short(value)}"

"""Notebook 07's study, beyond the paper: ``ddpm_plus`` built up step by step (the ablation) and
compared with the classical trackers and the echo-free references in three regimes.

* :func:`method_lists`, :func:`ablation_steps`, :data:`ALWAYS_ECHO`: what runs;
* :func:`regime_studies` / :func:`run_regime`: the studies of one regime, and its one table with
  the echo-free references (:func:`rfstudy.study.diagnostics.reference_predictors`);
* :func:`bands`, :func:`show`, :func:`claim`, :func:`paired`: per-method means with 95 % bands
  over seeds, as text, the claim "lower and outside the bands", and comparisons paired by seed;
* :func:`echo_decisions`: the ``validate_echo`` decision of every run.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from rfstudy.core.params import parse_overrides
from rfstudy.estimators.metrics import band95
from rfstudy.study import diagnostics, runner
from rfstudy.study.closed_loop import SAMPLE_MEAN_SCORES

#: the scores of notebook 07
METRICS = ("rsse_angle_deg_assign", "rsse_angle_deg_index", "rsse_distance_m_assign", "gospa")
#: regimes (b) and (c): ddpm_plus with and without the validation of the echo
ALWAYS_ECHO = [("ddpm_plus, echo always used", "ddpm_plus", {"plus.validate_echo": False})]
#: the step of the ablation that is ddpm_plus itself (the only one run with ``ablation: final``)
FINAL_STEP = "+ rows on the cv tracks with their history (ddpm_plus)"
#: what the generative part gives: ddpm_plus with its K samples kept from the beams (the beams
#: scored on the point estimate only), and with one sample (K = 1, no spread at all)
SPREAD_STEPS = (("beams on the point estimate, not the K samples", "ddpm_plus", {"beams.score_over": "point"}),
                ("one sample per target (K = 1)", "ddpm_plus", {"ddpm_plus.n_samples": 1}))
#: regime (a), the trackers' other configurations a comparison needs: Stone Soup's GNN on the
#: detector of the cv tracks (the default GNN keeps the field's ESPRIT detections), so the trackers
#: are also compared on the same detections; the same GNN with the range calibration of the cv
#: tracks (``stonesoup.calibration_blocks``, off by default: it costs the Stone Soup trackers their
#: angles, docs/decisions.md), the Stone Soup tracker with the best GOSPA; ``cv`` with the unit
#: reflectivity (``cv.calibration_blocks: 0``), the cv filter with the best angles before the
#: Doppler; and ``cv`` without the range rate of the Doppler (``cv.range_rate: none``), its distances
#: from the calibrated amplitudes alone
REFERENCE_RUNS = (("stonesoup_gnn_relax", "stonesoup_gnn", {"stonesoup.detector": "relax"}),
                  ("stonesoup_gnn_relax_calibrated", "stonesoup_gnn",
                   {"stonesoup.detector": "relax", "stonesoup.calibration_blocks": 32,
                    "stonesoup.calibrated_std_distance_m": 1.0}),
                  ("cv_unit_reflectivity", "cv", {"cv.calibration_blocks": 0}),
                  ("cv_without_doppler", "cv", {"cv.range_rate": "none"}))
DECISION_COLUMNS = ["diag_echo_used", "diag_fallback_scene", "diag_validation_rsse_subspace_deg",
                    "diag_validation_rsse_fallback_deg"]


def method_lists(params) -> tuple[list[str], list[str]]:
    """(classical methods, methods beyond the paper) of notebook 07 for ``params``."""
    classical = ["esprit", "music", "kf", "cv", "genie_cv"] + [m for m in params.run.extra_methods
                                                              if m not in ("ddpm_plus", "cnn_plus", "cv", "genie_cv")]
    beyond = list(dict.fromkeys(list(params.run.beyond_methods) + ["ddpm_plus", "cnn_plus"]))
    return classical, beyond


def ablation_steps(params, guidance_weights, steps: str) -> list[tuple[str, str, dict]]:
    """(label, method, overrides) of every ablation step: the paper's model, then ddpm_plus built
    up, then the alternatives (recurrent tracks, rollouts, the K samples kept from the beams or
    K = 1: :data:`SPREAD_STEPS`, guidance weights other than the profile's).
    ``steps``: ``all`` | ``final`` (ddpm_plus only)."""
    sorted_rows = {"plus.base_tracker": "none"}
    out = [
        ("paper ddpm", "ddpm", {}),
        ("+ stable features, sorted rows (online only)", "ddpm_plus", {**sorted_rows, "plus.pretrain_scenes": 0}),
        ("+ pre-training, sorted rows", "ddpm_plus", sorted_rows),
        (FINAL_STEP, "ddpm_plus", {}),
        ("cv tracks without the history window", "ddpm_plus", {"plus.history_blocks": 0}),
        ("recurrent tracks of its own instead", "ddpm_plus", {**sorted_rows, "plus.recurrent": True}),
        ("recurrent + rollout pre-training", "ddpm_plus", {**sorted_rows, "plus.recurrent": True,
                                                           "plus.pretrain_rollouts": 1}),
    ] + list(SPREAD_STEPS) + [(f"+ guidance w = {w:g}", "ddpm_plus", {"ddpm_plus.guidance_weight": float(w)})
         for w in guidance_weights if float(w) != float(params.ddpm_plus.guidance_weight)]
    return [a for a in out if a[0] == FINAL_STEP] if steps == "final" else out


def regime_params(params, regimes: dict, name: str):
    """``params`` with the overrides of regime ``name`` (a YAML mapping of dotted keys)."""
    return params.with_overrides(**parse_overrides(regimes[name]))


def regime_studies(params, regimes: dict, name: str, methods, *, seeds, ablation=()) -> list[dict]:
    """The studies of one regime at Q = ``scene.n_targets`` on ``seeds``: every method, then each
    ablation step (:func:`rfstudy.study.runner.run_studies` arguments)."""
    pr = regime_params(params, regimes, name)
    q = [int(params.scene.n_targets)]
    return [dict(params=pr, methods=list(methods), q_values=q, seeds=list(seeds), table_name=f"beyond_{name}")] + [
        dict(params=pr.with_overrides(**ov), methods=[method], q_values=q, seeds=list(seeds),
             table_name=f"beyond_{name}_step{i}") for i, (_, method, ov) in enumerate(ablation)]


def run_regime(params, regimes: dict, name: str, methods, *, seeds, ablation=(), out=None):
    """Every method (and ablation step, labelled) of one regime: ``(its params, one table with the
    echo-free references)``."""
    pr = regime_params(params, regimes, name)
    tables = runner.run_studies(regime_studies(params, regimes, name, methods, seeds=seeds, ablation=ablation), out=out)
    frames = tables[:1] + [t.assign(method=label) for t, (label, _, _) in zip(tables[1:], ablation)]
    table = pd.concat(frames, ignore_index=True)
    return pr, pd.concat([table, diagnostics.reference_predictors(table, pr)], ignore_index=True)


def bands(table: pd.DataFrame, metrics=METRICS) -> pd.DataFrame:
    """Inference means per method over seeds with 95 % Student t bands: columns ``<m>``,
    ``<m>_sem``, ``<m>_ci95`` (half-width), ``<m>_lo``, ``<m>_hi``, indexed by method."""
    s = runner.summarise(table, metrics=metrics)
    for m in metrics:
        s[f"{m}_lo"] = s[m] - s[f"{m}_ci95"]
        s[f"{m}_hi"] = s[m] + s[f"{m}_ci95"]
    return s.set_index("method")


def show(s: pd.DataFrame, metrics=METRICS) -> pd.DataFrame:
    """:func:`bands` as text, ``mean ± half-width`` per metric."""
    return pd.DataFrame({m: [f"{v:.2f} ± {e:.2f}" for v, e in zip(s[m], s[f"{m}_ci95"])] for m in metrics},
                        index=s.index)


#: what ddpm_plus is compared with (those of them in the table)
BASELINES = ("esprit", "music", "kf", "cv", "cv_unit_reflectivity", "cv_without_doppler", "stonesoup_gnn",
             "stonesoup_jpda", "stonesoup_gnn_relax", "stonesoup_gnn_relax_calibrated", "cnn_plus")


def claim(s: pd.DataFrame, method="ddpm_plus", against=BASELINES,
          metrics=("rsse_angle_deg_assign", "gospa")) -> dict[str, dict[str, bool]]:
    """Per metric and baseline: is ``method``'s upper band below the baseline's lower band?"""
    return {m: {o: bool(s.loc[method, f"{m}_hi"] < s.loc[o, f"{m}_lo"]) for o in against if o in s.index}
            for m in metrics}


def paired(table: pd.DataFrame, method="ddpm_plus", against=BASELINES + ("persistence", "genie_cv"),
           metrics=("rsse_angle_deg_assign", "gospa")) -> pd.DataFrame:
    """``method`` minus each baseline, paired by seed over the inference blocks: mean, 95 % band
    (half-width of the Student t interval of the differences; ``lo``, ``hi`` its ends), the seeds on which ``method`` is lower."""
    per_seed = table[table["phase"] == "inference"].groupby(["method", "seed"])[list(metrics)].mean()
    out = {}
    for o in [a for a in against if a in per_seed.index.get_level_values(0)]:
        d = per_seed.loc[method] - per_seed.loc[o]
        half = band95(d.std(ddof=1).fillna(0.0).to_numpy(), len(d))
        out[o] = pd.DataFrame({"mean": d.mean(), "band95": half, "lo": d.mean() - half, "hi": d.mean() + half,
                               "seeds_better": (d < 0).sum(), "seeds": len(d)})
    return pd.concat(out, names=["against", "metric"])


#: ddpm_plus's runs scored on their K samples' mean (``<score>_sample_mean`` of the result rows)
SAMPLE_MEAN = "ddpm_plus, K-sample mean"


def with_sample_mean(table: pd.DataFrame, method="ddpm_plus", label=SAMPLE_MEAN) -> pd.DataFrame:
    """``table`` and a copy of ``method``'s rows as method ``label`` whose scores are the same
    blocks' scores of the K samples' mean (:data:`rfstudy.study.closed_loop.SAMPLE_MEAN_SCORES`):
    the same runs, so the two are paired block by block (the point does not feed back)."""
    rows = table[table["method"] == method]
    cols = [f"{k}_sample_mean" for k in SAMPLE_MEAN_SCORES]
    if rows.empty or not set(cols) <= set(rows.columns) or rows[cols].isna().all().all():
        raise ValueError(f"{method}'s rows have no {cols[0]}: its point is the sample mean already")
    return pd.concat([table, rows.assign(method=label, **{k: rows[f"{k}_sample_mean"] for k in SAMPLE_MEAN_SCORES})],
                     ignore_index=True)


def point_paired(table: pd.DataFrame, method="ddpm_plus", regressor="cnn_plus",
                 metrics=("rsse_angle_deg_assign", "gospa")) -> pd.DataFrame:
    """What the point of the K samples gives (:func:`paired`, by seed): ``method`` (its point,
    ``ddpm_plus.point``) minus the same runs' K-sample mean, and both minus ``regressor`` (one
    point from the same rows): index (comparison, metric)."""
    both = with_sample_mean(table, method)
    parts = {"point_vs_sample_mean": paired(both, method=method, against=(SAMPLE_MEAN,), metrics=metrics),
             f"point_vs_{regressor}": paired(both, method=method, against=(regressor,), metrics=metrics),
             f"sample_mean_vs_{regressor}": paired(both, method=SAMPLE_MEAN, against=(regressor,), metrics=metrics)}
    return pd.concat({k: v.droplevel("against") for k, v in parts.items()}, names=["comparison", "metric"])


def resolved(paired_table: pd.DataFrame) -> dict[str, dict[str, list[str]]]:
    """What the seeds resolve in a :func:`paired` table, per metric: the baselines the method is
    ``below`` (the whole 95 % t interval of the difference under zero), ``above`` (over zero) and
    ``unresolved`` (the interval holds zero, or one seed: no interval)."""
    out: dict[str, dict[str, list[str]]] = {}
    for (against, metric), row in paired_table.iterrows():
        side = ("unresolved" if row["seeds"] < 2 else "below" if row["hi"] < 0 else "above" if row["lo"] > 0
                else "unresolved")
        out.setdefault(metric, {"below": [], "unresolved": [], "above": []})[side].append(str(against))
    return out


def echo_decisions(tables: dict[str, pd.DataFrame], method="ddpm_plus") -> pd.DataFrame:
    """The ``validate_echo`` decision of ``method``'s run per regime and seed (echo_used,
    fallback_scene and the two validation RSSEs), indexed by (regime, seed)."""
    d = pd.concat([t[(t["method"] == method) & (t["phase"] == "inference")].groupby("seed")[DECISION_COLUMNS].first()
                   .assign(regime=r) for r, t in tables.items()])
    return d.reset_index().set_index(["regime", "seed"]).rename(columns=lambda c: c.removeprefix("diag_"))


def summary_values(bands_by_regime: dict[str, pd.DataFrame], verdict: dict, decisions: pd.DataFrame,
                   n_seeds: int, paired: pd.DataFrame | None = None,
                   point: pd.DataFrame | None = None) -> dict[str, float]:
    """The numbers notebook 07 records (``07_beyond_the_paper.summary.json``): per regime and
    method the angle RSSE by assignment and GOSPA, the number of seeds of (a), whether every
    claim of (a) held, the fraction of runs per regime that used the echo, and (``paired``, of
    :func:`paired`) ddpm_plus minus each baseline in (a): ``a_paired_<baseline>_<metric>_<mean|lo|hi>``
    and the seeds on which ddpm_plus is lower (``..._better``); (``point``, of :func:`point_paired`)
    ``a_point_<comparison>_<metric>_<mean|lo|hi|better>``."""
    methods = ("ddpm_plus", "cnn_plus", "esprit", "music", "kf", "cv", "cv_unit_reflectivity", "cv_without_doppler",
               "stonesoup_gnn", "stonesoup_jpda", "stonesoup_gnn_relax", "stonesoup_gnn_relax_calibrated", "genie_cv",
               "persistence", "truth_cv", "train-mean", "grid")
    out = {f"{r}_{m}_{k}": float(s.loc[m, k]) for r, s in bands_by_regime.items() for m in methods if m in s.index
           for k in ("rsse_angle_deg_assign", "gospa")}
    out["a_n_seeds"] = float(n_seeds)
    out["a_claim_all"] = float(all(all(v.values()) for v in verdict.values()))
    out.update({f"{r}_echo_used": float(decisions.loc[r, "echo_used"].mean()) for r in bands_by_regime})
    if paired is not None:
        for (o, m), row in paired.iterrows():
            out.update({f"a_paired_{o}_{m}_{k}": float(row[k]) for k in ("mean", "lo", "hi")})
            out[f"a_paired_{o}_{m}_better"] = float(row["seeds_better"])
    if point is not None:
        for (o, m), row in point.iterrows():
            out.update({f"a_point_{o}_{m}_{k}": float(row[k]) for k in ("mean", "lo", "hi")})
            out[f"a_point_{o}_{m}_better"] = float(row["seeds_better"])
    return out


def against_references(table: pd.DataFrame, s: pd.DataFrame, method="ddpm_plus",
                       metrics=("rsse_angle_deg_assign", "gospa")) -> pd.DataFrame:
    """``method`` against the better echo-free reference (train-mean or grid) per metric: both
    means and the difference per seed over the inference blocks."""
    per_seed = table[table["phase"] == "inference"].groupby(["method", "seed"])[list(metrics)].mean()
    rows = []
    for k in metrics:
        best = min(("train-mean", "grid"), key=lambda r: float(s.loc[r, k]))
        d = per_seed.loc[method, k] - per_seed.loc[best, k]
        rows.append({"metric": k, method: float(s.loc[method, k]), "reference": best, "reference_value": float(s.loc[best, k]),
                     "difference_per_seed": np.round(d.to_numpy(), 2).tolist()})
    return pd.DataFrame(rows).set_index("metric")

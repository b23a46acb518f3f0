"""Diagnostics of closed-loop result tables: echo-free reference predictors and set-estimator detections.

These work on a tidy table of :func:`rfstudy.study.runner.run_study` alone (no re-simulation), so a
notebook can ask of any study whether a method beats a predictor that never looks at the echo,
and whether a set estimator (MUSIC, ESPRIT) finds the targets its beams illuminate.

* :func:`reference_predictors`: per-block rows, in the table's own columns, of two predictors
  that ignore the echo, scored on the same true states as the methods:

  - ``train-mean``: target q is predicted at its mean angle and distance over the training
    blocks (what an identity-keeping learner converges to if its conditioner carries nothing);
    scored by index, like the C-DDPM and the CNN;
  - ``grid``: Q angles evenly spread over the sector at mid range (the trackers' fallback before
    any echo); scored by assignment, like MUSIC and ESPRIT.

* :func:`tracking_references`: what a tracker must beat, from the truth of the table:
  ``persistence`` and ``truth_cv`` (and the method ``genie_cv``, run in its own closed loop).

* :func:`lost_targets`: where a tracker's angle RSSE comes from: per seed, the share of
  target-blocks whose estimate (paired with the truth on angle alone) is off by more than a few
  degrees (a lost track), the RMS of the others (the steady state), and the share of the mean
  square that the blocks above a threshold carry; :func:`lost_summary` gives their means over
  seeds with 95 % t bands.

* :func:`detection_by_illumination`: for a set estimator whose block-l estimate is its
  prediction of block l+1 (``rfstudy.trackers.subspace``), how often each true target of block l
  has an estimate within ``tol_deg``, split by whether the target's nearest codebook beam was
  probed in block l and by distance, next to the chance level of Q estimates spread at random
  over the sector.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from rfstudy.estimators import metrics
from rfstudy.sim.array import nearest_beam
from rfstudy.study.closed_loop import parse_list

REFERENCES = ("train-mean", "grid")                              # echo-free
TRACKING_REFERENCES = ("persistence", "truth_cv")   # what a tracker must beat (and the method genie_cv)


def _runs(table: pd.DataFrame):
    """One method's rows per (Q, seed), sorted by block: the true states are the same for every method."""
    first = sorted(table["method"].unique())[0]
    t = table[table["method"] == first]
    for (q, seed), g in t.groupby(["Q", "seed"], observed=True):
        yield int(q), int(seed), g.sort_values("block")


def reference_predictors(table: pd.DataFrame, params, *, tracking: bool = True) -> pd.DataFrame:
    """Echo-free reference predictors scored on the truth of ``table``: see the module docstring.

    Returns rows with the columns seed, Q, method (``train-mean`` | ``grid``), block, phase and
    every ``rsse_*`` / ``gospa`` column of the table (``rsse_angle_deg`` by index for
    ``train-mean``, by assignment for ``grid``), so ``runner.summarise(pd.concat([table, refs]))``
    puts them next to the methods. Training blocks are scored too (in-sample for ``train-mean``).
    With ``tracking`` (the default) the rows of :func:`tracking_references` follow.
    """
    sy = params.system
    hw = params.sector_half_width
    out = []
    for q, seed, g in _runs(table):
        ta = np.radians(parse_list(g["true_angles_deg"]))
        td = parse_list(g["true_distances_m"])
        train = (g["phase"].astype(str) == "training").to_numpy()
        if not train.any():
            raise ValueError(f"Q={q}, seed={seed}: no training blocks to average")
        refs = {
            "train-mean": (ta[train].mean(0), td[train].mean(0), "index"),
            "grid": (np.linspace(-hw, hw, q + 2)[1:-1], np.full(q, 0.5 * (sy.r_min_m + sy.r_cell_m)), "assign"),
        }
        for name, (ea, ed, scoring) in refs.items():
            ea, ed = np.broadcast_to(ea, ta.shape), np.broadcast_to(ed, td.shape)
            sc = metrics.score(ta, ea, td, ed, params)
            cols = {k: sc[k] for k in ("rsse_angle_deg_index", "rsse_distance_m_index", "rsse_angle_deg_assign",
                                       "rsse_distance_m_assign", "rsse_angle_deg_assign_joint",
                                       "rsse_distance_m_assign_joint", "gospa")}
            df = pd.DataFrame({"seed": seed, "Q": q, "method": name, "block": g["block"].to_numpy(),
                               "phase": g["phase"].astype(str).to_numpy(), **cols})
            df["rsse_angle_deg"] = df[f"rsse_angle_deg_{scoring}"]
            df["rsse_distance_m"] = df[f"rsse_distance_m_{scoring}"]
            out.append(df)
    if tracking:
        out.append(tracking_references(table, params))
    return pd.concat(out, ignore_index=True)


_SCORED = ("rsse_angle_deg_index", "rsse_distance_m_index", "rsse_angle_deg_assign", "rsse_distance_m_assign",
           "rsse_angle_deg_assign_joint", "rsse_distance_m_assign_joint", "gospa")


def _scored_rows(name, seed, q, g, ta, td, ea, ed, params) -> pd.DataFrame:
    sc = metrics.score(ta, ea, td, ed, params)
    df = pd.DataFrame({"seed": seed, "Q": q, "method": name, "block": g["block"].to_numpy(),
                       "phase": g["phase"].astype(str).to_numpy(), **{k: sc[k] for k in _SCORED}})
    df["rsse_angle_deg"], df["rsse_distance_m"] = df["rsse_angle_deg_index"], df["rsse_distance_m_index"]
    return df


def tracking_references(table: pd.DataFrame, params) -> pd.DataFrame:
    """What a tracker must beat, per block of every (Q, seed) of ``table``, scored on the same truth
    (by index, so ``rsse_angle_deg`` is by index; the assignment columns as for every method):

    * ``persistence``: the truth of block l as the prediction of block l+1 (knowing where the
      targets are now);
    * ``truth_cv``: constant velocity from the truth, 2 x_l - x_{l-1};

    The third reference, ``genie_cv`` (the ``cv`` filter on the block's estimates with association
    by the truth: the attainable tracking reference), needs the truth inside the closed loop, so
    it is a method of its own (:class:`rfstudy.trackers.cv.GenieCVTracker`), run like the others.

    Row l predicts block l+1; the rows start at l = 1 (``persistence``) and l = 2 (``truth_cv``),
    where their inputs exist."""
    out = []
    for q, seed, g in _runs(table):
        ta = np.radians(parse_list(g["true_angles_deg"]))          # row l: truth of block l+1
        td = parse_list(g["true_distances_m"])
        out.append(_scored_rows("persistence", seed, q, g.iloc[1:], ta[1:], td[1:], ta[:-1], td[:-1], params))
        out.append(_scored_rows("truth_cv", seed, q, g.iloc[2:], ta[2:], td[2:], 2 * ta[1:-1] - ta[:-2],
                                2 * td[1:-1] - td[:-2], params))
    return pd.concat(out, ignore_index=True)


def detection_by_illumination(table: pd.DataFrame, params, *, method: str = "music", tol_deg: float = 2.0,
                              phase: str = "inference", distance_bins=None) -> pd.DataFrame:
    """How often a set estimator finds each target, by illumination and distance.

    For every block l >= 1 of ``method`` (its row-l estimate is its block-l estimate, as for the
    predict-unchanged set estimators MUSIC and ESPRIT) and every true target of block l (the
    ``true_*`` columns of row l-1): ``illuminated`` = its nearest codebook beam is among the
    ``beams`` probed in block l; ``found`` = some estimate lies within ``tol_deg`` of its angle.

    Returns one row per (illuminated, distance bin) with ``share`` (of all target-blocks),
    ``found_rate``, ``n``, and a last row ``chance`` holding the found rate of Q angles drawn
    uniformly over the sector, :math:`1-(1-2\\,\\mathrm{tol}/\\mathrm{width})^Q`.
    """
    sy = params.system
    edges = (np.linspace(sy.r_min_m, sy.r_cell_m, 5) if distance_bins is None else np.asarray(distance_bins, float))
    rows = []
    for seed, g in table[table["method"] == method].groupby("seed", observed=True):
        g = g.sort_values("block")
        ta = parse_list(g["true_angles_deg"])[:-1]          # truth of block l = row l-1's next state
        td = parse_list(g["true_distances_m"])[:-1]
        cur = g.iloc[1:]
        ea = parse_list(cur["est_angles_deg"])
        beams = [np.array([int(b) for b in s.split(",")]) for s in cur["beams"]]
        best = nearest_beam(np.radians(ta), sy.codebook_size)                     # (B, Q)
        lit = np.stack([np.isin(b_, bm) for b_, bm in zip(best, beams)])
        found = (np.abs(ta[:, :, None] - ea[:, None, :]) < tol_deg).any(-1)
        keep = (cur["phase"].astype(str) == phase).to_numpy() if phase != "all" else np.ones(len(cur), bool)
        rows.append(pd.DataFrame({"illuminated": lit[keep].ravel(), "distance_m": td[keep].ravel(),
                                  "found": found[keep].ravel()}))
    if not rows:
        raise ValueError(f"no rows of method {method!r} in the table")
    d = pd.concat(rows, ignore_index=True)
    labels = [f"{a:g}-{b:g} m" for a, b in zip(edges[:-1], edges[1:])]
    d["distance_bin"] = pd.cut(d["distance_m"], edges, labels=labels, include_lowest=True).astype(str)
    res = d.groupby(["illuminated", "distance_bin"]).agg(n=("found", "size"), found_rate=("found", "mean")).reset_index()
    res["share"] = res["n"] / len(d)
    res = res.sort_values(["illuminated", "distance_bin"], key=lambda c: c.map(
        {lab: i for i, lab in enumerate(labels)}) if c.name == "distance_bin" else c, ignore_index=True)
    tot = d.groupby("illuminated").agg(n=("found", "size"), found_rate=("found", "mean")).reset_index()
    tot["distance_bin"], tot["share"] = "all", tot["n"] / len(d)
    q = int(table["Q"].iloc[0])
    width = 2.0 * np.degrees(params.sector_half_width)
    chance = pd.DataFrame({"illuminated": ["chance"], "distance_bin": ["all"], "n": [0],
                           "found_rate": [1.0 - (1.0 - min(1.0, 2.0 * tol_deg / width)) ** q], "share": [np.nan]})
    out = pd.concat([res, tot, chance], ignore_index=True)
    return out[["illuminated", "distance_bin", "share", "found_rate", "n"]]


LOST_COLUMNS = ("lost", "kept_rms_deg", "blocks_above", "share_of_mean_square", "rsse_angle_deg_assign")


def lost_targets(table: pd.DataFrame, *, target_deg: float = 2.0, block_deg: float = 5.0,
                 phase: str = "inference") -> pd.DataFrame:
    """Where the angle RSSE of each method comes from, one row per (method, Q, seed) over the
    ``phase`` blocks. Each block's estimates are paired with its truth on angle alone (sorted, the
    pairing of ``rsse_angle_deg_assign``), and with those per-target errors:

    * ``lost``: the share of target-blocks off by more than ``target_deg`` (a lost track);
    * ``kept_rms_deg``: the RMS error of the other target-blocks (the steady state);
    * ``blocks_above``: the share of blocks whose RSSE exceeds ``block_deg``, and
      ``share_of_mean_square``: the share of the sum of squared block RSSEs those blocks carry;
    * ``rsse_angle_deg_assign``: the mean block RSSE, as in the study's tables.

    Rows without estimates (the echo-free references of :func:`reference_predictors`) are left out.
    """
    rows = []
    sel = table[table["est_angles_deg"].notna()]
    sel = sel if phase == "all" else sel[sel["phase"].astype(str) == phase]
    for (method, q, seed), g in sel.groupby(["method", "Q", "seed"], observed=True, sort=True):
        err = np.abs(np.sort(parse_list(g["est_angles_deg"]), axis=1) - np.sort(parse_list(g["true_angles_deg"]), axis=1))
        rsse = np.sqrt(np.sum(err ** 2, axis=1))
        above = rsse > block_deg
        kept = err[err <= target_deg]
        total = float(np.sum(rsse ** 2))
        rows.append({"method": method, "Q": int(q), "seed": int(seed), "lost": float(np.mean(err > target_deg)),
                     "kept_rms_deg": float(np.sqrt(np.mean(kept ** 2))) if kept.size else float("nan"),
                     "blocks_above": float(np.mean(above)),
                     "share_of_mean_square": float(np.sum(rsse[above] ** 2) / total) if total > 0 else 0.0,
                     "rsse_angle_deg_assign": float(np.mean(rsse))})
    return pd.DataFrame(rows)


def lost_summary(per_seed: pd.DataFrame) -> pd.DataFrame:
    """:func:`lost_targets` over seeds: per (method, Q) the mean of each column and its 95 %
    Student t half-width (``<column>_ci95``), ``n_seeds``; sorted by the mean share of lost
    target-blocks."""
    g = per_seed.groupby(["method", "Q"], observed=True)
    out = g[list(LOST_COLUMNS)].mean()
    n = g.size()
    for c in LOST_COLUMNS:
        out[f"{c}_ci95"] = metrics.band95(g[c].std(ddof=1).fillna(0.0).to_numpy(), n.to_numpy())
    out["n_seeds"] = n
    return out.reset_index().sort_values(["Q", "lost"], ignore_index=True)

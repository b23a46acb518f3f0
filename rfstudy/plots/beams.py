"""Figures of notebook 04 (beam selection, eq:beam-score): functions of beam scores and of the
tidy closed-loop table of :func:`rfstudy.study.runner.run_study`."""
from __future__ import annotations

import numpy as np
import pandas as pd
import matplotlib.pyplot as plt

from rfstudy.sim.array import codebook_angles
from rfstudy.plots import METHOD_COLORS, METHOD_LABELS
from rfstudy.study.closed_loop import parse_list

POLICY_COLORS = {"predicted": "C3", "fixed": "C7", "random": "C8", "oracle": "C9"}


def score_panel(scores, chosen, *, true_angles=None, sample_angles=None, title: str | None = None):
    """Beam scores over the codebook (eq:beam-score averaged over K samples), normalised to their
    maximum, with the chosen top-M_s beams highlighted, the predicted samples as a rug and the true
    target angles of the block as dashed lines. Angles in degrees; beams drawn at their direction."""
    scores = np.asarray(scores, dtype=float)
    n_s = scores.size
    ang = np.degrees(codebook_angles(n_s))
    order = np.argsort(ang)
    fig, ax = plt.subplots(figsize=(7.5, 3.2))
    norm = scores / scores.max() if scores.max() > 0 else scores
    is_chosen = np.isin(np.arange(n_s), np.asarray(chosen))
    width = np.gradient(ang[order]) * 0.8
    ax.bar(ang[order], norm[order], width=width, color=np.where(is_chosen[order], "C3", "C7"),
           alpha=0.85, label="score (chosen beams in red)")
    if sample_angles is not None:
        sa = np.degrees(np.ravel(sample_angles))
        ax.plot(sa, np.full(sa.shape, -0.04), "|", color="k", alpha=0.3, ms=8, label="predicted samples")
    if true_angles is not None:
        for i, t in enumerate(np.degrees(np.ravel(true_angles))):
            ax.axvline(t, color="C0", ls="--", lw=1, label="true angle" if i == 0 else None)
    ax.set(xlabel="beam direction / angle [deg]", ylabel="normalised score", xlim=(-90, 90), ylim=(-0.1, 1.05))
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)   # off the bars
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


def beams_over_time(table: pd.DataFrame, *, methods, n_codebook: int, n_train: int, seed=None,
                    max_targets: int | None = None, title: str | None = None):
    """The beams chosen for block l+1 (dots at their codebook direction) against the true target
    angles of block l+1 (lines), one panel per method, one legend above them."""
    methods = list(methods)
    fig, axes = plt.subplots(len(methods), 1, figsize=(8, 2.8 * len(methods)), sharex=True, squeeze=False)
    ang = np.degrees(codebook_angles(n_codebook))
    for ax, m in zip(axes[:, 0], methods):
        t = table[(table["method"] == m)]
        if seed is not None:
            t = t[t["seed"] == seed]
        t = t.sort_values("block")
        truth = parse_list(t["true_angles_deg"])
        beams = parse_list(t["next_beams"], dtype=int)
        blocks = t["block"].to_numpy() + 1                  # chosen for, and truth of, block l+1
        q = truth.shape[1] if max_targets is None else min(max_targets, truth.shape[1])
        ax.plot(np.repeat(blocks[:, None], beams.shape[1], 1).ravel(), ang[beams].ravel(), ".",
                color=METHOD_COLORS.get(m, "k"), ms=2.5, alpha=0.6, label="chosen beams")
        ax.plot(blocks, truth[:, :q], color="k", lw=0.9, alpha=0.8)
        ax.plot([], [], color="k", lw=0.9, label="true angles")
        ax.axvline(n_train - 0.5, color="k", ls="--", lw=1)
        ax.set(ylabel="angle [deg]", ylim=(-90, 90), title=f"{METHOD_LABELS.get(m, m)}")
    axes[-1, 0].set_xlabel("block l + 1")
    handles = [plt.Line2D([], [], ls="", marker=".", color="0.3", label="chosen beams (colour: method)"),
               plt.Line2D([], [], color="k", lw=0.9, label="true angles"),
               plt.Line2D([], [], color="k", ls="--", lw=1, label="L_train")]
    _legend_above(fig, handles, title)
    return fig


def _legend_above(fig, handles, title: str | None) -> None:
    """One legend above the panels (off the data), under the title if there is one."""
    height = fig.get_size_inches()[1]
    top = 1 - (0.72 if title else 0.38) / height          # room for the title (one line) and the legend (one row)
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 1 - (0.3 if title else 0.02) / height),
               ncol=len(handles), fontsize="small", frameon=False)
    if title:
        fig.suptitle(title, fontsize="medium", y=1 - 0.06 / height, va="top")
    fig.tight_layout(rect=(0, 0, 1, top))


def echo_energy(table: pd.DataFrame, *, by: str = "method", n_train: int | None = None, window: int = 10,
                title: str | None = None):
    """Received target echo power (target part of R_l alone) and the beam hit rate over blocks,
    one line per ``by`` value (``method`` or ``policy``), rolling mean of ``window`` blocks, mean
    over seeds; one legend above the panels."""
    if by not in ("method", "policy"):
        raise ValueError(f"unknown grouping {by!r}")
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 5.2), sharex=True)
    colors = METHOD_COLORS if by == "method" else POLICY_COLORS
    for key, t in table.groupby(by, observed=True, sort=False):
        g = t.groupby("block")[["target_echo_dbm", "beam_hit_rate"]].mean().sort_index()
        r = g.rolling(window, min_periods=1, center=True).mean()
        label = METHOD_LABELS.get(key, key) if by == "method" else key
        a.plot(r.index, r["target_echo_dbm"], color=colors.get(key), lw=1.2, label=label)
        b.plot(r.index, r["beam_hit_rate"], color=colors.get(key), lw=1.2, label=label)
    for ax in (a, b):
        if n_train is not None:
            ax.axvline(n_train - 0.5, color="k", ls="--", lw=1)
    a.set_ylabel("target echo [dBm]\nper rx antenna, slot")
    b.set(ylabel="beam hit rate", xlabel="block l", ylim=(-0.02, 1.02))
    _legend_above(fig, a.get_legend_handles_labels()[0], title)
    return fig


def policy_summary(table: pd.DataFrame, *, phase: str = "inference") -> pd.DataFrame:
    """Mean over the blocks of ``phase`` (and seeds) of the beam and error metrics per
    (method, policy), with ``<metric>_ci95``: the 95 % Student t half-width over the seeds' own
    means (:func:`rfstudy.estimators.metrics.band95`; 0 with one seed) and ``n_seeds``."""
    from rfstudy.estimators.metrics import band95

    t = table[table["phase"].astype(str) == phase] if phase != "all" else table
    cols = ["beam_hit_rate", "illumination_db", "target_echo_dbm", "rsse_angle_deg", "rsse_distance_m"]
    out = t.groupby(["method", "policy"], observed=True)[cols].mean()
    per_seed = t.groupby(["method", "policy", "seed"], observed=True)[cols].mean()
    sd = per_seed.groupby(level=["method", "policy"], observed=True).std(ddof=1).fillna(0.0)
    n = per_seed.groupby(level=["method", "policy"], observed=True).size()
    for c in cols:
        out[f"{c}_ci95"] = band95(sd[c], n)
    out["n_seeds"] = n
    return out.reset_index()


def policy_comparison(summary: pd.DataFrame, *, policies=("predicted", "fixed", "random", "oracle")):
    """Per method and beam policy, the mean of each beam and error metric with its 95 % Student t
    interval over the seeds (points, so no quantity in dB is drawn as a bar from an arbitrary
    baseline): hit rate, mean illumination of the targets, target echo power, angle RSSE."""
    methods = list(dict.fromkeys(summary["method"]))
    policies = [p for p in policies if p in set(summary["policy"])]
    cols = [("beam_hit_rate", "beam hit rate"), ("illumination_db", "illumination of targets [dB]"),
            ("target_echo_dbm", "target echo [dBm]"), ("rsse_angle_deg", "RSSE of angles [deg]")]
    fig, axes = plt.subplots(1, len(cols), figsize=(14, 3.4))
    x = np.arange(len(methods))
    w = 0.7 / max(len(policies), 1)
    for ax, (col, label) in zip(axes, cols):
        for i, p in enumerate(policies):
            d = summary[summary["policy"] == p].set_index("method").reindex(methods)
            err = d[f"{col}_ci95"] if f"{col}_ci95" in d else None
            ax.errorbar(x + (i - (len(policies) - 1) / 2) * w, d[col], yerr=err, fmt="o", capsize=3,
                        color=POLICY_COLORS.get(p), label=p)
        ax.set_xticks(x, [METHOD_LABELS.get(m, m) for m in methods])
        ax.set_xlim(-0.5, len(methods) - 0.5)
        ax.set_ylabel(label)
        if col in ("beam_hit_rate", "rsse_angle_deg"):
            ax.set_ylim(bottom=0)
    n = int(summary["n_seeds"].max()) if "n_seeds" in summary else None
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, ncol=len(labels), fontsize="small",
               title="beam policy" + ("" if not n else " (inference blocks; one seed: no interval)" if n == 1
                                      else f" (inference blocks; 95 % t interval over {n} seeds)"),
               loc="upper center", bbox_to_anchor=(0.5, 1.0), frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.82))
    return fig

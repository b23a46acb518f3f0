"""Figures of notebook 06 (the sensing-regime map): functions of the tables of :mod:`rfstudy.study.sweep`."""
from __future__ import annotations

import numpy as np
import pandas as pd
import matplotlib.pyplot as plt

from rfstudy.plots import METHOD_COLORS, METHOD_LABELS
from rfstudy.plots.evaluation import METRIC_LABELS, draws_seeds

#: the references that do not read the echo: horizontal lines (colour, dashes, label)
REFERENCE_STYLE = {"train-mean": ("0.45", (0, (4, 2)), "train-mean (echo-free, by index)"),
                   "grid": ("0.75", (0, (4, 2)), "grid (echo-free, by assignment)"),
                   "persistence": ("0.25", (0, (1, 1.5)), "persistence (the truth of block l)"),
                   "truth_cv": ("0.25", (0, (5, 1.5, 1, 1.5)), "truth_cv (constant velocity on the truth)")}
#: each row's axis label: the score and how it pairs
ROW_LABELS = {"rsse_angle_deg_assign": "angle RSSE [deg]\n(assigned on angle)",
              "rsse_distance_m_assign": "distance RSSE [m]\n(assigned on distance)",
              "gospa": "GOSPA\n[loss in deg]"}
BOUND_STYLE = {"crb_full_deg": ("k", "-", "CRB, full (known X)"),
               "crb_rx_deg": ("k", "--", "CRB, receive-only"),
               "crb_fitted_deg": ("k", (0, (6, 1.5, 1, 1.5, 1, 1.5)), "CRB, full, clutter estimated from the block (monostatic)")}


def _methods(summary: pd.DataFrame) -> list[str]:
    present = [m for m in dict.fromkeys(summary["method"].astype(str)) if m not in REFERENCE_STYLE]
    return [m for m in METHOD_COLORS if m in present] + [m for m in present if m not in METHOD_COLORS]


def _color(m: str, i: int) -> str:
    return METHOD_COLORS.get(m, f"C{(5 + i) % 10}")


def regime_map(summary: pd.DataFrame, *, clutter_labels: dict, metrics=("rsse_angle_deg_assign",
               "rsse_distance_m_assign", "gospa"), bounds=("crb_full_deg", "crb_rx_deg", "crb_fitted_deg"), logy=(True, False, False),
               title: str | None = None, seeds: pd.DataFrame | None = None):
    """Inference averages against the reflectivity offset: one row of panels per metric, one
    column per clutter power; one line per method with its 95 % band over seeds, the echo-free
    references as horizontal bands, and on the angle panels the CRBs (root-sum over the lit
    targets, mean over every method's inference blocks). With ``seeds`` (the per-seed averages,
    :func:`rfstudy.study.sweep.per_seed`) and fewer than FEW_SEEDS of them, every seed is drawn
    as a thin line instead of the band (a t interval over two seeds is 12.7 standard errors wide).

    ``summary`` is :func:`rfstudy.study.sweep.summarise`'s table; ``clutter_labels`` maps each
    ``clutter_dbm`` to its panel title.
    """
    seeds = seeds.reset_index() if seeds is not None else None
    few = draws_seeds(seeds)
    clutters = sorted(summary["clutter_dbm"].unique(), reverse=True)
    fig, axes = plt.subplots(len(metrics), len(clutters), figsize=(5.2 * len(clutters), 3.1 * len(metrics)),
                             sharex=True, sharey="row", squeeze=False)
    methods = _methods(summary)
    for j, c in enumerate(clutters):
        s = summary[summary["clutter_dbm"] == c]
        for i, metric in enumerate(metrics):
            ax = axes[i, j]
            if logy[i]:
                ax.set_yscale("log")
            for ref, (col, dashes, lab) in REFERENCE_STYLE.items():
                r = s[s["method"] == ref]
                if len(r):
                    mean, band = r[metric].mean(), r[f"{metric}_band"].mean()
                    if few:
                        for v in seeds[(seeds["method"] == ref) & (seeds["clutter_dbm"] == c)].groupby("seed")[metric].mean():
                            ax.axhline(v, color=col, ls=dashes, lw=0.6, alpha=0.6)
                    else:
                        ax.axhspan(mean - band, mean + band, color=col, alpha=0.2, lw=0)
                    ax.axhline(mean, color=col, ls=dashes, lw=1.6, label=lab)
            for k, m in enumerate(methods):
                d = s[s["method"] == m].sort_values("offset_db")
                col = _color(m, k)
                ax.plot(d["offset_db"], d[metric], marker="o", ms=3.5, lw=1.3, color=col,
                        label=METHOD_LABELS.get(m, m))
                if few:
                    e = seeds[(seeds["method"] == m) & (seeds["clutter_dbm"] == c)].sort_values("offset_db")
                    for _, one in e.groupby("seed"):
                        ax.plot(one["offset_db"], one[metric], lw=0.6, alpha=0.55, color=col)
                else:
                    ax.fill_between(d["offset_db"], d[metric] - d[f"{metric}_band"], d[metric] + d[f"{metric}_band"],
                                    color=col, alpha=0.18, lw=0)
            if i == 0:
                top = s[s["method"].isin(methods)][metric].max()
                for b in bounds:
                    if b not in s.columns:
                        continue
                    d = s[s["method"].isin(methods)].groupby("offset_db")[b].mean().dropna()
                    col, ls, lab = BOUND_STYLE.get(b, ("k", ":", b))
                    ax.plot(d.index, d.to_numpy(), color=col, ls=ls, lw=1.2, label=lab)
                if logy[i] and np.isfinite(top) and top > 0:
                    ax.set_ylim(top=3 * top)
            if j == 0:
                ax.set_ylabel(ROW_LABELS.get(metric, METRIC_LABELS.get(metric, metric)))
            if i == 0:
                ax.set_title(f"clutter: {clutter_labels.get(c, c)}")
            if i == len(metrics) - 1:
                ax.set_xlabel("reflectivity offset [dB]")
    handles = {}
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles.keys()), loc="lower center", ncol=4, fontsize="small",
               bbox_to_anchor=(0.5, 0.0), frameon=False)
    n = int(summary["n_seeds"].max()) if "n_seeds" in summary else 0
    spread = (f"thin lines: each of the {n} seeds" if few else
              f"bands: 95 % Student t over {n} seeds" if n >= 2 else "one seed")
    fig.suptitle((f"{title}\n" if title else "") + spread, fontsize="medium")
    n_rows = int(np.ceil(len(handles) / 4))
    fig.tight_layout(rect=(0, 0.035 * n_rows + 0.01, 1, 0.97 if title else 1))
    return fig


def detection_vs_snr(curve: pd.DataFrame, *, clutter_labels: dict, tol_deg: float, title: str | None = None):
    """Detection probability (an estimate within ``tol_deg`` of the target) against the per-target
    post-integration SNR as small multiples: one column per method, one row per clutter power,
    lit targets solid and unlit dashed with their 95 % bands, and the chance level of random
    angles; a three-entry legend. ``curve`` is :func:`rfstudy.study.sweep.detection_curve`'s table."""
    from matplotlib.lines import Line2D

    clutters = sorted(curve["clutter_dbm"].unique(), reverse=True)
    methods = _methods(curve)
    fig, axes = plt.subplots(len(clutters), len(methods), figsize=(2.1 * len(methods) + 0.8, 2.2 * len(clutters) + 0.9),
                             sharex=True, sharey=True, squeeze=False)
    for i, c in enumerate(clutters):
        s = curve[curve["clutter_dbm"] == c]
        for k, m in enumerate(methods):
            ax = axes[i, k]
            col = _color(m, k)
            for lit, ls in ((True, "-"), (False, "--")):
                d = s[(s["method"] == m) & (s["lit"] == lit)].sort_values("snr_db")
                if not len(d):
                    continue
                ax.plot(d["snr_db"], d["p"], ls=ls, marker="o", ms=2.5, lw=1.2, color=col)
                ax.fill_between(d["snr_db"], (d["p"] - d["band"]).clip(0), (d["p"] + d["band"]).clip(upper=1),
                                color=col, alpha=0.12, lw=0)
            if len(s):
                ax.axhline(float(s["chance"].iloc[0]), color="0.4", ls=":", lw=1)
            ax.set_ylim(-0.02, 1.02)
            if i == 0:
                ax.set_title(METHOD_LABELS.get(m, m), fontsize="small")
            if k == 0:
                ax.set_ylabel(f"clutter: {clutter_labels.get(c, c)}\nP(within {tol_deg:g}°)", fontsize="small")
            if i == len(clutters) - 1:
                ax.set_xlabel("SNR [dB]", fontsize="small")
            ax.tick_params(labelsize="x-small")
    keys = [Line2D([], [], color="0.2", ls="-", marker="o", ms=3, label="lit targets"),
            Line2D([], [], color="0.2", ls="--", marker="o", ms=3, label="unlit targets"),
            Line2D([], [], color="0.4", ls=":", label="chance (random angles)")]
    fig.legend(handles=keys, loc="lower center", ncol=3, fontsize="small", frameon=False)
    fig.suptitle((title + "; " if title else "") + "per-target SNR after integration; bands: 95 % binomial "
                 "(normal approximation) over the target-blocks of each SNR bin", fontsize="medium")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return fig

"""Figures of notebook 07: functions of the per-method bands of :func:`rfstudy.study.beyond.bands`."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

#: the order of the methods in the figures (those present are drawn)
REFERENCES = ["grid", "train-mean", "persistence", "truth_cv", "genie_cv", "kf", "cv", "stonesoup_gnn", "stonesoup_jpda",
              "music", "esprit", "cnn_plus"]
#: GOSPA's unit: the per-target loss of eq:per-target-loss-split expressed in degrees
GOSPA_LABEL = "GOSPA [loss in deg]"


def ablation(s, steps, *, title: str, metrics=(("rsse_angle_deg_assign", "angle RSSE, assignment on angle [deg]"),
                                               ("gospa", GOSPA_LABEL))):
    """Mean and 95 % band of every method and ablation step (labels ``steps``), one panel per
    metric; ``ddpm_plus`` once (as its own ablation step when that is among ``steps``, drawn in red)."""
    from rfstudy.study.beyond import FINAL_STEP

    last = [] if FINAL_STEP in steps else ["ddpm_plus"]
    order = list(dict.fromkeys(m for m in REFERENCES + list(steps) + last if m in s.index))
    colours = ["C3" if m in (FINAL_STEP, "ddpm_plus") else "C0" for m in order]
    fig, axes = plt.subplots(1, len(metrics), figsize=(11, 0.42 * len(order) + 1.5), sharey=True)
    for ax, (m, lab) in zip(np.atleast_1d(axes), metrics):
        y = np.arange(len(order))
        for yi, name, c in zip(y, order, colours):
            ax.errorbar(s.loc[name, m], yi, xerr=s.loc[name, f"{m}_ci95"], fmt="o", capsize=3, color=c)
        ax.set_yticks(y, [label(m) for m in order])
        ax.set_xlabel(lab)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].invert_yaxis()
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def label(method: str) -> str:
    """One display name per method in every figure (:data:`rfstudy.plots.METHOD_LABELS`; the
    references and ablation steps keep their own names)."""
    from rfstudy.plots import METHOD_LABELS

    return METHOD_LABELS.get(method, method)


def regimes(bands_by_regime: dict):
    """Per regime (columns), the angle RSSE on angle alone (top) and GOSPA (bottom), each method's
    mean over the seeds with its 95 % Student t interval (none with a single seed), the methods
    in the order of :data:`REFERENCES` then ``ddpm_plus`` (highlighted). The two scores have
    their own axes: GOSPA is in the per-target loss expressed in degrees (one metre weighs like
    ``sqrt(eta)`` rad), not an angle."""
    names = list(bands_by_regime)
    fig, axes = plt.subplots(2, len(names), figsize=(4.6 * len(names), 6.4), sharex="col", squeeze=False)
    for j, name in enumerate(names):
        s = bands_by_regime[name]
        ms = [m for m in REFERENCES + ["ddpm_plus"] if m in s.index]
        x = np.arange(len(ms))
        colours = ["C3" if m == "ddpm_plus" else ("0.55" if m in ("grid", "train-mean", "persistence", "truth_cv", "genie_cv")
                                                  else "C0") for m in ms]
        seeds = int(s["n_seeds"].max()) if "n_seeds" in s else None
        for i, (metric, ylab) in enumerate((("rsse_angle_deg_assign", "angle RSSE [deg]"), ("gospa", GOSPA_LABEL))):
            ax = axes[i, j]
            err = s.loc[ms, f"{metric}_ci95"].to_numpy() if f"{metric}_ci95" in s else None
            for xi, m, c in zip(x, ms, colours):
                ax.errorbar(xi, s.loc[m, metric], yerr=None if err is None else err[xi], fmt="o", color=c, capsize=3)
            ax.set_ylim(bottom=0)
            ax.grid(axis="y", alpha=0.3)
            if j == 0:
                ax.set_ylabel(ylab)
        axes[0, j].set_title(f"{name}" + (f" ({seeds} seed{'s' if seeds != 1 else ''})" if seeds else ""))
        axes[1, j].set_xticks(x, [label(m) for m in ms], rotation=45, ha="right")
    fig.text(0.01, 0.005, "Angle RSSE with the assignment on angle alone; GOSPA in the per-target loss expressed in "
             "degrees (1 m weighs as sqrt(eta) rad).\nGrey: references (echo-free, oracle, genie); blue: trackers; "
             "red: DDPM+. Bars: 95 % Student t interval over the seeds.", fontsize=8)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig

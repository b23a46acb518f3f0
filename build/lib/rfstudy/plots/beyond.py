"""Figures of notebook 07: functions of the per-method bands of :func:`rfstudy.study.beyond.bands`."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

#: the order of the methods in the figures (those present are drawn)
REFERENCES = ["grid", "train-mean", "persistence", "truth_cv", "genie_cv", "kf", "cv", "music", "esprit", "cnn_plus"]


def ablation(s, steps, *, title: str, metrics=(("rsse_angle_deg_assign", "angle RSSE, assignment on angle [deg]"),
                                               ("gospa", "GOSPA [deg]"))):
    """Mean and 95 % band of every method and ablation step (labels ``steps``), one panel per metric."""
    order = list(dict.fromkeys(m for m in REFERENCES + list(steps) + ["ddpm_plus"] if m in s.index))
    fig, axes = plt.subplots(1, len(metrics), figsize=(11, 0.42 * len(order) + 1.5), sharey=True)
    for ax, (m, lab) in zip(np.atleast_1d(axes), metrics):
        y = np.arange(len(order))
        ax.errorbar(s.loc[order, m], y, xerr=s.loc[order, f"{m}_ci95"], fmt="o", capsize=3)
        ax.set_yticks(y, order)
        ax.set_xlabel(lab)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].invert_yaxis()
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def regimes(bands_by_regime: dict):
    """GOSPA (bars) and angle RSSE by assignment (points) with 95 % bands, one panel per regime."""
    fig, axes = plt.subplots(1, len(bands_by_regime), figsize=(14, 4), sharey=False)
    for ax, (name, s) in zip(np.atleast_1d(axes), bands_by_regime.items()):
        ms = [m for m in REFERENCES + ["ddpm_plus"] if m in s.index]
        x = np.arange(len(ms))
        ax.bar(x, s.loc[ms, "gospa"], yerr=s.loc[ms, "gospa_ci95"], capsize=3, color="0.7", label="GOSPA")
        ax.errorbar(x, s.loc[ms, "rsse_angle_deg_assign"], yerr=s.loc[ms, "rsse_angle_deg_assign_ci95"],
                    fmt="o", color="C3", capsize=3, label="angle RSSE (assignment)")
        ax.set_xticks(x, ms, rotation=45, ha="right")
        ax.set_title(name)
        ax.set_ylabel("deg")
    np.atleast_1d(axes)[0].legend()
    fig.tight_layout()
    return fig

"""Figures of notebook 07: functions of the per-method bands of :func:`rfstudy.study.beyond.bands`
(and, where a regime has fewer than :data:`rfstudy.plots.evaluation.FEW_SEEDS` seeds, of the
tables they summarise, so that every seed is drawn instead of a t interval over two)."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from rfstudy.plots.evaluation import FEW_SEEDS, draws_seeds, per_seed_means, spread_words

#: the order of the methods in the figures (those present are drawn)
REFERENCES = ["grid", "train-mean", "persistence", "truth_cv", "genie_cv", "kf", "cv", "stonesoup_gnn", "stonesoup_jpda",
              "music", "esprit", "cnn_plus"]
#: the references a tracker must beat (echo-free, oracle, genie): drawn in grey, the trackers in blue
ORACLES = ("grid", "train-mean", "persistence", "truth_cv", "genie_cv")
#: GOSPA's unit: the per-target loss of eq:per-target-loss-split expressed in degrees
GOSPA_LABEL = "GOSPA [loss in deg]"


def _colour(method: str) -> str:
    from rfstudy.study.beyond import FINAL_STEP

    return "C3" if method in (FINAL_STEP, "ddpm_plus") else ("0.55" if method in ORACLES else "C0")


def _seeds(table, metric: str):
    """Per-seed inference means of ``metric`` by method when ``table`` has 2 to FEW_SEEDS - 1 seeds, else None."""
    if not draws_seeds(table):
        return None
    return per_seed_means(table, metric).groupby("method")[metric].apply(list)


def _mark(ax, at: float, s, m: str, metric: str, seeds, *, horizontal: bool) -> None:
    """Method ``m``'s mean at position ``at`` with its spread: each seed (``seeds``) or the 95 %
    Student t interval of ``s``."""
    c, v = _colour(m), s.loc[m, metric]
    xy = (lambda pos, val: (val, pos)) if horizontal else (lambda pos, val: (pos, val))
    if seeds is not None and m in seeds.index:
        ax.plot(*xy(at, v), "o", color=c)
        vals = np.asarray(seeds[m], dtype=float)
        ax.plot(*xy(np.full(len(vals), at), vals), ls="none", marker=".", ms=4, color=c, alpha=0.6)
        return
    err = s.loc[m, f"{metric}_ci95"] if f"{metric}_ci95" in s else None
    kw = {"xerr": err} if horizontal else {"yerr": err}
    ax.errorbar(*xy(at, v), fmt="o", capsize=3, color=c, **kw)


def _spread_note(table) -> str:
    """What shows the spread over seeds: :func:`~rfstudy.plots.evaluation.spread_words` of ``table``
    (without one, the bars of the bands)."""
    return spread_words(table["seed"].nunique(), "dots", "bars") if table is not None else "bars: 95 % Student t over the seeds"


def ablation(s, steps, *, title: str, table=None,
             metrics=(("rsse_angle_deg_assign", "angle RSSE, assignment on angle [deg], log"), ("gospa", GOSPA_LABEL))):
    """Mean and spread over seeds of every method and ablation step (labels ``steps``), one panel
    per metric: the 95 % Student t interval of ``s``, or every seed of ``table`` when it has fewer
    than FEW_SEEDS; the references in grey, ``ddpm_plus`` once in red (as its own ablation step
    when that is among ``steps``). The angle axis is logarithmic: the trackers at 1-3 deg and
    the echo-free references at 40-50 deg on one axis."""
    from rfstudy.study.beyond import FINAL_STEP

    last = [] if FINAL_STEP in steps else ["ddpm_plus"]
    order = list(dict.fromkeys(m for m in REFERENCES + list(steps) + last if m in s.index))
    fig, axes = plt.subplots(1, len(metrics), figsize=(11, 0.42 * len(order) + 1.5), sharey=True)
    for ax, (m, lab) in zip(np.atleast_1d(axes), metrics):
        seeds = _seeds(table, m)
        for yi, name in enumerate(order):
            _mark(ax, yi, s, name, m, seeds, horizontal=True)
        ax.set_yticks(np.arange(len(order)), [label(m) for m in order])
        if m.startswith("rsse_angle"):
            ax.set_xscale("log")
        ax.set_xlabel(lab)
        ax.grid(alpha=0.3, which="both")
    np.atleast_1d(axes)[0].invert_yaxis()
    fig.suptitle(f"{title}\ngrey: references (echo-free, oracle, genie); blue: trackers; red: DDPM+; "
                 f"{_spread_note(table)}", fontsize="medium")
    fig.tight_layout()
    return fig


def label(method: str) -> str:
    """One display name per method in every figure (:data:`rfstudy.plots.METHOD_LABELS`; the
    references and ablation steps keep their own names)."""
    from rfstudy.plots import METHOD_LABELS

    return METHOD_LABELS.get(method, method)


def regimes(bands_by_regime: dict, tables: dict | None = None):
    """Per regime (columns), the angle RSSE on angle alone (top, log axis) and GOSPA (bottom),
    each method's mean over the seeds with its spread (the 95 % Student t interval, or every seed
    of ``tables[regime]`` when it has fewer than FEW_SEEDS), the methods in the order of
    :data:`REFERENCES` then ``ddpm_plus`` (highlighted). The two scores have their own axes: GOSPA
    is in the per-target loss expressed in degrees (one metre weighs like ``sqrt(eta)`` rad), not
    an angle."""
    names = list(bands_by_regime)
    tables = tables or {}
    fig, axes = plt.subplots(2, len(names), figsize=(4.6 * len(names), 6.4), sharex="col", squeeze=False)
    for j, name in enumerate(names):
        s, table = bands_by_regime[name], tables.get(name)
        ms = [m for m in REFERENCES + ["ddpm_plus"] if m in s.index]
        x = np.arange(len(ms))
        n = int(s["n_seeds"].max()) if "n_seeds" in s else None
        for i, (metric, ylab) in enumerate((("rsse_angle_deg_assign", "angle RSSE [deg], log"), ("gospa", GOSPA_LABEL))):
            ax = axes[i, j]
            seeds = _seeds(table, metric)
            for xi, m in zip(x, ms):
                _mark(ax, xi, s, m, metric, seeds, horizontal=False)
            if i == 0:
                ax.set_yscale("log")
            else:
                ax.set_ylim(bottom=0)
            ax.grid(axis="y", alpha=0.3, which="both")
            if j == 0:
                ax.set_ylabel(ylab)
        how = _spread_note(table).split(":")[0]
        axes[0, j].set_title(f"{name}" + ((f" ({n} seeds; {how})" if n > 1 else f" ({n} seed)") if n else ""))
        axes[1, j].set_xticks(x, [label(m) for m in ms], rotation=45, ha="right")
    fig.text(0.01, 0.005, "Angle RSSE with the assignment on angle alone; GOSPA in the per-target loss expressed in "
             "degrees (1 m weighs as sqrt(eta) rad).\nGrey: references (echo-free, oracle, genie); blue: trackers; "
             f"red: DDPM+. Bars: 95 % Student t interval over the seeds; dots: each seed (fewer than {FEW_SEEDS} seeds).",
             fontsize=8)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig

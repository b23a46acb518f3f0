"""Figures of notebook 05 (Section IV, Figs. 2-3): functions of the tidy closed-loop table of
:func:`rfstudy.study.runner.run_study`."""
from __future__ import annotations

import pandas as pd
import matplotlib.pyplot as plt

from rfstudy.estimators.metrics import band95
from rfstudy.plots import METHOD_COLORS, METHOD_LABELS

METRIC_LABELS = {
    "rsse_angle_deg": "RSSE of angles [deg]",
    "rsse_distance_m": "RSSE of distances [m]",
    "gospa": "GOSPA [loss in deg]",
    "rsse_angle_deg_assign": "RSSE of angles, by assignment on angle [deg]",
    "rsse_distance_m_assign": "RSSE of distances, by assignment on distance [m]",
}

#: below this many seeds the figures draw every seed instead of a 95 % band: the Student t
#: interval over 2 or 3 seeds is 12.7 or 4.3 standard errors wide (below zero for a positive
#: score, across a whole log axis) and says less than the seeds themselves
FEW_SEEDS = 4


def draws_seeds(table: pd.DataFrame | None) -> bool:
    """Whether a figure of ``table`` draws every seed (2 to FEW_SEEDS - 1 of them) instead of a band."""
    return table is not None and 2 <= table["seed"].nunique() < FEW_SEEDS


def spread_words(n_seeds: int, few: str = "thin lines", many: str = "band") -> str:
    """How a figure over ``n_seeds`` seeds shows their spread (its subtitle says so): ``few``
    (each seed drawn) below :data:`FEW_SEEDS` seeds, else ``many`` (the 95 % Student t interval)."""
    if n_seeds < 2:
        return "one seed"
    if n_seeds < FEW_SEEDS:
        return f"{few}: each of the {n_seeds} seeds"
    return f"{many}: 95 % Student t over {n_seeds} seeds"


def per_seed_means(table: pd.DataFrame, metric: str, *, phase: str = "inference") -> pd.DataFrame:
    """Mean of ``metric`` over the blocks of ``phase`` per (method, Q, seed): the points the
    summary's means and intervals are made of."""
    t = table[table["phase"].astype(str) == phase]
    return t.groupby(["method", "Q", "seed"], observed=True)[metric].mean().reset_index()


def _methods(table: pd.DataFrame, methods=None) -> list[str]:
    present = list(dict.fromkeys(table["method"].astype(str)))
    order = [m for m in METHOD_COLORS if m in present] + [m for m in present if m not in METHOD_COLORS]
    return [m for m in (methods or order) if m in present]


def smoothed_seeds(table: pd.DataFrame, metric: str, *, window: int = 1) -> pd.DataFrame:
    """Per (method, seed, block): ``metric`` after a centred rolling mean of ``window`` blocks
    within each seed (column ``value``)."""
    if window < 1:
        raise ValueError("window must be at least 1")
    t = table.sort_values(["method", "seed", "block"])
    vals = t.groupby(["method", "seed"], observed=True)[metric].transform(
        lambda s: s.rolling(window, center=True, min_periods=1).mean())
    return t[["method", "seed", "block"]].assign(value=vals.to_numpy())


def smoothed_over_blocks(table: pd.DataFrame, metric: str, *, window: int = 1) -> pd.DataFrame:
    """Per (method, block): mean over seeds of ``metric`` (after a centred rolling mean of
    ``window`` blocks within each seed, :func:`smoothed_seeds`) and the half-width of a 95 % band
    over seeds (the Student t interval, :func:`rfstudy.estimators.metrics.band95`; 0 with one seed)."""
    g = smoothed_seeds(table, metric, window=window).groupby(["method", "block"], observed=True)["value"]
    res = pd.DataFrame({"mean": g.mean(), "sd": g.std(ddof=1), "n": g.size()}).reset_index()
    res["band"] = band95(res["sd"].fillna(0.0), res["n"])
    return res


def _spread(ax, s: pd.DataFrame, seeds: pd.DataFrame | None, m: str, color, *, alpha: float) -> None:
    """Method ``m``'s spread over seeds: every seed's curve (``seeds``, when there are fewer than
    :data:`FEW_SEEDS`), else the 95 % Student t band of ``s``."""
    if seeds is not None:
        for _, d in seeds[seeds["method"] == m].groupby("seed"):
            ax.plot(d["block"], d["value"], color=color, lw=0.5, alpha=0.55)
        return
    d = s[s["method"] == m]
    ax.fill_between(d["block"], d["mean"] - d["band"], d["mean"] + d["band"], color=color, alpha=alpha, lw=0)


def _few_seeds(table: pd.DataFrame, metric: str, window: int) -> pd.DataFrame | None:
    return smoothed_seeds(table, metric, window=window) if draws_seeds(table) else None


def over_blocks(table: pd.DataFrame, *, metrics=("rsse_angle_deg", "rsse_distance_m"), n_train: int,
                methods=None, window: int = 1, logy: bool = True, title: str | None = None,
                layout: str = "multiples"):
    """RSSE (or any metric) over blocks with a 95 % band over seeds and the training/inference
    boundary L_train marked (Fig. 2 of the paper). ``layout="multiples"`` (default): small
    multiples, one column per method (the other methods in light grey behind it) and one row per
    metric, so nine methods do not overlap in one panel; ``"overlay"``: the paper's layout, one
    panel per metric with every method in it."""
    if layout == "multiples":
        return _over_blocks_multiples(table, metrics=metrics, n_train=n_train, methods=methods, window=window,
                                      logy=logy, title=title)
    if layout != "overlay":
        raise ValueError(f"unknown layout {layout!r}; known: multiples, overlay")
    fig, axes = plt.subplots(len(metrics), 1, figsize=(7.5, 2.8 * len(metrics)), sharex=True, squeeze=False)
    for ax, metric in zip(axes[:, 0], metrics):
        s = smoothed_over_blocks(table, metric, window=window)
        seeds = _few_seeds(table, metric, window)
        for m in _methods(table, methods):
            d = s[s["method"] == m]
            c = METHOD_COLORS.get(m)
            ax.plot(d["block"], d["mean"], color=c, lw=1.2, label=METHOD_LABELS.get(m, m))
            _spread(ax, s, seeds, m, c, alpha=0.2)
        ax.axvline(n_train - 0.5, color="k", ls="--", lw=1)
        ax.text(n_train, 1.0, "  inference", transform=ax.get_xaxis_transform(), va="top", fontsize="small")
        ax.text(n_train, 1.0, "training  ", transform=ax.get_xaxis_transform(), va="top", ha="right",
                fontsize="small")
        if logy:
            ax.set_yscale("log")
            # a band reaching down to 0 runs off the bottom of the axis instead of spiking to 1e-3
            positive = s.loc[s["mean"] > 0, "mean"]
            if len(positive):
                ax.set_ylim(bottom=0.5 * positive.min())
        ax.set_ylabel(METRIC_LABELS.get(metric, metric))
    axes[-1, 0].set_xlabel("block l")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, ncol=len(labels), fontsize="small", loc="upper center",
               bbox_to_anchor=(0.5, 1.0), frameon=False)
    axes[0, 0].set_title((f"{title}; " if title else "") + spread_words(table["seed"].nunique()), pad=22)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def _method_panel(ax, s: pd.DataFrame, methods, m: str, color, n_train: int, seeds=None) -> None:
    """One small multiple: method ``m``'s mean over blocks with its spread over seeds (:func:`_spread`),
    the other ``methods`` in light grey behind it, and the training/inference boundary (``s``:
    :func:`smoothed_over_blocks`; ``seeds``: :func:`smoothed_seeds` or None)."""
    for other in methods:
        if other != m:
            d = s[s["method"] == other]
            ax.plot(d["block"], d["mean"], color="0.82", lw=0.8)
    d = s[s["method"] == m]
    ax.plot(d["block"], d["mean"], color=color, lw=1.4)
    _spread(ax, s, seeds, m, color, alpha=0.25)
    ax.axvline(n_train - 0.5, color="k", ls="--", lw=0.8)


def _over_blocks_multiples(table, *, metrics, n_train, methods, window, logy, title):
    ms = _methods(table, methods)
    fig, axes = plt.subplots(len(metrics), len(ms), figsize=(2.3 * len(ms) + 1.0, 2.3 * len(metrics) + 0.8),
                             sharex=True, sharey="row", squeeze=False)
    for i, metric in enumerate(metrics):
        s = smoothed_over_blocks(table, metric, window=window)
        seeds = _few_seeds(table, metric, window)
        positive = s.loc[s["mean"] > 0, "mean"]
        for j, m in enumerate(ms):
            ax = axes[i, j]
            _method_panel(ax, s, ms, m, METHOD_COLORS.get(m, f"C{j}"), n_train, seeds)
            if logy:
                ax.set_yscale("log")
                if len(positive):
                    ax.set_ylim(bottom=0.5 * positive.min())
            if i == 0:
                ax.set_title(METHOD_LABELS.get(m, m), fontsize="small")
            if j == 0:
                ax.set_ylabel(METRIC_LABELS.get(metric, metric), fontsize="small")
            if i == len(metrics) - 1:
                ax.set_xlabel("block l", fontsize="small")
            ax.tick_params(labelsize="x-small")
    sub = ("dashed: L_train (training | inference); grey: the other methods; "
           + spread_words(table["seed"].nunique()))
    fig.suptitle((f"{title}\n" if title else "") + sub, fontsize="small")
    fig.tight_layout()
    return fig


def _against_q(ax, summary: pd.DataFrame, table, metric: str, methods) -> None:
    """Each method's inference mean against Q with its spread over seeds: the seeds' own means
    as dots when there are fewer than :data:`FEW_SEEDS` (and ``table`` is given), else the 95 %
    Student t interval as error bars."""
    few = draws_seeds(table)
    pts = per_seed_means(table, metric) if few else None
    qs = sorted(summary["Q"].unique())
    step = (min(b - a for a, b in zip(qs, qs[1:])) if len(qs) > 1 else 1.0) * 0.25
    for k, m in enumerate(methods):
        d = summary[summary["method"] == m].sort_values("Q")
        c = METHOD_COLORS.get(m)
        off = (k - (len(methods) - 1) / 2) * step / max(len(methods), 1)   # side by side, not on top
        if few:
            ax.plot(d["Q"] + off, d[metric], marker="o", ms=4, color=c, label=METHOD_LABELS.get(m, m))
            e = pts[pts["method"] == m]
            ax.plot(e["Q"] + off, e[metric], ls="none", marker=".", ms=3.5, color=c, alpha=0.6)
        else:
            ax.errorbar(d["Q"] + off, d[metric], yerr=d[f"{metric}_ci95"], marker="o", ms=4, capsize=3,
                        color=c, label=METHOD_LABELS.get(m, m))


def versus_q(summary: pd.DataFrame, *, metrics=("rsse_angle_deg", "rsse_distance_m"), methods=None,
             logy: bool = True, title: str | None = None, table: pd.DataFrame | None = None):
    """Average inference metric against Q, one panel per metric (Fig. 3 of the paper), with the
    spread over seeds (:func:`_against_q`: each seed with ``table`` and fewer than
    :data:`FEW_SEEDS` seeds, else 95 % Student t error bars). ``summary`` is
    :func:`rfstudy.study.runner.summarise`'s table, ``table`` the closed-loop table it summarises."""
    fig, axes = plt.subplots(len(metrics), 1, figsize=(6.5, 3.0 * len(metrics)), sharex=True, squeeze=False)
    for ax, metric in zip(axes[:, 0], metrics):
        _against_q(ax, summary, table, metric, _methods(summary, methods))
        if logy:
            ax.set_yscale("log")
        ax.set_ylabel("inference mean\n" + METRIC_LABELS.get(metric, metric))
    axes[-1, 0].set_xlabel("number of targets Q")
    axes[-1, 0].set_xticks(sorted(summary["Q"].unique()))
    handles, labels = axes[0, 0].get_legend_handles_labels()          # one legend, off the data
    fig.legend(handles, labels, fontsize="small", loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    if table is not None:
        words = spread_words(table["seed"].nunique(), "dots", "bars")
    else:                                   # the summary alone: its intervals, however few the seeds
        n = int(summary["n_seeds"].max()) if "n_seeds" in summary else None
        words = "one seed" if n == 1 else f"bars: 95 % Student t over {n or 'the'} seeds"
    axes[0, 0].set_title((f"{title}\n" if title else "") + words, fontsize="small")
    fig.tight_layout()
    return fig


def gospa_panels(table: pd.DataFrame, summary: pd.DataFrame, *, n_q: int, n_train: int, methods=None,
                 window: int = 1, title: str | None = None):
    """GOSPA over blocks for Q = ``n_q`` as small multiples (one panel per method, the others in
    grey behind it, band = 95 % Student t over seeds) and its mean over the inference blocks
    against Q (right), to set next to the RSSE figures."""
    ms = _methods(table, methods)
    n_cols = min(len(ms), 4)
    n_rows = -(-len(ms) // n_cols)
    fig = plt.figure(figsize=(1.9 * n_cols + 5.2, 2.2 * n_rows + 1.1))
    grid = fig.add_gridspec(n_rows, n_cols + 2, width_ratios=[1.0] * n_cols + [0.2, 2.8])
    s = smoothed_over_blocks(table[table["Q"] == n_q], "gospa", window=window)
    seeds = _few_seeds(table[table["Q"] == n_q], "gospa", window)
    first = None
    for k, m in enumerate(ms):
        row, j = divmod(k, n_cols)
        ax = fig.add_subplot(grid[row, j], sharey=first, sharex=first)
        first = first or ax
        _method_panel(ax, s, ms, m, METHOD_COLORS.get(m, f"C{k}"), n_train, seeds)
        ax.set_title(METHOD_LABELS.get(m, m), fontsize="small")
        ax.tick_params(labelsize="x-small", labelleft=j == 0, labelbottom=k + n_cols >= len(ms))
        if k + n_cols >= len(ms):
            ax.set_xlabel("block l", fontsize="small")
        if j == 0:
            ax.set_ylabel(f"GOSPA, Q = {n_q}\n[loss in deg]", fontsize="small")
    b = fig.add_subplot(grid[:, -1])
    _against_q(b, summary, table, "gospa", ms)
    b.set_xlabel("number of targets Q", fontsize="small")
    b.set_ylabel("mean inference GOSPA\n[loss in deg]", fontsize="small")
    b.set_xticks(sorted(summary["Q"].unique()))
    b.tick_params(labelsize="x-small")
    b.legend(fontsize="x-small", loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    sub = ("left: over blocks (dashed: L_train; grey: the other methods); right: against Q; "
           + spread_words(table["seed"].nunique(), "thin lines and dots", "bands and bars"))
    fig.suptitle((f"{title}\n" if title else "") + sub, fontsize="small")
    fig.tight_layout()
    return fig


def summary_table(summary: pd.DataFrame, *, metrics=("rsse_angle_deg", "rsse_distance_m", "gospa"),
                  digits: int = 2) -> pd.DataFrame:
    """The table of averages as printed by notebook 05: "mean +- half-width of the 95 % t interval" per (method, Q)."""
    out = summary[["method", "Q"]].copy()
    for metric in metrics:
        out[metric] = [f"{m:.{digits}f} ± {s:.{digits}f}" for m, s in
                       zip(summary[metric], summary[f"{metric}_ci95"])]
    out["method"] = out["method"].map(lambda m: METHOD_LABELS.get(m, m))
    return out.set_index(["method", "Q"])

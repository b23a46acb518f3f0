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


def _methods(table: pd.DataFrame, methods=None) -> list[str]:
    present = list(dict.fromkeys(table["method"].astype(str)))
    order = [m for m in METHOD_COLORS if m in present] + [m for m in present if m not in METHOD_COLORS]
    return [m for m in (methods or order) if m in present]


def smoothed_over_blocks(table: pd.DataFrame, metric: str, *, window: int = 1) -> pd.DataFrame:
    """Per (method, block): mean over seeds of ``metric`` (after a centred rolling mean of
    ``window`` blocks within each seed) and the half-width of a 95 % band over seeds
    (the Student t interval, :func:`rfstudy.estimators.metrics.band95`; 0 with one seed)."""
    if window < 1:
        raise ValueError("window must be at least 1")
    t = table.sort_values(["method", "seed", "block"])
    vals = t.groupby(["method", "seed"], observed=True)[metric].transform(
        lambda s: s.rolling(window, center=True, min_periods=1).mean())
    t = t.assign(_v=vals)
    g = t.groupby(["method", "block"], observed=True)["_v"]
    res = pd.DataFrame({"mean": g.mean(), "sd": g.std(ddof=1), "n": g.size()}).reset_index()
    res["band"] = band95(res["sd"].fillna(0.0), res["n"])
    return res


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
        for m in _methods(table, methods):
            d = s[s["method"] == m]
            c = METHOD_COLORS.get(m)
            ax.plot(d["block"], d["mean"], color=c, lw=1.2, label=METHOD_LABELS.get(m, m))
            ax.fill_between(d["block"], d["mean"] - d["band"], d["mean"] + d["band"], color=c, alpha=0.2, lw=0)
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
    if title:
        axes[0, 0].set_title(title, pad=22)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def _method_panel(ax, s: pd.DataFrame, methods, m: str, color, n_train: int) -> None:
    """One small multiple: method ``m``'s mean over blocks with its band, the other ``methods``
    in light grey behind it, and the training/inference boundary (``s``: :func:`smoothed_over_blocks`)."""
    for other in methods:
        if other != m:
            d = s[s["method"] == other]
            ax.plot(d["block"], d["mean"], color="0.82", lw=0.8)
    d = s[s["method"] == m]
    ax.plot(d["block"], d["mean"], color=color, lw=1.4)
    ax.fill_between(d["block"], d["mean"] - d["band"], d["mean"] + d["band"], color=color, alpha=0.25, lw=0)
    ax.axvline(n_train - 0.5, color="k", ls="--", lw=0.8)


def _over_blocks_multiples(table, *, metrics, n_train, methods, window, logy, title):
    ms = _methods(table, methods)
    fig, axes = plt.subplots(len(metrics), len(ms), figsize=(2.3 * len(ms) + 1.0, 2.3 * len(metrics) + 0.8),
                             sharex=True, sharey="row", squeeze=False)
    for i, metric in enumerate(metrics):
        s = smoothed_over_blocks(table, metric, window=window)
        positive = s.loc[s["mean"] > 0, "mean"]
        for j, m in enumerate(ms):
            ax = axes[i, j]
            _method_panel(ax, s, ms, m, METHOD_COLORS.get(m, f"C{j}"), n_train)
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
    sub = "dashed: L_train (training | inference); grey: the other methods; band: 95 % Student t over seeds"
    fig.suptitle((f"{title}\n" if title else "") + sub, fontsize="small")
    fig.tight_layout()
    return fig


def versus_q(summary: pd.DataFrame, *, metrics=("rsse_angle_deg", "rsse_distance_m"), methods=None,
             logy: bool = True, title: str | None = None):
    """Average inference metric against Q, one panel per metric, error bars = 95 % over seeds
    (Fig. 3 of the paper). ``summary`` is :func:`rfstudy.study.runner.summarise`'s table."""
    fig, axes = plt.subplots(len(metrics), 1, figsize=(6.5, 3.0 * len(metrics)), sharex=True, squeeze=False)
    for ax, metric in zip(axes[:, 0], metrics):
        for m in _methods(summary, methods):
            d = summary[summary["method"] == m].sort_values("Q")
            ax.errorbar(d["Q"], d[metric], yerr=d[f"{metric}_ci95"], marker="o", ms=4, capsize=3,
                        color=METHOD_COLORS.get(m), label=METHOD_LABELS.get(m, m))
        if logy:
            ax.set_yscale("log")
        ax.set_ylabel("inference mean\n" + METRIC_LABELS.get(metric, metric))
    axes[-1, 0].set_xlabel("number of targets Q")
    axes[-1, 0].set_xticks(sorted(summary["Q"].unique()))
    handles, labels = axes[0, 0].get_legend_handles_labels()          # one legend, off the data
    fig.legend(handles, labels, fontsize="small", loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    if title:
        axes[0, 0].set_title(title)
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
    grid = fig.add_gridspec(n_rows, n_cols + 2, width_ratios=[1.0] * n_cols + [0.45, 2.8])
    s = smoothed_over_blocks(table[table["Q"] == n_q], "gospa", window=window)
    first = None
    for k, m in enumerate(ms):
        row, j = divmod(k, n_cols)
        ax = fig.add_subplot(grid[row, j], sharey=first, sharex=first)
        first = first or ax
        _method_panel(ax, s, ms, m, METHOD_COLORS.get(m, f"C{k}"), n_train)
        ax.set_title(METHOD_LABELS.get(m, m), fontsize="small")
        ax.tick_params(labelsize="x-small", labelleft=j == 0, labelbottom=k + n_cols >= len(ms))
        if k + n_cols >= len(ms):
            ax.set_xlabel("block l", fontsize="small")
        if j == 0:
            ax.set_ylabel(f"GOSPA, Q = {n_q}\n[loss in deg]", fontsize="small")
    b = fig.add_subplot(grid[:, -1])
    for m in ms:
        e = summary[summary["method"] == m].sort_values("Q")
        b.errorbar(e["Q"], e["gospa"], yerr=e["gospa_ci95"], marker="o", ms=4, capsize=3,
                   color=METHOD_COLORS.get(m), label=METHOD_LABELS.get(m, m))
    b.set_xlabel("number of targets Q", fontsize="small")
    b.set_ylabel("mean inference GOSPA\n[loss in deg]", fontsize="small")
    b.set_xticks(sorted(summary["Q"].unique()))
    b.tick_params(labelsize="x-small")
    b.legend(fontsize="x-small", loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    sub = ("left: over blocks (dashed: L_train; grey: the other methods); right: against Q; "
           "bands and bars: 95 % Student t over seeds")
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

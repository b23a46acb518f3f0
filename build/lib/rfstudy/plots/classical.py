"""Figures of notebook 01b (what a classical estimator sees in one block), as functions of the tidy
tables of :func:`rfstudy.study.studies.block_snapshot`."""
from __future__ import annotations

import numpy as np
import pandas as pd

from rfstudy.sim.array import beampattern, dft_codebook
from rfstudy.plots import METHOD_COLORS, METHOD_LABELS, TYPE_COLORS, plt


def block_view(snap: dict[str, pd.DataFrame], params, *, floor_db: float = -30.0):
    """One panel per case (reflectivity offset): the MUSIC pseudo-spectrum of the echo, the same on
    the target-only echo, the probing beams' patterns, the true angles and the MUSIC / ESPRIT
    estimates, all against the angle in degrees."""
    cases = list(dict.fromkeys(snap["spectrum"]["case"]))
    fig, axes = plt.subplots(len(cases), 1, figsize=(9, 3.2 * len(cases)), sharex=True, squeeze=False)
    n_tx, n_cb = params.system.n_tx, params.system.codebook_size
    grid = np.radians(np.linspace(-90, 90, 721))
    cb = dft_codebook(n_cb)
    if n_cb != n_tx:
        raise ValueError(f"codebook of {n_cb} beams for {n_tx} antennas")
    for ax, case in zip(axes[:, 0], cases):
        sp = snap["spectrum"][snap["spectrum"].case == case]
        tr = snap["truth"][snap["truth"].case == case]
        es = snap["estimates"][snap["estimates"].case == case]
        bm = snap["beams"][snap["beams"].case == case]
        # probing beams (secondary axis, normalised power gain in dB)
        ax2 = ax.twinx()
        gains = beampattern(cb[bm.beam.to_numpy()], grid)             # (M_s, G)
        for g in gains:
            ax2.plot(np.degrees(grid), np.maximum(10 * np.log10(np.maximum(g, 1e-12)), -40),
                     color="0.55", alpha=0.6, lw=0.7)
        ax2.set_ylim(-40, 3)
        ax2.set_ylabel("beam gain [dB]", color="0.45")
        ax2.grid(False)
        ax.set_zorder(ax2.get_zorder() + 1)
        ax.patch.set_visible(False)
        # pseudo-spectra
        ax.plot(sp.theta_deg, np.maximum(sp.music_db, floor_db), color=METHOD_COLORS["music"], lw=1.3,
                label="MUSIC, echo")
        ax.plot(sp.theta_deg, np.maximum(sp.music_db_targets, floor_db), color="k", lw=0.8, ls="--",
                alpha=0.6, label="MUSIC, target echo alone")
        # truth and estimates
        for _, row in tr.iterrows():
            ax.axvline(row.theta_deg, color=TYPE_COLORS.get(row.type, "k"), lw=1.0, alpha=0.8)
        top = max(float(np.max(sp.music_db)), float(np.max(sp.music_db_targets))) + 3
        for method, y in (("music", top), ("esprit", top + 4)):
            e = es[es.method == method]
            ax.scatter(e.theta_deg, np.full(len(e), y), marker="v", s=28, color=METHOD_COLORS[method],
                       label=f"{METHOD_LABELS[method]} estimates", zorder=5)
        ax.set_ylim(floor_db, top + 8)
        ax.set_ylabel("pseudo-spectrum [dB]")
        ax.set_title(f"{case}: true angles (vertical lines, by type), estimates (triangles)")
    hw = np.degrees(params.sector_half_width)
    for ax in axes[:, 0]:
        ax.axvspan(-90, -hw, color="0.9", zorder=0)
        ax.axvspan(hw, 90, color="0.9", zorder=0)
    axes[-1, 0].set_xlim(-90, 90)
    axes[-1, 0].set_xlabel("angle θ [deg]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    handles += [plt.Line2D([], [], color=c, lw=1) for c in TYPE_COLORS.values()]
    labels += [f"true {t}" for t in TYPE_COLORS]
    handles.append(plt.Line2D([], [], color="0.55", lw=0.7))
    labels.append("probing beams (right axis)")
    fig.legend(handles, labels, loc="upper center", ncol=4, fontsize="small", bbox_to_anchor=(0.5, 1.02))
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig

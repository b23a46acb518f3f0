"""Figures of notebook 01 (system model): beampatterns, trajectories, reflectivity, echo, link budget."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from rfstudy.sim.array import beampattern, dft_codebook
from rfstudy.sim.echo import equal_powers
from rfstudy.plots import TYPE_COLORS


def beampatterns(params, beams, *, n_grid: int = 1441):
    """(a) every DFT codebook beam's gain |a_t(theta)^H v_k|^2 in dB, the probing beams ``beams``
    highlighted; (b) the transmit beampattern sum_m P_m |a_t^H v_m|^2 of those beams at P_Tx/M_s each."""
    sy = params.system
    theta = np.linspace(-np.pi / 2, np.pi / 2, n_grid)
    C = dft_codebook(sy.codebook_size)
    G = 10 * np.log10(np.maximum(beampattern(C, theta, sy.n_tx), 1e-6))
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.6), sharex=True)
    deg, w = np.degrees(theta), params.system.sector_half_width_deg
    for k in range(C.shape[0]):
        on = k in set(np.asarray(beams).tolist())
        ax[0].plot(deg, G[k], lw=1.3 if on else 0.5, color="C3" if on else "0.7", zorder=3 if on else 1)
    ax[0].set(ylim=(-40, 2), xlabel="angle θ [deg]", ylabel="gain |a_t(θ)ᴴ v_k|² [dB]",
              title=f"{sy.codebook_size}-beam DFT codebook (N_t = {sy.n_tx}); red: the {len(beams)} probing beams")
    P = equal_powers(params, len(beams))
    tx = (P[:, None] * beampattern(C[np.asarray(beams)], theta, sy.n_tx)).sum(0)
    ax[1].plot(deg, 10 * np.log10(tx / params.tx_power_w + 1e-12) , color="C0")
    ax[1].set(ylim=(-40, 2), xlabel="angle θ [deg]", ylabel="Σ P_m |a_tᴴ v_m|² / P_Tx [dB]",
              title="transmit beampattern of the probing beams")
    for a in ax:
        a.axvspan(-90, -w, color="0.93", zorder=0); a.axvspan(w, 90, color="0.93", zorder=0)
        a.set_xlim(-90, 90)
    fig.tight_layout()
    return fig


def trajectories(table: pd.DataFrame, params):
    """Target trajectories (a ``scene_table``) in polar coordinates, coloured by type; dots: start."""
    fig = plt.figure(figsize=(7.5, 4.6))
    ax = fig.add_subplot(projection="polar")
    for (_, typ), g in table.groupby(["target", "type"], sort=False):
        g = g.sort_values("block")
        th = np.radians(g.angle_deg.to_numpy())
        ax.plot(th, g.distance_m, color=TYPE_COLORS[typ], lw=1.0)
        ax.plot(th[:1], g.distance_m.to_numpy()[:1], "o", color=TYPE_COLORS[typ], ms=4)
    w, sy = params.system.sector_half_width_deg, params.system
    ax.set_thetamin(-w); ax.set_thetamax(w); ax.set_theta_zero_location("N"); ax.set_theta_direction(-1)
    ax.set_rlim(0, sy.r_cell_m); ax.set_rorigin(0)
    ax.fill_between(np.radians(np.linspace(-w, w, 100)), 0, sy.r_min_m, color="0.9")
    handles = [plt.Line2D([], [], color=c, label=t) for t, c in TYPE_COLORS.items() if t in set(table.type)]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    n = table.block.nunique()
    ax.set_title(f"{table.target.nunique()} targets over {n} blocks ({n * sy.n_slots * sy.slot_duration_s:.1f} s)")
    return fig


def reflectivity(table: pd.DataFrame):
    """The reflectivity processes of a ``scene_table`` over blocks: log-amplitude 20 log10 A
    (glints marked), phase phi, and the coefficient |beta| = g A in dB (distance included)."""
    fig, ax = plt.subplots(3, 1, figsize=(10, 7.5), sharex=True)
    for (_, typ), g in table.groupby(["target", "type"], sort=False):
        g, c = g.sort_values("block"), TYPE_COLORS[typ]
        ax[0].plot(g.block, g.amplitude_db, color=c, lw=0.8)
        gl = g[g.glint]
        ax[0].plot(gl.block, gl.amplitude_db, "x", color=c, ms=4)
        ax[1].plot(g.block, np.unwrap(g.phase_rad) / np.pi, color=c, lw=0.8)
        ax[2].plot(g.block, g.gain_db, color=c, lw=0.8)
    ax[0].set(ylabel="20 log₁₀ A [dB]", title="log-amplitude AR(1) around each target's nominal level (×: glint)")
    ax[1].set(ylabel="unwrapped φ / π", title="phase: AR(1) phase velocity with sign flips")
    ax[2].set(ylabel="|β| [dB]", xlabel="block l", title="coefficient β = g A e^{jφ}, g = (λ/4πd)²")
    handles = [plt.Line2D([], [], color=c, label=t) for t, c in TYPE_COLORS.items() if t in set(table.type)]
    fig.legend(handles=handles, loc="upper center", ncol=3, fontsize="small", frameon=False,
               bbox_to_anchor=(0.5, 1.0))                       # one legend, off the data
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def echo_magnitude(views: dict, params):
    """|R|^2 in dBm over receive antennas x slots for each echo of ``rfstudy.study.studies.echo_views``."""
    echoes = views["echoes"]
    n = len(echoes)
    fig, ax = plt.subplots(1, n, figsize=(3.3 * n + 1, 3.4), sharey=True)
    ax = np.atleast_1d(ax)
    mags = {k: 10 * np.log10(np.abs(R) ** 2 + 1e-30) + 30 for k, R in echoes.items()}
    lo = min(np.percentile(m, 2) for m in mags.values())
    hi = max(m.max() for m in mags.values())
    for a, (name, m) in zip(ax, mags.items()):
        im = a.imshow(m, aspect="auto", origin="lower", cmap="viridis", vmin=lo, vmax=hi,
                      extent=(-0.5, m.shape[1] - 0.5, -0.5, m.shape[0] - 0.5))
        a.set(title=name, xlabel="slot n"); a.grid(False)
    ax[0].set_ylabel("receive antenna")
    fig.colorbar(im, ax=ax.tolist(), label="|r|² [dBm]", shrink=0.9)
    fig.suptitle(f"echo of block 0 (noise {params.system.noise_power_dbm:g} dBm, "
                 f"clutter {params.clutter.total_power_dbm:g} dBm per antenna and slot)", y=1.03)
    return fig


def angle_doppler(views: dict, params, *, names=None, floor_db: float = -10.0):
    """Matched-filter SNR over angle x Doppler (:func:`rfstudy.sim.echo.angle_doppler_map`) of chosen
    echoes of ``rfstudy.study.studies.echo_views``; circles: the true targets (aliased Doppler)."""
    sy = params.system
    names = list(names or [k for k in views["echoes"] if views["boosted"] in k])
    fig, ax = plt.subplots(1, len(names), figsize=(6 * len(names), 3.8), squeeze=False)
    fs = 1.0 / sy.slot_duration_s
    f_true = (views["dopplers"] + fs / 2) % fs - fs / 2
    for a, name in zip(ax[0], names):
        th, f, snr = echo_map(views["echoes"][name], views["transmit"], params)
        db = 10 * np.log10(snr + 1e-30)
        im = a.pcolormesh(f, np.degrees(th), db, shading="auto", cmap="magma", vmin=floor_db, vmax=max(db.max(), floor_db + 1))
        a.plot(f_true, np.degrees(views["angles"]), "o", mfc="none", mec="c", ms=10, mew=1.5)
        a.set(title=name, xlabel="Doppler f [Hz] (aliased)", ylabel="angle θ [deg]"); a.grid(False)
        fig.colorbar(im, ax=a, label="matched-filter SNR [dB]")
    fig.tight_layout()
    return fig


def echo_map(R, X, params):
    """Angle-Doppler SNR map of one echo over the sector (see :func:`rfstudy.sim.echo.angle_doppler_map`)."""
    from rfstudy.sim.echo import angle_doppler_map
    return angle_doppler_map(R, X, noise_power=params.noise_power_w, slot_duration=params.system.slot_duration_s,
                             n_angles=121, sector=params.sector_half_width)


def link_budget(table: pd.DataFrame, params, *, offsets_db=(40.0,)):
    """Per-target SNR after coherent integration against distance (a ``link_budget_table``), next
    to the clutter-to-noise ratio; dashed: the same under extra reflectivity offsets. The legend
    sits below the axes, clear of the curves."""
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    d = table.distance_m
    ax.plot(d, table.snr_beam_db, color="C0", label="target, one beam (P_Tx/M_s), N N_r integration")
    ax.plot(d, table.snr_full_db, color="C0", ls=":", label="target, all of P_Tx on it")
    ax.plot(d, table.snr_sample_db, color="C7", label="target, per antenna and slot")
    for off in offsets_db:
        ax.plot(d, table.snr_beam_db + off, color="C2", ls="--", label=f"one beam, reflectivity offset {off:+g} dB")
    ax.plot(d, table.cnr_db, color="C3", label="clutter-to-noise, per antenna and slot")
    ax.plot(d, table.scr_sample_db, color="C3", ls="-.", label="target-to-clutter, per antenna and slot")
    ax.axhline(0, color="k", lw=0.8)
    ax.set(xlabel="distance d [m]", ylabel="ratio to noise σ_r² [dB]",
           title=f"link budget (offset {params.system.reflectivity_offset_db:+g} dB)")
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    fig.tight_layout()
    return fig

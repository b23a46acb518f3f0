"""Figures of notebooks 02 (VAE) and 03 (conditional DDPM). Each takes tidy tables or arrays and
returns a matplotlib Figure; the notebook saves it with :func:`rfstudy.plots.savefig`."""
from __future__ import annotations

import numpy as np
import pandas as pd
import matplotlib.pyplot as plt

DEG = 180.0 / np.pi


def echo_reconstructions(echo_tilde, recon, *, blocks=None):
    """Real channel of R~_l (top), of its VAE reconstruction D(mu(R~_l)) on the same colour scale
    (middle: how much of the echo it keeps) and of the reconstruction on its own scale (bottom:
    what it keeps, magnified by the factor in its title) for a few blocks; axis labels on the
    outer panels only."""
    echo_tilde, recon = np.asarray(echo_tilde), np.asarray(recon)
    blocks = list(range(min(3, len(echo_tilde)))) if blocks is None else list(blocks)
    fig, axes = plt.subplots(3, len(blocks), figsize=(3.0 * len(blocks) + 1.2, 7.4), squeeze=False,
                             sharex=True, sharey=True, layout="constrained")
    vmax = np.abs(echo_tilde[blocks, 0]).max()
    for j, b in enumerate(blocks):
        own = max(float(np.abs(recon[b, 0]).max()), 1e-30)
        rows = ((echo_tilde[b, 0], vmax, f"block {b}: echo"), (recon[b, 0], vmax, f"block {b}: reconstruction"),
                (recon[b, 0], own, f"reconstruction x{vmax / own:.3g}"))
        for i, (img, v, title) in enumerate(rows):
            ax = axes[i, j]
            im = ax.imshow(img, aspect="auto", cmap="RdBu_r", vmin=-v, vmax=v, origin="lower")
            ax.grid(False)
            ax.set_title(title, fontsize="small")
            if i == 2:
                ax.set_xlabel("slot n")
            if j == 0:
                ax.set_ylabel("rx antenna i")
            if i == 1 and j == len(blocks) - 1:
                fig.colorbar(im, ax=axes[:2, :], shrink=0.8, label=r"Re $\widetilde{R}$ (top two rows)")
    return fig


def elbo_curves(history: pd.DataFrame):
    """The ELBO and its two terms (log-likelihood, KL) over blocks, on the buffer and held out."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for (col, title), ax in zip((("elbo", "ELBO"), ("log_likelihood", r"$E_q[\log p(r|z)]$"),
                                 ("kl", r"$D_{KL}(q\,\|\,p)$")), axes):
        for name, grp in history.groupby("set"):
            ax.plot(grp["block"], grp[col], label=name, marker="." if name == "held-out" else None)
        ax.set_title(title)
        ax.set_xlabel("block l")
    axes[0].set_ylabel("nats per echo")
    axes[0].legend()
    fig.tight_layout()
    return fig


def latent_projection(latents: pd.DataFrame):
    """2-D PCA of the latents z_l (columns pc1, pc2) coloured by the beam set and by the angle
    of target 0 (column angle0_deg)."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for name, grp in latents.groupby("beams"):
        axes[0].scatter(grp["pc1"], grp["pc2"], s=10, label=name, alpha=0.8)
    axes[0].legend(title="beam set", fontsize="small")
    axes[0].set_title("latent z by beam set")
    sc = axes[1].scatter(latents["pc1"], latents["pc2"], c=latents["angle0_deg"], s=10, cmap="viridis")
    fig.colorbar(sc, ax=axes[1], label=r"$\theta_1$ [deg]")
    axes[1].set_title("latent z by the angle of target 1")
    for ax in axes:
        ax.set_xlabel("PC 1")
        ax.set_ylabel("PC 2")
    fig.tight_layout()
    return fig


def energy_vs_distance(table: pd.DataFrame):
    """The energy feature E_l (eq:echo_energy) against the target distance (columns distance_m,
    energy_db, offset_db, seed). Left: E_l, one colour per reflectivity offset. Right: what the
    offset adds, the rise of E_l from the lowest offset in the same scene and block (the clutter
    and noise are the same draws at every offset, so the rise is the target's share), on a
    logarithmic distance axis."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10.5, 3.8))
    for off, grp in table.groupby("offset_db"):
        ax0.scatter(grp["distance_m"], grp["energy_db"], s=10, alpha=0.6, label=f"offset {off:+.0f} dB")
    ax0.set_xlabel("target distance d [m]")
    ax0.set_ylabel(r"$E_l$ [dB]")
    ax0.set_title("the feature")
    ax0.legend(fontsize="small")
    offsets = sorted(table["offset_db"].unique())
    low = table[table["offset_db"] == offsets[0]]
    base = low.set_index(["seed", low.groupby("seed").cumcount()])["energy_db"]
    for j, off in enumerate(offsets[1:], start=1):
        hi = table[table["offset_db"] == off]
        rise = hi.set_index(["seed", hi.groupby("seed").cumcount()])["energy_db"] - base
        ax1.scatter(hi["distance_m"].to_numpy(), rise.to_numpy(), s=8, color=f"C{j}",
                    label=f"offset {off:+.0f} dB minus {offsets[0]:+.0f} dB")
    ax1.axhline(0.0, color="0.5", lw=0.8)
    from matplotlib.ticker import ScalarFormatter

    ax1.set_xscale("log")
    ax1.xaxis.set_major_formatter(ScalarFormatter())
    ax1.xaxis.set_minor_formatter(ScalarFormatter())
    ax1.tick_params(axis="x", which="minor", labelsize="x-small")
    ax1.set_xlabel("target distance d [m]")
    ax1.set_ylabel(r"rise of $E_l$ [dB]")
    ax1.set_title("what the target adds (same scene and noise)")
    if len(offsets) > 1:
        ax1.legend(fontsize="small")
    fig.tight_layout()
    return fig


def schedule_curves(schedule):
    r"""tau_t, alpha_bar_t and the posterior variance tilde tau_t of a :class:`Schedule`."""
    t = np.arange(1, schedule.n_steps + 1)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    axes[0].plot(t, schedule.tau.cpu().numpy(), label=r"$\tau_t$")
    axes[0].plot(t, schedule.posterior_variance.cpu().numpy(), "--", label=r"$\tilde\tau_t$")
    axes[0].set_yscale("log")
    axes[0].legend()
    axes[0].set_title("variance schedule")
    ab = schedule.alpha_bar.cpu().numpy()
    axes[1].plot(t, np.sqrt(ab), label=r"$\sqrt{\bar\alpha_t}$ (signal)")
    axes[1].plot(t, np.sqrt(1 - ab), label=r"$\sqrt{1-\bar\alpha_t}$ (noise)")
    axes[1].set_title(rf"$\bar\alpha_{{T_d}}$ = {ab[-1]:.3f}")
    axes[1].legend()
    for ax in axes:
        ax.set_xlabel("diffusion step t")
    fig.tight_layout()
    return fig


def training_loss(tables: dict[str, pd.DataFrame]):
    """L_simple (eq:ddpm_loss_cf) of the last epoch of each training block, one line per scenario."""
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for name, tab in tables.items():
        tr = tab[tab["phase"] == "training"]
        ax.plot(tr["block"], tr["train_loss"], label=name)
    ax.set_xlabel("training block l")
    ax.set_ylabel(r"$L_{\rm simple}$")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    return fig


def samples_vs_truth(samples: pd.DataFrame, truth: pd.DataFrame):
    """K sampled next-block angles and distances (dots) against the truth (crosses) on held-out
    blocks. ``samples``: block, target, angle_deg, distance_m (one row per sample and target);
    ``truth``: block, target, angle_deg, distance_m."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for (col, label), ax in zip((("angle_deg", r"$\theta$ [deg]"), ("distance_m", "d [m]")), axes):
        for q, grp in samples.groupby("target"):
            ax.scatter(grp["block"], grp[col], s=4, alpha=0.25, color=f"C{q % 10}")
            tq = truth[truth["target"] == q]
            ax.plot(tq["block"], tq[col], "x", color=f"C{q % 10}", ms=7, mew=2, label=f"target {q + 1}")
        ax.set_xlabel("held-out block l")
        ax.set_ylabel(label)
    handles, labels = axes[0].get_legend_handles_labels()          # one legend, off the data
    fig.legend(handles, labels, fontsize="small", loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    fig.suptitle("K samples of the next state (dots) and the true next state (crosses), per target", fontsize="medium")
    fig.tight_layout()
    return fig


def guidance_effect(sweep: pd.DataFrame, *, k_fixed: int, w_fixed: float):
    """Mean RSSE and sample spread against the guidance weight w (at K = ``k_fixed``) and against
    K (at w = ``w_fixed``), one line style per scenario (column scenario); the echo-free reference
    predictor is a dotted line."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharey="row")
    metrics = (("rsse_angle_deg", "spread_angle_deg", "angle [deg]"),
               ("rsse_distance_m", "spread_distance_m", "distance [m]"))
    for row, (err, spr, unit) in enumerate(metrics):
        for col, (xname, fixed, fval) in enumerate((("w", "K", k_fixed), ("K", "w", w_fixed))):
            ax = axes[row, col]
            for j, (scen, grp) in enumerate(sweep.groupby("scenario")):
                gen = grp[grp["w"].notna() & np.isclose(grp[fixed], fval)]
                m = gen.groupby(xname)[[err, spr]].mean()
                ax.plot(m.index, m[err], "-o", color=f"C{j}", label=f"{scen}: RSSE")
                ax.plot(m.index, m[spr], "--s", color=f"C{j}", label=f"{scen}: spread")
                ref = grp.loc[grp["w"].isna(), err].mean()
                ax.axhline(ref, color=f"C{j}", ls=":", label=f"{scen}: training mean state")
            ax.set_xlabel(xname if xname == "w" else "K (samples)")
            if xname == "K":
                ax.set_xscale("log", base=2)
            ax.set_title(f"{unit} vs {xname} ({fixed} = {fval:g})")
            ax.set_ylabel(unit)
    axes[0, 0].legend(fontsize="x-small")
    fig.tight_layout()
    return fig


def sampler_tradeoff(sweep: pd.DataFrame):
    """Few-step DDIM against the full sampler (``rfstudy.study.studies.sampler_sweep``): left, the error
    of the sample mean against the full sampler's (angle, and distance on a twin axis) versus the
    cost of a sampling call; right, the spread of the samples relative to the full sampler's and
    the RSSE against the truth, versus the number of steps S. One colour per scenario."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4))
    for j, (scen, grp) in enumerate(sweep.groupby("scenario")):
        m = grp.groupby(["sampler", "S"])[["seconds", "mean_err_angle_deg", "mean_err_distance_m",
                                            "spread_ratio_angle", "rsse_angle_deg"]].mean().reset_index()
        ddim, full = m[m["sampler"] == "ddim"].sort_values("S"), m[m["sampler"] == "ddpm"]
        ax0.plot(ddim["seconds"] * 1e3, ddim["mean_err_angle_deg"], "-o", color=f"C{j}", label=f"{scen}: DDIM")
        for i, (_, r) in enumerate(ddim.iterrows()):      # alternate above / below: neighbours may coincide
            ax0.annotate(f"S={int(r['S'])}", (r["seconds"] * 1e3, r["mean_err_angle_deg"]), fontsize="x-small",
                         xytext=(3, 4 if i % 2 == 0 else -10), textcoords="offset points")
        ax0.axvline(float(full["seconds"].iloc[0]) * 1e3, color=f"C{j}", ls=":",
                    label=f"{scen}: full sampler (T_d = {int(full['S'].iloc[0])})")
        ax1.plot(ddim["S"], ddim["spread_ratio_angle"], "-o", color=f"C{j}", label=f"{scen}: spread / full")
        ax1.plot(ddim["S"], ddim["rsse_angle_deg"] / float(full["rsse_angle_deg"].iloc[0]), "--s", color=f"C{j}",
                 label=f"{scen}: RSSE / full")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    ax0.set_xlabel("time per sampling call [ms]")
    ax0.set_ylabel("sample-mean angle error\nvs the full sampler [deg]")
    ax0.set_title("accuracy against cost")
    ax1.axhline(1.0, color="0.5", lw=0.8)
    ax1.set_xscale("log")
    steps = sorted(int(x) for x in sweep.loc[sweep["sampler"] == "ddim", "S"].unique())
    ax1.set_xticks(steps)
    ax1.set_xlabel("DDIM steps S")
    ax1.set_ylabel("ratio to the full sampler (angle)")
    ax1.set_title("spread and RSSE relative to the full sampler")
    ax1.xaxis.set_major_formatter(ScalarFormatter())   # plain numbers on the log axis, no overprinted minor labels
    ax1.xaxis.set_minor_formatter(NullFormatter())
    for ax in (ax0, ax1):
        ax.legend(fontsize="x-small", loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
    fig.tight_layout()
    return fig

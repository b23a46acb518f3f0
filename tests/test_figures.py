"""Figures read as a reviewer expects: each score on its own axis with its unit, one display name
per method, titles in words (rfstudy.plots)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import rfstudy.plots as plots
from rfstudy.plots import beyond as figs


def bands(methods, seeds=5):
    rng = np.random.default_rng(0)
    rows = {}
    for m in methods:
        a, g = rng.uniform(1, 20), rng.uniform(5, 20)
        rows[m] = {"rsse_angle_deg_assign": a, "rsse_angle_deg_assign_ci95": a / 3, "gospa": g, "gospa_ci95": g / 4,
                   "n_seeds": seeds}
    return pd.DataFrame.from_dict(rows, orient="index")


def test_describe_says_overrides_in_words():
    assert plots.describe("{system.reflectivity_offset_db: 100.0}") == "reflectivity offset +100 dB"
    assert plots.describe({"system.reflectivity_offset_db": 100.0, "clutter.total_power_dbm": -200.0}) == \
        "reflectivity offset +100 dB, no clutter"
    assert plots.describe({"clutter.total_power_dbm": -55}) == "clutter -55 dBm"
    assert plots.describe({"ddpm.n_steps": 10}) == "ddpm.n_steps = 10"
    assert plots.describe("") == plots.describe({}) == "the profile's parameters"


def test_regimes_has_one_axis_per_score_and_the_display_names():
    import matplotlib.pyplot as plt

    s = bands(["grid", "train-mean", "persistence", "cv", "esprit", "ddpm_plus"])
    fig = figs.regimes({"(a) loud": s, "(b) clutter": bands(["grid", "esprit", "ddpm_plus"], seeds=1)})
    try:
        axes = np.array(fig.axes).reshape(2, 2)
        assert axes[0, 0].get_ylabel() == "angle RSSE [deg], log" and axes[1, 0].get_ylabel() == figs.GOSPA_LABEL
        assert "deg" not in axes[1, 0].get_ylabel().replace("loss in deg", "")     # GOSPA is not an angle
        names = [t.get_text() for t in axes[1, 0].get_xticklabels()]
        assert names == ["grid", "train-mean", "persistence", "gated CV", "ESPRIT", "DDPM+"]
        assert axes[0, 0].get_title() == "(a) loud (5 seeds; bars)" and axes[0, 1].get_title().startswith("(b) clutter (1 seed")
        assert all(ax.get_yscale() == "log" for ax in axes[0]) and all(ax.get_ylim()[0] == 0 for ax in axes[1])
        grey = [ln for ln in axes[0, 0].lines if ln.get_color() == "0.55"]
        assert len(grey) >= 3                             # the references in grey, the trackers in blue
    finally:
        plt.close(fig)


def test_two_or_three_seeds_are_drawn_each_not_as_a_t_interval():
    """With fewer than FEW_SEEDS seeds the t interval (12.7 standard errors over two seeds) gives
    way to the seeds themselves, in every figure with a spread over seeds."""
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    from rfstudy.plots import evaluation as ev
    from rfstudy.study import runner

    rng = np.random.default_rng(5)

    def table(n_seeds):
        return pd.DataFrame([dict(method=m, seed=s, block=b, Q=q, phase="training" if b < 3 else "inference",
                                  rsse_angle_deg=rng.uniform(1, 10), rsse_distance_m=rng.uniform(1, 5),
                                  gospa=rng.uniform(5, 20), rsse_angle_deg_assign=rng.uniform(1, 10))
                             for m in ("ddpm", "kf", "esprit") for s in range(n_seeds) for b in range(6) for q in (3, 9)])

    assert ev.spread_words(2) == "thin lines: each of the 2 seeds"
    assert ev.spread_words(5) == "band: 95 % Student t over 5 seeds" and ev.spread_words(1) == "one seed"
    for n, few in ((2, True), (3, True), (ev.FEW_SEEDS, False)):
        t = table(n)
        t9 = t[t["Q"] == 9]
        fig = ev.over_blocks(t9, n_train=3, title="Q = 9")
        try:
            bands_drawn = any(isinstance(c, PolyCollection) for c in fig.axes[0].collections)
            assert bands_drawn is not few
            assert len(fig.axes[0].lines) == 3 + 1 + (n if few else 0)   # the method, the others, L_train, each seed
            assert ("each of the" in fig._suptitle.get_text()) is few
        finally:
            plt.close(fig)
        s = runner.summarise(t)
        fig = ev.versus_q(s, table=t, title="Fig. 3")
        try:
            ax = fig.axes[0]
            assert (len(ax.containers) == 0) is few      # no error bars with few seeds: the seeds as dots
            dots = [ln for ln in ax.lines if ln.get_linestyle() == "None" and ln.get_marker() == "."]
            assert len(dots) == (3 if few else 0) and all(len(d.get_xdata()) == 2 * n for d in dots)
        finally:
            plt.close(fig)
        sb = pd.DataFrame(s[s["Q"] == 9].set_index("method"))
        sb["rsse_angle_deg_assign"], sb["rsse_angle_deg_assign_ci95"] = 1.0, 0.5
        fig = figs.regimes({"(b)": sb}, tables={"(b)": t9})
        try:
            assert ("dots" in fig.axes[0].get_title()) is few
        finally:
            plt.close(fig)
        from rfstudy.plots import regimes as rg
        from rfstudy.study import sweep

        blocks = pd.DataFrame([dict(offset_db=o, clutter_dbm=-55.0, method=m, seed=sd, phase="inference",
                                    rsse_angle_deg_assign=rng.uniform(1, 10), rsse_distance_m_assign=rng.uniform(1, 5),
                                    gospa=rng.uniform(5, 20))
                               for o in (0.0, 100.0) for m in ("esprit", "grid") for sd in range(n) for _ in range(3)])
        fig = rg.regime_map(sweep.summarise(blocks), clutter_labels={-55.0: "-55 dBm"}, seeds=sweep.per_seed(blocks))
        try:
            assert ("each of the" in fig._suptitle.get_text()) is few
            assert any(isinstance(c, PolyCollection) for c in fig.axes[0].collections) is not few
        finally:
            plt.close(fig)


@pytest.mark.parametrize("method", ["ddpm_plus", "cnn_plus", "esprit", "stonesoup_gnn"])
def test_one_display_name_per_method(method):
    assert figs.label(method) == plots.METHOD_LABELS[method]
    assert figs.label("+ guidance w = 1") == "+ guidance w = 1"


def test_beam_policies_are_points_with_t_intervals_over_the_seeds():
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from rfstudy.estimators.metrics import band95
    from rfstudy.plots import beams

    rng = np.random.default_rng(1)
    t = pd.DataFrame([dict(method=m, policy=p, seed=s, phase=ph, beam_hit_rate=rng.uniform(), illumination_db=rng.normal(-12),
                           target_echo_dbm=rng.normal(-150), rsse_angle_deg=rng.uniform(1, 9), rsse_distance_m=rng.uniform(1, 9))
                      for m in ("ddpm", "kf") for p in ("predicted", "fixed") for s in (0, 1, 2) for ph in ("training", "inference")
                      for _ in range(4)])
    s = beams.policy_summary(t)
    inf = t[t["phase"] == "inference"]
    pooled = inf.groupby(["method", "policy"])["rsse_angle_deg"].mean().to_numpy()
    np.testing.assert_array_equal(s["rsse_angle_deg"].to_numpy(), pooled)          # the means as before
    per_seed = inf[(inf.method == "kf") & (inf.policy == "fixed")].groupby("seed")["rsse_angle_deg"].mean()
    row = s[(s.method == "kf") & (s.policy == "fixed")].iloc[0]
    assert np.isclose(row["rsse_angle_deg_ci95"], band95(per_seed.std(ddof=1), 3)) and row["n_seeds"] == 3
    fig = beams.policy_comparison(s)
    try:
        assert not [p for ax in fig.axes for p in ax.patches if isinstance(p, Rectangle)]   # no bars
        assert fig.axes[0].get_ylim()[0] == 0
    finally:
        plt.close(fig)


def test_detection_is_small_multiples_with_a_three_entry_legend():
    import matplotlib.pyplot as plt

    from rfstudy.plots import regimes as rg

    rows = [dict(clutter_dbm=c, method=m, lit=lit, snr_db=x, p=0.5, n=8, band=0.1, chance=0.1)
            for c in (-200.0, -55.0) for m in ("music", "esprit", "ddpm_plus") for lit in (True, False) for x in (0.0, 20.0)]
    fig = rg.detection_vs_snr(pd.DataFrame(rows), clutter_labels={-200.0: "none", -55.0: "-55 dBm"}, tol_deg=2.0)
    try:
        assert len(fig.axes) == 6
        assert [t.get_text() for t in fig.legends[0].get_texts()] == ["lit targets", "unlit targets", "chance (random angles)"]
        assert [ax.get_title() for ax in fig.axes[:3]] == ["MUSIC", "ESPRIT", "DDPM+"]
    finally:
        plt.close(fig)


def test_vae_reconstructions_show_the_reconstruction_on_its_own_scale_too():
    import matplotlib.pyplot as plt

    from rfstudy.plots import models

    rng = np.random.default_rng(0)
    e, r = rng.normal(size=(3, 2, 4, 5)), 0.01 * rng.normal(size=(3, 2, 4, 5))
    fig = models.echo_reconstructions(e, r, blocks=[0, 2])
    try:
        images = [ax for ax in fig.axes if ax.images]
        assert len(images) == 6
        titles = [ax.get_title() for ax in images]
        assert titles[:2] == ["block 0: echo", "block 2: echo"] and titles[4].startswith("reconstruction x")
        own = images[4].images[0].get_clim()[1]
        assert np.isclose(own, np.abs(r[0, 0]).max()) and images[2].images[0].get_clim()[1] > 10 * own
    finally:
        plt.close(fig)


def test_energy_figure_shows_the_rise_in_the_same_scene():
    import matplotlib.pyplot as plt

    from rfstudy.plots import models

    rows = [dict(offset_db=o, seed=s, distance_m=10.0 + 10 * s + 0.1 * k, energy_db=-90.0 + s + (3.0 - s if o else 0.0))
            for o in (0.0, 100.0) for s in (0, 1, 2) for k in range(4)]
    fig = models.energy_vs_distance(pd.DataFrame(rows))
    try:
        rise = fig.axes[1].collections[0].get_offsets()
        np.testing.assert_allclose(np.asarray(rise)[:, 1], np.repeat([3.0, 2.0, 1.0], 4))
        assert fig.axes[1].get_xscale() == "log"
    finally:
        plt.close(fig)


def test_rsse_over_blocks_is_small_multiples_by_default():
    import matplotlib.pyplot as plt

    from rfstudy.plots import evaluation as ev

    rng = np.random.default_rng(2)
    t = pd.DataFrame([dict(method=m, seed=s, block=b, rsse_angle_deg=rng.uniform(1, 10), rsse_distance_m=rng.uniform(1, 5))
                      for m in ("ddpm", "kf", "music") for s in (0, 1) for b in range(6)])
    fig = ev.over_blocks(t, n_train=3, title="Q = 3")
    try:
        assert len(fig.axes) == 6 and [ax.get_title() for ax in fig.axes[:3]] == ["C-DDPM", "KF", "MUSIC"]
        assert len(fig.axes[0].lines) == 3 + 1 + 2      # the method, the two others in grey, L_train, each seed
    finally:
        plt.close(fig)
    fig = ev.over_blocks(t, n_train=3, layout="overlay")
    try:
        assert len(fig.axes) == 2
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="layout"):
        ev.over_blocks(t, n_train=3, layout="grid")


def test_gospa_is_small_multiples_next_to_the_mean_against_q_with_the_regime_in_words():
    import matplotlib.pyplot as plt

    from rfstudy.core.params import load
    from rfstudy.plots import evaluation as ev

    rng = np.random.default_rng(3)
    methods = ("ddpm", "cnn", "kf", "music", "esprit", "stonesoup_gnn")
    t = pd.DataFrame([dict(method=m, seed=s, block=b, Q=q, phase="inference", gospa=rng.uniform(5, 20))
                      for m in methods for s in (0, 1) for b in range(6) for q in (3, 9)])
    summary = pd.DataFrame([dict(method=m, Q=q, gospa=rng.uniform(5, 20), gospa_ci95=1.0) for m in methods for q in (3, 9)])
    P = load("ci")
    assert plots.regime(P) == "reflectivity offset +0 dB, clutter -55 dBm"
    assert plots.regime(P.with_overrides(**{"clutter.total_power_dbm": -200.0})).endswith("no clutter")
    fig = ev.gospa_panels(t, summary, n_q=9, n_train=3, title=f"GOSPA, {plots.regime(P)}, seeds [0, 1]")
    try:
        assert len(fig.axes) == len(methods) + 1          # a panel per method, then GOSPA against Q
        assert [ax.get_title() for ax in fig.axes[:2]] == ["C-DDPM", "CNN"]
        assert len(fig.axes[0].lines) == len(methods) + 1 + 2  # the method, the others in grey, L_train, each seed
        against_q = fig.axes[-1]
        assert against_q.get_xlabel() == "number of targets Q" and len(against_q.get_legend().get_texts()) == len(methods)
        assert "clutter -55 dBm, seeds [0, 1]" in fig._suptitle.get_text()
    finally:
        plt.close(fig)
    summary["rsse_angle_deg"], summary["rsse_angle_deg_ci95"] = summary["gospa"], 1.0
    summary["rsse_distance_m"], summary["rsse_distance_m_ci95"] = summary["gospa"], 1.0
    fig = ev.versus_q(summary, title="t")
    try:                                                   # Fig. 3: one legend, off the data
        assert all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1
    finally:
        plt.close(fig)


def test_beam_figures_have_one_legend_above_the_panels_and_a_title_in_words():
    import matplotlib.pyplot as plt

    from rfstudy.plots import beams

    rng = np.random.default_rng(4)
    rows = [dict(method=m, policy=pol, seed=0, block=b, target_echo_dbm=rng.uniform(-160, -150),
                 beam_hit_rate=rng.uniform(0, 1), true_angles_deg="-10.0,20.0", next_beams="1,3")
            for m in ("ddpm", "kf") for pol in ("predicted", "oracle") for b in range(8)]
    t = pd.DataFrame(rows)
    figs_ = [beams.beams_over_time(t[t.policy == "predicted"], methods=["ddpm", "kf"], n_codebook=8, n_train=4, seed=0,
                                   title="Q = 2, seed 0: beams"),
             beams.echo_energy(t[t.method == "ddpm"], by="policy", n_train=4, window=2, title="C-DDPM under each beam policy")]
    try:
        for fig in figs_:
            assert all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1
            assert fig._suptitle is not None and "ddpm" not in fig._suptitle.get_text()
        assert [ax.get_title() for ax in figs_[0].axes] == ["C-DDPM", "KF"]
    finally:
        for fig in figs_:
            plt.close(fig)

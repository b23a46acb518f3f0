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
        assert axes[0, 0].get_ylabel() == "angle RSSE [deg]" and axes[1, 0].get_ylabel() == figs.GOSPA_LABEL
        assert "deg" not in axes[1, 0].get_ylabel().replace("loss in deg", "")     # GOSPA is not an angle
        names = [t.get_text() for t in axes[1, 0].get_xticklabels()]
        assert names == ["grid", "train-mean", "persistence", "gated CV", "ESPRIT", "DDPM+"]
        assert axes[0, 0].get_title() == "(a) loud (5 seeds)" and axes[0, 1].get_title() == "(b) clutter (1 seed)"
        assert all(ax.get_ylim()[0] == 0 for ax in axes.ravel())
    finally:
        plt.close(fig)


@pytest.mark.parametrize("method", ["ddpm_plus", "cnn_plus", "esprit", "stonesoup_gnn"])
def test_one_display_name_per_method(method):
    assert figs.label(method) == plots.METHOD_LABELS[method]
    assert figs.label("+ guidance w = 1") == "+ guidance w = 1"

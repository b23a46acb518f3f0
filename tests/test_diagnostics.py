"""rfstudy.study.diagnostics on a tiny closed-loop table (ci profile, MUSIC only)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rfstudy.study import diagnostics, runner

from rfstudy.core import params


@pytest.fixture(scope="module")
def music_table():
    P = params.load("ci", **{"system.n_blocks": 10, "system.n_train_blocks": 5,
                             "system.reflectivity_offset_db": 100.0})
    return P, runner.ClosedLoop(P, "music", 3, 0).run()


def test_reference_predictors(music_table):
    P, t = music_table
    refs = diagnostics.reference_predictors(t, P)
    assert set(refs["method"]) == set(diagnostics.REFERENCES) | set(diagnostics.TRACKING_REFERENCES)
    n_runs = t.groupby(["Q", "seed"]).ngroups
    assert len(refs) == 2 * len(t) + (len(t) - n_runs) + (len(t) - 2 * n_runs)   # persistence from l = 1, truth_cv from 2
    tm = refs[refs["method"] == "train-mean"]
    # train-mean is scored by index, grid by assignment; assignment never exceeds the index score
    assert np.allclose(tm["rsse_angle_deg"], tm["rsse_angle_deg_index"])
    assert (tm["rsse_angle_deg_assign"] <= tm["rsse_angle_deg_index"] + 1e-9).all()
    grid = refs[refs["method"] == "grid"]
    assert np.allclose(grid["rsse_angle_deg"], grid["rsse_angle_deg_assign"])
    s = runner.summarise(pd.concat([t, refs], ignore_index=True))
    assert set(s["method"]) == {"music", "train-mean", "grid", "persistence", "truth_cv"}


def test_reference_train_mean_is_exact_on_a_static_truth(music_table):
    P, t = music_table
    t = t.copy()
    t["true_angles_deg"] = "10.0,20.0,30.0"
    t["true_distances_m"] = "15.0,25.0,35.0"
    refs = diagnostics.reference_predictors(t, P)
    assert np.allclose(refs.loc[refs["method"] == "train-mean", "rsse_angle_deg"], 0.0)
    assert np.allclose(refs.loc[refs["method"] == "train-mean", "rsse_distance_m"], 0.0)


def test_detection_by_illumination(music_table):
    P, t = music_table
    d = diagnostics.detection_by_illumination(t, P, phase="all")
    assert list(d.columns) == ["illuminated", "distance_bin", "share", "found_rate", "n"]
    per_bin = d[d["distance_bin"] != "all"]
    assert per_bin["n"].sum() == (len(t) - 1) * 3
    assert np.isclose(per_bin["share"].sum(), 1.0)
    assert d["found_rate"].between(0, 1).all()
    chance = d[d["illuminated"] == "chance"]["found_rate"].item()
    assert np.isclose(chance, 1 - (1 - 4.0 / 120.0) ** 3)
    with pytest.raises(ValueError):
        diagnostics.detection_by_illumination(t, P, method="kf")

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


def _tracker_table(errors_deg, truth_deg=(-20.0, 0.0, 20.0)):
    """A table of one method and seed whose block l estimates are the truth plus ``errors_deg[l]``,
    listed in reverse order (the pairing on angle must not care)."""
    rows = []
    for l, e in enumerate(errors_deg):
        est = (np.asarray(truth_deg) + np.asarray(e))[::-1]
        rows.append({"method": "m", "Q": 3, "seed": 0, "block": l, "phase": "inference",
                     "true_angles_deg": ",".join(map(repr, truth_deg)),
                     "est_angles_deg": ",".join(repr(float(v)) for v in est)})
    return pd.DataFrame(rows)


def test_lost_targets_splits_the_lost_from_the_steady_state():
    errs = [(0.1, -0.1, 0.1)] * 9 + [(0.1, 9.0, -0.1)]        # one target lost in one block of ten
    r = diagnostics.lost_targets(_tracker_table(errs)).iloc[0]
    assert r["lost"] == pytest.approx(1 / 30)
    assert r["kept_rms_deg"] == pytest.approx(0.1)
    assert r["blocks_above"] == pytest.approx(0.1)
    rsse = np.sqrt([0.03] * 9 + [81.02])
    assert r["rsse_angle_deg_assign"] == pytest.approx(rsse.mean())
    assert r["share_of_mean_square"] == pytest.approx(81.02 / (81.02 + 9 * 0.03))
    quiet = diagnostics.lost_targets(_tracker_table(errs[:9])).iloc[0]
    assert quiet["lost"] == 0 and quiet["blocks_above"] == 0 and quiet["share_of_mean_square"] == 0


def test_lost_targets_agrees_with_the_study_table(music_table):
    P, t = music_table
    per_seed = diagnostics.lost_targets(t)
    inf = t[t["phase"] == "inference"]
    assert per_seed["rsse_angle_deg_assign"].iloc[0] == pytest.approx(inf["rsse_angle_deg_assign"].mean(), rel=1e-9)
    s = diagnostics.lost_summary(pd.concat([per_seed, per_seed.assign(seed=1, lost=per_seed["lost"] + 0.1)]))
    assert s["n_seeds"].iloc[0] == 2 and s["lost"].iloc[0] == pytest.approx(per_seed["lost"].iloc[0] + 0.05)
    assert s["lost_ci95"].iloc[0] == pytest.approx(12.706 * np.std([0.0, 0.1], ddof=1) / np.sqrt(2), rel=1e-3)

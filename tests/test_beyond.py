"""rfstudy.study.beyond: the paired differences of notebook 07 and what the seeds resolve."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from rfstudy.study import beyond


def _table(values: dict[str, list[float]]) -> pd.DataFrame:
    """Two inference blocks per seed whose mean is the given per-seed value, plus a training block
    that must not count."""
    rows = []
    for method, per_seed in values.items():
        for seed, v in enumerate(per_seed):
            rows += [{"method": method, "seed": seed, "phase": "inference", "rsse_angle_deg_assign": v + d, "gospa": v}
                     for d in (-0.5, 0.5)]
            rows.append({"method": method, "seed": seed, "phase": "training", "rsse_angle_deg_assign": 1e3, "gospa": 1e3})
    return pd.DataFrame(rows)


def test_paired_is_the_student_t_interval_of_the_per_seed_differences_and_resolved_reads_its_sides():
    m = [1.0, 2.0, 1.5, 1.2, 0.9]
    t = _table({"ddpm_plus": m,
                "esprit": [x + 3.0 + 0.1 * i for i, x in enumerate(m)],          # clearly above ddpm_plus
                "cv": [x + (0.5 if i % 2 else -0.5) for i, x in enumerate(m)],    # either side: not resolved
                "persistence": [x - 2.0 - 0.1 * i for i, x in enumerate(m)]})     # clearly below
    p = beyond.paired(t, against=("esprit", "cv", "persistence"))
    d = np.array(m) - np.array([x + 3.0 + 0.1 * i for i, x in enumerate(m)])
    half = stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d))
    row = p.loc[("esprit", "rsse_angle_deg_assign")]
    assert row["mean"] == pytest.approx(d.mean()) and row["band95"] == pytest.approx(half)
    assert row["seeds_better"] == 5 and row["seeds"] == 5
    r = beyond.resolved(p)
    assert r["rsse_angle_deg_assign"] == {"below": ["esprit"], "unresolved": ["cv"], "above": ["persistence"]}
    assert r["gospa"] == r["rsse_angle_deg_assign"]


def test_one_seed_resolves_nothing():
    p = beyond.paired(_table({"ddpm_plus": [1.0], "esprit": [5.0]}), against=("esprit",))
    assert beyond.resolved(p)["gospa"] == {"below": [], "unresolved": ["esprit"], "above": []}


def test_point_paired_pairs_the_median_with_the_same_runs_mean_and_each_with_the_regressor():
    """beyond.point_paired: ddpm_plus's rows carry the same blocks' scores of the K-sample mean
    (``*_sample_mean``); the table pairs the point with them and each with cnn_plus, by seed."""
    from rfstudy.study.closed_loop import SAMPLE_MEAN_SCORES

    med, mean, cnn = [1.0, 2.0, 1.5, 1.2, 0.9], [1.3, 2.2, 1.9, 1.3, 1.2], [1.4, 2.5, 1.8, 1.6, 1.3]
    t = _table({"ddpm_plus": med, "cnn_plus": cnn})
    shift = dict(zip(range(5), np.subtract(mean, med)))
    for k in SAMPLE_MEAN_SCORES:
        t[f"{k}_sample_mean"] = np.nan
    on = t["method"] == "ddpm_plus"
    for k in ("rsse_angle_deg_assign", "gospa"):
        t.loc[on, f"{k}_sample_mean"] = t.loc[on, k] + t.loc[on, "seed"].map(shift)
    p = beyond.point_paired(t)
    assert list(p.index.get_level_values("comparison").unique()) == ["point_vs_sample_mean", "point_vs_cnn_plus",
                                                                     "sample_mean_vs_cnn_plus"]
    for comparison, d in (("point_vs_sample_mean", np.subtract(med, mean)), ("point_vs_cnn_plus", np.subtract(med, cnn)),
                          ("sample_mean_vs_cnn_plus", np.subtract(mean, cnn))):
        row = p.loc[(comparison, "gospa")]
        assert row["mean"] == pytest.approx(d.mean()) and row["seeds_better"] == (d < 0).sum()
    with pytest.raises(ValueError, match="sample_mean"):
        beyond.point_paired(_table({"ddpm_plus": med, "cnn_plus": cnn}))    # a run whose point is the mean

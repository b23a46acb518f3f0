"""rfstudy.study.notebooks.record_summary and the bit-identity comparison (python -m rfstudy.bench compare)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd

from rfstudy.bench import compare
from rfstudy.study.notebooks import read_summary, record_summary


def test_record_summary_writes_json_atomically(tmp_path):
    path = record_summary(tmp_path, "01_system_model", {"a": np.float64(1.5), "b": 2, "c": float("nan")})
    assert path == tmp_path / "tables" / "01_system_model.summary.json"
    assert json.loads(path.read_text()) == {"a": 1.5, "b": 2.0, "c": None}
    assert read_summary(tmp_path, "01_system_model")["a"] == 1.5
    assert not list((tmp_path / "tables").glob(".*tmp"))


def test_compare_finds_a_changed_value_but_not_a_changed_time(tmp_path):
    a, b = tmp_path / "a" / "tables", tmp_path / "b" / "tables"
    a.mkdir(parents=True)
    b.mkdir(parents=True)
    t = pd.DataFrame({"x": [1.0, np.nan, 3.0], "s": ["p", "q", "r"], "time_s": [0.1, 0.2, 0.3]})
    t.to_parquet(a / "t.parquet", index=False)
    t.assign(time_s=[9.0, 9.0, 9.0]).to_parquet(b / "t.parquet", index=False)
    t.to_csv(a / "u.csv", index=False)
    t.assign(x=[1.0, np.nan, 3.0000000000000004]).to_csv(b / "u.csv", index=False)
    res = compare.compare_dirs(tmp_path / "a", tmp_path / "b")
    assert res["t.parquet"] == [] and res["u.csv"] and "'x'" in res["u.csv"][0]
    assert compare.main([str(tmp_path / "a"), str(tmp_path / "b"), "--tables", "t"]) == 0
    assert compare.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 1

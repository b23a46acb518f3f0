"""``rfstudy compare`` (rfstudy.study.compare): labelled configurations on the same scenes, paired
by seed with the echo-free references; the real closed loop on the ci profile."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rfstudy import cli
from rfstudy.core.params import load, parse_overrides
from rfstudy.estimators.metrics import band95
from rfstudy.study import compare
from rfstudy.study.closed_loop import ClosedLoop

P = load("ci", **{"system.reflectivity_offset_db": 100.0, "system.n_blocks": 16, "system.n_train_blocks": 8})


@pytest.fixture(scope="module")
def table():
    configs = {"music": ("music", {}), "mc": ("music_clutter", {}),
               "gnn": ("stonesoup_gnn", {"stonesoup.detector": "music"})}
    return compare.run_configs(P, configs, [0, 1])


def test_each_configuration_is_its_closed_loop_and_the_references_share_the_scenes(table):
    assert sorted(table["label"].unique()) == ["gnn", "grid", "mc", "music", "train-mean"]
    assert (table.groupby("label").size() == 2).all()
    run = ClosedLoop(P.with_overrides(**{"stonesoup.detector": "music"}), "stonesoup_gnn", P.scene.n_targets, 1).run()
    direct = run[run["phase"] == "inference"]["gospa"].mean()
    got = table[(table["label"] == "gnn") & (table["seed"] == 1)]["gospa"].item()
    assert got == direct


def test_the_summary_pairs_by_seed_with_the_student_t_interval(table):
    s = compare.summarise(table, against=("grid", "music"))
    wide = table.pivot_table(index="seed", columns="label", values="rsse_angle_deg_assign")
    d = wide["mc"] - wide["grid"]
    half = float(band95(d.std(ddof=1), 2))                             # t = 12.7 at one degree of freedom
    assert s.loc["mc", "minus_grid"] == pytest.approx(d.mean())
    assert s.loc["mc", "minus_grid_lo"] == pytest.approx(d.mean() - half)
    assert s.loc["mc", "minus_grid_better"] == int((d < 0).sum())
    assert np.isnan(s.loc["music"].get("minus_music", np.nan))          # never against itself
    md = compare.markdown(s, against=("grid", "music"))
    assert md.count("\n") == len(s) + 1 and "`mc`" in md


def test_a_configuration_that_changes_the_scenes_is_refused():
    with pytest.raises(ValueError, match="changes the scenes"):
        compare.run_configs(P, {"a": ("esprit", {}), "b": ("esprit", {"scene.acceleration_std_mps2": 3.0})}, [0])


@pytest.mark.parametrize("spec, message", [("x", "expected LABEL=METHOD"), ("=music", "expected LABEL=METHOD")])
def test_config_specs(spec, message):
    with pytest.raises(ValueError, match=message):
        compare.parse_config(spec, parse_overrides)
    assert compare.parse_config("a=cv:{cv.gate_deg: 2.0}", parse_overrides) == ("a", ("cv", {"cv.gate_deg": 2.0}))
    assert compare.seed_list("0,3-5") == [0, 3, 4, 5]


@pytest.mark.parametrize("args, message", [
    (["--config", "x=nope"], "--config x: unknown method"),
    (["--config", "x=music:{doa.nope: 1}"], "--config x:"),
    (["--config", "x=music", "--seeds", "5-3"], "no seed"),
    ([], "at least one configuration")])
def test_the_command_names_what_is_wrong_in_one_line(args, message, capsys):
    assert cli.main(["compare", "--profile", "ci", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def test_the_command_prints_the_paired_table_and_writes_the_seeds(tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert cli.main(["compare", "--profile", "ci", "--set", "system.n_blocks=12", "--set", "system.n_train_blocks=6",
                     "--seeds", "0-1", "--config", "e=esprit", "--write", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| `e` |" in text and "− grid" in text
    t = pd.read_csv(out)
    assert sorted(t["label"].unique()) == ["e", "grid", "train-mean"] and sorted(t["seed"].unique()) == [0, 1]

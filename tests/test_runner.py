"""The closed loop of Algorithm 1 (rfstudy.study.runner) with the real trackers on the ci profile."""
import io
import json

import numpy as np
import pandas as pd
import pytest
import torch

from rfstudy.core import params as P
from rfstudy.estimators.beams import BeamSelector
from rfstudy.sim.echo import equal_powers, probing_symbols, transmit
from rfstudy.study.runner import ClosedLoop, load_study, parse_list, run_study, summarise
from rfstudy.sim.scene import Scene, initial_beams
from rfstudy.core.seeds import block_generators

METRICS = ["rsse_angle_deg", "rsse_distance_m", "rsse_angle_deg_index", "rsse_distance_m_index",
           "rsse_angle_deg_assign", "rsse_distance_m_assign", "gospa", "gospa_loc", "gospa_missed",
           "gospa_false", "beam_hit_rate", "illumination_db", "echo_dbm", "target_echo_dbm", "time_s"]


@pytest.fixture(scope="module")
def ci():
    return P.load("ci")


@pytest.fixture(scope="module")
def study(ci, tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    return out, run_study(ci, out=out, progress=False)


def _deterministic(df):
    return df[[c for c in df.columns if not c.startswith("time_")]].reset_index(drop=True)


def test_study_table_has_every_method_both_phases_finite_metrics(ci, study):
    out, df = study
    L, L_train = ci.system.n_blocks, ci.system.n_train_blocks
    assert set(df["method"]) == set(ci.run.methods)
    n_q = len({*ci.scene.q_values, ci.scene.n_targets})
    for method, t in df.groupby("method"):
        assert len(t) == L * n_q * len(ci.seeds)
        counts = t["phase"].astype(str).value_counts()
        assert counts["training"] == L_train * n_q * len(ci.seeds)
        assert counts["inference"] == (L - L_train) * n_q * len(ci.seeds)
        assert np.isfinite(t[METRICS].to_numpy(float)).all(), method
    assert (df["rsse_angle_deg"] >= 0).all() and (df["gospa"] >= 0).all()
    # the method's own RSSE: by index for identity keepers, by assignment for set estimators
    for m, col in (("kf", "rsse_angle_deg_index"), ("music", "rsse_angle_deg_assign"),
                   ("esprit", "rsse_angle_deg_assign")):
        t = df[df["method"] == m]
        np.testing.assert_array_equal(t["rsse_angle_deg"], t[col])
    # assignment can only lower the sum of per-target losses, so for identity keepers it rarely
    # raises the angle RSSE by much; it never produces a larger joint loss (checked via GOSPA>=0 above)
    # the table and its metadata are on disk
    back, meta = load_study(out)
    pd.testing.assert_frame_equal(_deterministic(back), _deterministic(df), check_exact=True)
    assert meta["profile"] == "ci" and meta["params_digest"] == ci.digest()
    assert meta["seeds"] == list(ci.seeds) and "numpy" in json.dumps(meta["versions"])
    assert "git_commit" in meta and len(meta["runs"]) == len(ci.run.methods) * n_q * len(ci.seeds)


def test_common_random_numbers(study):
    _, df = study
    ref = None
    for m, t in df.groupby("method"):
        t = t.sort_values(["Q", "seed", "block"])
        truth = t[["true_angles_deg", "true_distances_m"]].to_numpy()
        if ref is None:
            ref = truth
        # the same trajectories, to the last bit, for every method
        assert (truth == ref).all(), m
    # same beams => same echo: echoes differ only through the beams (same clutter, noise, symbols)
    key = ["Q", "seed", "block", "beams"]
    same = df.groupby(key)["echo_dbm"].agg(["min", "max", "size"])
    same = same[same["size"] > 1]
    assert len(same) >= 1                                   # block 0 at least: the initial beams
    np.testing.assert_array_equal(same["min"], same["max"])
    first = df[df["block"] == 0]
    assert first["beams"].nunique() == 1 and first.groupby(["Q", "seed"])["echo_dbm"].nunique().eq(1).all()


@pytest.mark.parametrize("method", ["ddpm", "cnn", "kf", "music", "esprit"])
def test_state_dict_round_trip_continues_bit_identically(ci, method):
    split = ci.system.n_train_blocks - 3                    # restore in training, cross the boundary
    full = ClosedLoop(ci, method, 3, 5)
    full_table = full.run()
    part = ClosedLoop(ci, method, 3, 5)
    part.run(split)
    buf = io.BytesIO()
    torch.save(part.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)              # tensors and Python scalars only
    resumed = ClosedLoop(ci, method, 3, 5)
    resumed.load_state_dict(state)
    assert resumed.block == split and not resumed.done
    table = resumed.run()
    assert resumed.done and len(table) == ci.system.n_blocks
    pd.testing.assert_frame_equal(_deterministic(table), _deterministic(full_table), check_exact=True)
    with pytest.raises(ValueError, match="does not fit"):
        ClosedLoop(ci, method, 3, 6).load_state_dict(state)


def test_beam_policies(ci):
    sel = BeamSelector(ci)
    init = sorted(initial_beams(ci).tolist())
    hit = {}
    for policy in ("oracle", "fixed", "random"):
        p = ci.with_overrides(**{"beams.policy": policy, "system.n_blocks": 14})
        t = ClosedLoop(p, "kf", 3, 2).run()
        beams = parse_list(t["next_beams"], dtype=int)
        assert beams.shape == (14, ci.system.n_beams)
        assert all(len(set(b)) == ci.system.n_beams for b in beams)
        hit[policy] = t["beam_hit_rate"].iloc[1:].mean()
        if policy == "oracle":   # eq:beam-score on the true next state
            ta, td = np.radians(parse_list(t["true_angles_deg"])), parse_list(t["true_distances_m"])
            for b, a, d in zip(beams, ta, td):
                assert b.tolist() == sel.select(a, d).beams.tolist()
        elif policy == "fixed":
            assert all(sorted(b.tolist()) == init for b in beams)
        else:
            assert len({tuple(b) for b in beams}) > 7
    # random: E[hit] = M_s / N_s = 0.25 here; the oracle probes most targets' best beams (not all:
    # the d^4 weight lets a far target's two neighbouring beams outscore a near target's best beam)
    assert hit["oracle"] > hit["random"] + 0.3
    with pytest.raises(P.ParamsError, match="'beams.policy'"):   # rejected when the parameters load
        ClosedLoop(ci.with_overrides(**{"beams.policy": "greedy"}), "kf", 3, 0)
    with pytest.raises(ValueError, match="unknown method"):
        ClosedLoop(ci, "pf", 3, 0)


def test_loop_bookkeeping(ci):
    loop = ClosedLoop(ci, "music", 3, 0)
    row = loop.step()
    row2 = loop.step()
    assert loop.block == 2 and row["block"] == 0 and row["phase"] == "training"
    assert sorted(map(int, row["beams"].split(","))) == sorted(initial_beams(ci).tolist())
    # block 1's echo by hand: the same scene, beams, symbols [seed, 1, l] and noise [seed, 2, l]
    scene = Scene(ci, 3, seed=0)
    scene.advance()
    beams = np.array([int(b) for b in row["next_beams"].split(",")])
    rng_sym, rng_noise = block_generators(0, 1)
    X = transmit(BeamSelector(ci).vectors(beams), equal_powers(ci, len(beams)),
                 probing_symbols(len(beams), ci.system.n_slots, rng_sym, kind=ci.system.symbols))
    dbm = lambda R: 10 * np.log10(np.mean(np.abs(R) ** 2)) + 30
    assert row2["echo_dbm"] == pytest.approx(dbm(scene.echo(X, rng=rng_noise)), abs=1e-9)
    assert row2["target_echo_dbm"] == pytest.approx(
        dbm(scene.echo(X, rng=None, clutter=False, noise=False)), abs=1e-9)
    loop.run()
    assert loop.done and loop.table()["phase"].iloc[-1] == "inference"
    with pytest.raises(RuntimeError):
        loop.step()


def test_summarise_known_answer():
    rows = []
    for seed, level in ((0, 1.0), (1, 3.0)):
        for block in range(4):
            rows.append({"method": "kf", "Q": 3, "seed": seed, "block": block,
                         "phase": "training" if block < 2 else "inference",
                         "rsse_angle_deg": level + block, "rsse_distance_m": 2 * level, "gospa": 0.0})
    s = summarise(pd.DataFrame(rows))
    # inference blocks 2, 3: seed means 3.5 and 5.5 -> mean 4.5, sem = std([3.5, 5.5]) / sqrt(2) = 1
    assert s.loc[0, "rsse_angle_deg"] == pytest.approx(4.5)
    assert s.loc[0, "rsse_angle_deg_sem"] == pytest.approx(1.0)
    assert s.loc[0, "rsse_distance_m"] == pytest.approx(4.0) and s.loc[0, "n_seeds"] == 2
    with pytest.raises(ValueError):
        summarise(pd.DataFrame(rows), phase="test")

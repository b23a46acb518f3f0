"""The sensing-regime sweep (rfstudy.study.sweep): regimes, reuse through the store, one tidy table with
references and CRBs, and the block reconstruction it shares with the runner."""
import numpy as np
import pandas as pd
import pytest

import rfstudy.core.params
from rfstudy.estimators import bounds
from rfstudy.study import runner, sweep
from rfstudy.core.params import ParamsError

SMALL = {"system.n_blocks": 10, "system.n_train_blocks": 5, "run.methods": ["music", "kf"], "run.extra_methods": [],
         "run.beyond_methods": [], "sweep.clutter_methods": [],
         "sweep.offsets_db": [0.0, 100.0], "sweep.coarse_offsets_db": [100.0], "sweep.fine_methods": ["music"],
         "sweep.clutter_dbm": [-55.0, -200.0], "run.checkpoint_every": 5}


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    P = rfstudy.core.params.load("ci", **SMALL)
    out = tmp_path_factory.mktemp("sweep")
    # notebook 05's second study first: the sweep's (100 dB, -55 dBm) regime must reuse its runs
    runner.run_study(sweep.regime_params(P, 100.0, -55.0), out=out, methods=["music", "kf"], q_values=[3],
                     progress=False, table_name="closed_loop_second")
    table = sweep.run_sweep(P, out=out, progress=False)
    return P, out, table


def test_regimes_fine_and_coarse_methods():
    P = rfstudy.core.params.load("ci", **SMALL)
    regs = sweep.regimes(P)
    got = {(r["offset_db"], r["clutter_dbm"]): r["methods"] for r in regs}
    assert got == {(0.0, -55.0): ["music"], (100.0, -55.0): ["music", "kf"],
                   (0.0, -200.0): ["music"], (100.0, -200.0): ["music", "kf"]}
    assert sweep.methods(P.with_overrides(**{"run.extra_methods": ["esprit"]})) == ["music", "kf", "esprit"]
    assert sweep.methods(P.with_overrides(**{"run.extra_methods": ["esprit"], "run.beyond_methods": ["cnn_plus"]})) \
        == ["music", "kf", "esprit", "cnn_plus"]
    assert sweep.clutter_label(P, -200.0) == "none" and sweep.clutter_label(P, -55.0) == "-55 dBm"
    # a clutter-aware method runs at the fine offsets of the regimes with clutter only
    regs = sweep.regimes(P.with_overrides(**{"sweep.clutter_methods": ["music_clutter"]}))
    got = {(r["offset_db"], r["clutter_dbm"]): r["methods"] for r in regs}
    assert got == {(0.0, -55.0): ["music", "music_clutter"], (100.0, -55.0): ["music", "kf", "music_clutter"],
                   (0.0, -200.0): ["music"], (100.0, -200.0): ["music", "kf"]}


@pytest.mark.parametrize("key, value", [("sweep.offsets_db", []), ("sweep.fine_methods", ["nope"]),
                                        ("sweep.clutter_dbm", [-55.0, -55.0]), ("sweep.crb_every", 0),
                                        ("sweep.detection_tol_deg", 0.0), ("sweep.offsets_db", ["a"]),
                                        ("run.extra_methods", ["nope"]), ("sweep.clutter_methods", ["nope"]),
                                        ("sweep.clutter_methods", ["music_clutter", "music_clutter"])])
def test_bad_sweep_parameters_name_the_key(key, value):
    with pytest.raises(ParamsError, match=key.replace(".", r"\.")):
        rfstudy.core.params.load("ci", **{key: value})


def test_one_tidy_table_with_references_and_bounds(small):
    P, out, table = small
    b, targets, meta = sweep.load_sweep(out)
    assert len(b) == len(table)
    for col in ("offset_db", "clutter_dbm", *sweep.CRB_COLUMNS, *runner.COLUMNS):
        assert col in b.columns, col
    # one row per (regime, method, seed, block); the references on every regime
    assert not b.duplicated(["offset_db", "clutter_dbm", "method", "seed", "block"]).any()
    n = P.system.n_blocks
    counts = b.groupby(["offset_db", "clutter_dbm", "method"]).size()
    start = {"persistence": 1, "truth_cv": 2}                 # the tracking references start where their inputs exist
    for (_, _, method), c in counts.items():
        assert c == n - start.get(method, 0), method
    assert set(b.loc[b["offset_db"] == 0.0, "method"]) == {"music", "train-mean", "grid", "persistence", "truth_cv"}
    assert set(b.loc[b["offset_db"] == 100.0, "method"]) == {"music", "kf", "train-mean", "grid", "persistence", "truth_cv"}
    # CRBs on the inference blocks of the methods only; ordering of the bounds
    inf = b[(b["phase"] == "inference") & b["method"].isin(["music", "kf"]) & (b["n_lit"] > 0)]
    assert len(inf) and inf["crb_full_deg"].notna().all()
    assert b.loc[b["phase"] == "training", "crb_full_deg"].isna().all()
    assert (inf["crb_full_deg"] <= inf["crb_rx_deg"] * (1 + 1e-9)).all()
    assert (inf["crb_rx_deg"] >= inf["crb_rx_noise_deg"] * (1 - 1e-9)).all()
    none = inf[inf["clutter_dbm"] == -200.0]
    np.testing.assert_allclose(none["crb_rx_deg"], none["crb_rx_noise_deg"])
    # the bound with the clutter estimated: only with clutter, never below the noise-only bound
    assert none["crb_fitted_deg"].isna().all()
    some = inf[(inf["clutter_dbm"] != -200.0) & np.isfinite(inf["crb_fitted_deg"])]
    assert len(some) and (some["crb_fitted_deg"] >= some["crb_full_noise_deg"] * (1 - 1e-9)).all()
    # per-target table: inference blocks x Q targets of every method and regime
    q = P.scene.n_targets
    assert len(targets) == q * (n - P.system.n_train_blocks) * len(counts[~counts.index.get_level_values(2).isin(
        ["train-mean", "grid", "persistence", "truth_cv"])])
    assert targets["lit"].dtype == bool and targets["detected"].dtype == bool
    # metadata: the reused regime
    reg = {(r["offset_db"], r["clutter_dbm"]): r for r in meta["regimes"]}
    assert {r["status"] for r in reg[(100.0, -55.0)]["runs"]} == {"reused"}
    assert {r["status"] for r in reg[(0.0, -55.0)]["runs"]} == {"computed"}


def test_rebuilt_blocks_are_the_runners(small):
    """The sweep rebuilds X_l from the beams column: the runner's own transmit matrix and targets."""
    P, out, table = small
    Pr = sweep.regime_params(P, 100.0, -55.0)
    loop = runner.ClosedLoop(Pr, "kf", P.scene.n_targets, 0)
    seen = []
    orig = loop.tracker.observe
    loop.tracker.observe = lambda obs: (seen.append(obs), orig(obs))[1]
    scatter = []
    for _ in range(P.system.n_blocks):
        scatter.append(loop.scene.target_scatterers())
        loop.step()
    data = sweep._walk(Pr, P.scene.n_targets, 0, {l: obs.beams for l, obs in enumerate(seen)})
    codebook = loop.selector.codebook
    for l, obs in enumerate(seen):
        np.testing.assert_array_equal(data["X"][l], obs.transmit)
        np.testing.assert_array_equal(data["gains"][l], scatter[l][1])
    # and the table's per-block bound is the root-sum over lit targets of rfstudy.estimators.bounds on that block
    kf = table[(table["method"] == "kf") & (table["offset_db"] == 100.0) & (table["clutter_dbm"] == -55.0)]
    row = kf[kf["phase"] == "inference"].iloc[0]
    l = int(row["block"])
    ang, gain, dop = scatter[l]
    crb = bounds.full_crb(seen[l].transmit, ang, gain, dop, n_rx=P.system.n_rx, slot_duration=P.system.slot_duration_s,
                          noise_power=Pr.noise_power_w, clutter=loop.scene.__class__(Pr, P.scene.n_targets, seed=0)
                          .clutter_powers(seen[l].transmit))
    best = (np.abs(np.exp(-1j * np.pi * np.sin(ang)[:, None] * np.arange(P.system.n_tx)) @ codebook.T) ** 2).argmax(1)
    lit = np.isin(best, seen[l].beams)
    assert int(row["n_lit"]) == lit.sum()
    if lit.any():
        np.testing.assert_allclose(row["crb_full_deg"], bounds.root_sum_deg(crb, lit), rtol=1e-9)


def test_summaries(small):
    P, out, table = small
    s = sweep.summarise(table)
    assert set(s["method"]) == {"music", "kf", "train-mean", "grid", "persistence", "truth_cv"}
    assert (s["n_seeds"] == len(P.seeds)).all()
    first = sweep.first_below_reference(s)
    assert set(first["method"]) == {"music", "kf"}
    for _, r in first.iterrows():
        if np.isfinite(r["first_offset_below_db"]):
            reg = s[(s["offset_db"] == r["first_offset_below_db"]) & (s["clutter_dbm"] == r["clutter_dbm"])]
            val = reg.set_index("method")["rsse_angle_deg_assign"]
            assert val[r["method"]] < min(val["train-mean"], val["grid"])
    gap = sweep.gap_to_bound(s, 100.0)
    assert (gap["ratio"] > 0).all() and set(gap["method"]) == {"music", "kf"}
    pd.testing.assert_series_equal(gap["above_db"], 20 * np.log10(gap["ratio"]), check_names=False)
    # the gap to the bound with the clutter estimated: clutter regimes only, medians over the same blocks
    blocks, targets, _ = sweep.load_sweep(out)
    fit = sweep.gap_to_fitted_bound(s, blocks, targets, 100.0)
    assert set(fit["clutter_dbm"]) == {-55.0} and set(fit["method"]) == {"music", "kf"}
    for _, r in fit.iterrows():
        at = blocks[(blocks["phase"] == "inference") & (blocks["offset_db"] == 100.0) & (blocks["clutter_dbm"] == -55.0)
                    & (blocks["method"] == r["method"]) & blocks["crb_fitted_deg"].notna()]
        assert r["crb_fitted_deg_median"] == at["crb_fitted_deg"].median() >= at["crb_full_noise_deg"].median()
        assert np.isclose(r["fitted_over_known_db"], 20 * np.log10(r["crb_fitted_deg_median"] / at["crb_full_deg"].median()))
        assert 0.0 <= r["no_info_fitted"] <= 1.0 and r["no_info_known"] == 0.0


def test_the_sweeps_tables_survive_another_notebooks_clean_up(tmp_path):
    """make figures runs notebooks 06 and 07 side by side on one tables folder; 07's runner removes
    the stale temps there while 06 writes its tables, so 06 must write through a temp name unique
    to its writer (a fixed ``.<name>.tmp`` was deleted under it: FileNotFoundError on the rename)."""
    import threading

    import numpy as np
    import pandas as pd

    from rfstudy.core import safeio
    from rfstudy.study import sweep

    table = pd.DataFrame({"x": np.arange(2_000_000, dtype=float)})
    stop = threading.Event()

    def clean():
        while not stop.is_set():
            safeio.remove_stale_temps(tmp_path)
    cleaner = threading.Thread(target=clean)
    cleaner.start()
    try:
        for _ in range(3):
            sweep._write(table, tmp_path / "sensing_regimes.parquet")
    finally:
        stop.set()
        cleaner.join()
    assert len(pd.read_parquet(tmp_path / "sensing_regimes.parquet")) == len(table)

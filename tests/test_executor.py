"""The Dask executor (rfstudy.study.executor): same tables as the sequential path, runs deduplicated and
reused through the store's run keys, one progress line per finished run, bad settings rejected."""
from __future__ import annotations

import io

import pandas as pd
import pytest

from rfstudy.study import executor as ex
from rfstudy.study import runner
from rfstudy.core.params import ParamsError, load


def _numbers(table: pd.DataFrame) -> pd.DataFrame:
    """Every column but the wall-clock ``time_*`` ones."""
    return table[[c for c in table.columns if not c.startswith("time_")]].reset_index(drop=True)


@pytest.fixture(scope="module")
def two_workers():
    import os

    before = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    cluster = ex.start_local_cluster(2)
    # the workers' thread settings stay in the workers: torch's default here (and so the
    # sequential path's numbers) must not change when a cluster starts
    assert {k: os.environ.get(k) for k in before} == before
    yield cluster.scheduler_address
    ex.shutdown()
    cluster.close()


def test_two_worker_cluster_gives_the_sequential_tables(ci_params, two_workers, tmp_path):
    seq = runner.run_study(ci_params, out=tmp_path / "seq", executor="sequential", progress=False)
    log = io.StringIO()
    specs = [ex.RunSpec(ci_params, m, q, s) for m in ci_params.run.methods
             for q in runner.study_q_values(ci_params) for s in ci_params.seeds]
    out = ex.execute_runs(specs, root=tmp_path / "dask", executor="dask", scheduler=two_workers,
                          progress="log", stream=log)
    dask_table = pd.concat([t for t, _ in out], ignore_index=True)
    dask_table["phase"] = pd.Categorical(dask_table["phase"].astype(str), categories=["training", "inference"])
    pd.testing.assert_frame_equal(_numbers(dask_table), _numbers(seq), check_exact=True)
    assert {a["status"] for _, a in out} == {"computed"}
    lines = [ln for ln in log.getvalue().splitlines() if " run " in ln]
    assert len(lines) == len(specs) and lines[-1].split(" run ")[1].startswith(f"{len(specs)}/{len(specs)}")
    # run_study on the same folder: every run is reused from the store, the table is the same
    again = runner.run_study(ci_params, out=tmp_path / "dask", executor="dask", scheduler=two_workers,
                             progress=False)
    pd.testing.assert_frame_equal(_numbers(again), _numbers(seq), check_exact=True)


def test_duplicate_runs_are_one_task(ci_params, two_workers, tmp_path):
    p = ci_params.with_overrides(**{"system.n_blocks": 6, "system.n_train_blocks": 3})
    specs = [ex.RunSpec(p, "kf", 3, 0), ex.RunSpec(p, "music", 3, 0), ex.RunSpec(p, "kf", 3, 0)]
    out = ex.execute_runs(specs, root=tmp_path, executor="dask", scheduler=two_workers, progress=False)
    assert [a["status"] for _, a in out] == ["computed", "computed", "computed"]   # the duplicate shares
    assert out[0][1]["run_dir"] == out[2][1]["run_dir"]
    pd.testing.assert_frame_equal(out[0][0], out[2][0])
    log = (tmp_path / "runs" / out[0][1]["run_dir"].split("/")[-1] / "run.log").read_text()
    assert log.count("computed") == 1                                              # computed once


def test_submitted_studies_are_collected_by_the_later_study(ci_params, two_workers, tmp_path):
    """runner.submit_studies puts the runs on the cluster and returns at once; the run_study that
    follows collects the same tasks (no second computation) and its table is the sequential one."""
    p = ci_params.with_overrides(**{"system.n_blocks": 6, "system.n_train_blocks": 3})
    studies = [dict(params=p, methods=["kf", "music"], q_values=[3], seeds=[0]),
               dict(params=p.with_overrides(**{"beams.policy": "random"}), methods=["kf"], q_values=[3],
                    seeds=[0], table_name="random")]
    assert runner.submit_studies(studies, out=tmp_path / "dask", scheduler=two_workers) == 3
    assert len(ex._AHEAD) == 3
    assert runner.submit_studies(studies, out=tmp_path / "seq", executor="sequential") == 0
    first = runner.run_studies(studies[:1], out=tmp_path / "dask", executor="dask", scheduler=two_workers,
                               progress=False)[0]
    second = runner.run_study(studies[1]["params"], out=tmp_path / "dask", methods=["kf"], q_values=[3], seeds=[0],
                              executor="dask", scheduler=two_workers, progress=False, table_name="random")
    assert not ex._AHEAD                                   # every submitted task was collected
    seq = runner.run_studies(studies, out=tmp_path / "seq", executor="sequential", progress=False)
    pd.testing.assert_frame_equal(_numbers(first), _numbers(seq[0]), check_exact=True)
    pd.testing.assert_frame_equal(_numbers(second), _numbers(seq[1]), check_exact=True)
    for run in (tmp_path / "dask" / "runs").iterdir():      # each computed once
        assert (run / "run.log").read_text().count("computed") == 1


def test_two_workers_share_one_pretrained_model_per_study(ci_params, two_workers, tmp_path):
    """ddpm_plus on two seeds and cnn_plus on one, on two workers: the pre-trained models are shared
    through one file per section in the results folder (the first worker to need one trains it, the
    other waits for its lock and loads it; tests/test_plus.py checks the loading) and the tables
    are the sequential path's, bit for bit."""
    p = ci_params.with_overrides(**{"system.n_blocks": 6, "system.n_train_blocks": 3})
    studies = [dict(params=p, methods=["ddpm_plus"], q_values=[3], seeds=[0, 1]),
               dict(params=p, methods=["cnn_plus"], q_values=[3], seeds=[0], table_name="cnn")]
    out = runner.run_studies(studies, out=tmp_path / "dask", executor="dask", scheduler=two_workers, progress=False)
    seq = runner.run_studies(studies, out=tmp_path / "seq", executor="sequential", progress=False)
    for a, b in zip(out, seq):
        pd.testing.assert_frame_equal(_numbers(a), _numbers(b), check_exact=True)
    shared = sorted(f.name.split("-")[0] for f in (tmp_path / "dask" / "pretrained").glob("*.pt"))
    assert shared == ["cnn_plus", "ddpm_plus"]


def test_launch_order_is_longest_first_and_spreads_the_seeds_of_a_study(ci_params):
    p, other = ci_params, ci_params.with_overrides(**{"plus.history_blocks": 2})
    runs = {f"{m}-{s}-{i}": ex.RunSpec(pp, m, 3, s) for i, (pp, m, s) in enumerate(
        [(p, "kf", 0), (p, "ddpm_plus", 0), (p, "ddpm_plus", 1), (other, "ddpm_plus", 0), (other, "ddpm_plus", 1),
         (p, "cnn_plus", 0), (p, "cnn_plus", 1)])}
    assert ex.launch_order(runs) == ["ddpm_plus-0-1", "ddpm_plus-0-3", "ddpm_plus-1-2", "ddpm_plus-1-4",
                                     "cnn_plus-0-5", "cnn_plus-1-6", "kf-0-0"]
    # a run finished in the store goes first (it is only read) and does not hold a place in the spread
    assert ex.launch_order(runs, done={"ddpm_plus-0-1"}) == ["ddpm_plus-0-1", "ddpm_plus-1-2", "ddpm_plus-0-3",
                                                             "ddpm_plus-1-4", "cnn_plus-0-5", "cnn_plus-1-6", "kf-0-0"]


def test_executor_settings(ci_params, monkeypatch):
    monkeypatch.delenv(ex.SCHEDULER_ENV, raising=False)
    monkeypatch.delenv(ex.EXECUTOR_ENV, raising=False)
    assert ex.resolve(ci_params) == ("dask", "")
    monkeypatch.setenv(ex.SCHEDULER_ENV, "tcp://127.0.0.1:1")
    assert ex.resolve(ci_params) == ("dask", "tcp://127.0.0.1:1")
    assert ex.resolve(ci_params, scheduler="tcp://h:2") == ("dask", "tcp://h:2")
    monkeypatch.setenv(ex.EXECUTOR_ENV, "sequential")
    assert ex.resolve(ci_params)[0] == "sequential"
    assert ex.resolve(ci_params, "dask")[0] == "dask"
    with pytest.raises(ValueError):
        ex.resolve(ci_params, "threads")
    with pytest.raises(ParamsError, match="run.executor"):
        load("ci", **{"run.executor": "threads"})
    with pytest.raises(ParamsError, match="run.workers"):
        load("ci", **{"run.workers": -1})


def test_executor_keys_do_not_change_run_keys(ci_params):
    from rfstudy.study import store
    from rfstudy.study import keys

    other = ci_params.with_overrides(**{"run.executor": "sequential", "run.workers": 7,
                                        "run.scheduler": "tcp://h:1"})
    assert keys.run_key(other, "ddpm", 3, 0) == keys.run_key(ci_params, "ddpm", 3, 0)


def test_the_run_watcher_prints_one_line_per_finished_run():
    from rfstudy.study.executor import RunWatcher

    w = RunWatcher("tcp://127.0.0.1:1")                 # never started: poll() alone
    a, b = "rfstudy-run-kf-Q3-s0-0123abcd", "rfstudy-run-ddpm_plus-Q9-s4-89abcdef-force-1"
    assert w.poll({a: "processing", b: "queued"}) == []
    lines = w.poll({a: "memory", b: "processing"})
    assert len(lines) == 1 and "run 1/2 done: kf Q=3 seed=0" in lines[0] and "ETA" in lines[0]
    lines = w.poll({})                                   # b's result read and released
    assert len(lines) == 1 and "run 2/2 done: ddpm_plus Q=9 seed=4" in lines[0]
    assert w.poll({}) == []
    w.reset()                                            # the next notebook counts from 1 again
    c = "rfstudy-run-esprit-Q9-s1-0123abcd"
    assert w.poll({a: "memory", c: "processing"}) == []  # a (counted before) is not counted again
    assert "run 1/1 done: esprit Q=9 seed=1" in w.poll({c: "memory"})[0]


def test_the_run_watcher_draws_a_live_bar_on_a_terminal():
    import io

    from rfstudy.study.executor import RunWatcher

    out = io.StringIO()
    w = RunWatcher("tcp://127.0.0.1:1", stream=out, live=True)
    a, b = "rfstudy-run-kf-Q3-s0-0123abcd", "rfstudy-run-cv-Q3-s1-0123abcd"
    w.emit(w.poll({a: "memory", b: "processing"}))
    w.emit(w.poll({b: "memory"}))
    text = out.getvalue()
    assert "\n" not in text and text.count("\r") == 2                    # redrawn in place, one line
    assert "[##########..........] 1/2 runs, last done: kf Q=3 seed=0" in text
    assert "[####################] 2/2 runs, last done: cv Q=3 seed=1" in text
    w.newline()
    w.newline()                                                          # once only
    assert out.getvalue().endswith("\x1b[K\n")
    plain = io.StringIO()
    w = RunWatcher("tcp://127.0.0.1:1", stream=plain)                    # StringIO is no TTY: lines
    assert not w.live
    w.emit(w.poll({a: "memory"}))
    assert plain.getvalue().startswith("    run 1/1 done: kf Q=3 seed=0")

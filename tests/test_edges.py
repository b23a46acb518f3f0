"""The edges of issue 19, tried as a new user would on the ci profile.

Each ends in a one-line ``error: ...`` naming the variable, key, file or notebook and a non-zero
exit before anything runs, or is survived with tables identical to a clean run's:
environment variables, YAML semantics (duplicated keys, repeated entries of lists that are sets,
ranges of run.workers and run.scheduler, a very long list), CLI selectors (--only, -p), files that
are self-consistent but wrong (checkpoint shapes, result schema, a folder where a file should be),
SIGHUP and dead kernels, symlinked run folders, and the kernels' transport.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pandas.testing as pdt
import pytest

from rfstudy.core import budget, envvars

from rfstudy import cli

from rfstudy.study import executor, notebooks as nbs
from rfstudy.core.params import ParamsError, load, parse_overrides, scheduler_problem

from test_robustness import cli_main, one_line_error, small_reference  # noqa: F401 (a fixture)

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def sequential_runs(monkeypatch):
    """Closed loops in this process (the store's messages are read here), as in test_robustness."""
    monkeypatch.setenv("RFSTUDY_EXECUTOR", "sequential")


# 1. Environment variables -----------------------------------------------------------------------
BAD_ENVIRONMENT = [
    ("RFSTUDY_BLAS_THREADS", "abc"), ("RFSTUDY_BLAS_THREADS", "-1"), ("RFSTUDY_BLAS_THREADS", "100000"),
    ("RFSTUDY_BLAS_THREADS", ""), ("RFSTUDY_EXECUTOR", "unknown"), ("RFSTUDY_MEMORY_BYTES", "1e999"),
    ("RFSTUDY_MEMORY_BYTES", "abc"), ("RFSTUDY_MEMORY_BYTES", "-1"), ("RFSTUDY_MEMORY_BYTES", "0"),
    ("RFSTUDY_MEMORY_BYTES", "1.5"), ("RFSTUDY_MEMORY_BYTES", "nan"), ("RFSTUDY_SCHEDULER", "garbage"),
    ("RFSTUDY_SCHEDULER", "http://host:8786"), ("RFSTUDY_SCHEDULER", "tcp://host:99999"),
    ("RFSTUDY_FORCE", "two words"), ("RFSTUDY_FORCE", "x" * 200), ("RFSTUDY_PROGRESS", "loud"),
    ("RFSTUDY_ARITHMETIC", "fast"),
]


@pytest.mark.parametrize("name, value", BAD_ENVIRONMENT)
def test_a_bad_environment_variable_is_one_line_naming_it(monkeypatch, capsys, tmp_path, name, value):
    monkeypatch.setenv(name, value)
    for args in (["check", "--profile", "ci"], ["regenerate", "--profile", "ci", "--out", str(tmp_path / "o")]):
        rc, err = cli_main(args, capsys)
        assert rc == 2 and f"environment: variable '{name}'" in one_line_error(err), (args, err)
    assert not (tmp_path / "o").exists()            # refused before anything ran


def test_every_variable_the_library_reads_is_checked_in_one_place():
    import re

    read = set()
    for path in (REPO / "rfstudy").rglob("*.py"):
        read |= set(re.findall(r"RFSTUDY_[A-Z_]+", path.read_text()))
    unchecked = read - set(envvars.VARIABLES) - set(envvars.TEST_ONLY)
    assert not unchecked, f"RFSTUDY_* variables without a check in rfstudy.core.envvars: {sorted(unchecked)}"
    good = {"RFSTUDY_BLAS_THREADS": "0", "RFSTUDY_EXECUTOR": "dask", "RFSTUDY_SCHEDULER": "tls://[::1]:8786",
            "RFSTUDY_MEMORY_BYTES": "4.5e9", "RFSTUDY_FORCE": "regenerate-17", "RFSTUDY_PROGRESS": " LOG ",
            "RFSTUDY_ARITHMETIC": "native"}
    envvars.check(good)
    envvars.check({})
    assert envvars.memory_bytes(good) == 4_500_000_000 and envvars.progress(good) == "log"
    assert envvars.force({"RFSTUDY_FORCE": "false"}) == "" and envvars.blas_threads({}) == 1


def test_the_library_readers_give_the_same_message(monkeypatch):
    """A notebook kernel or a test that sets a bad value meets the check, not a traceback or a
    silently ignored value."""
    monkeypatch.setenv("RFSTUDY_MEMORY_BYTES", "abc")
    with pytest.raises(ParamsError, match="variable 'RFSTUDY_MEMORY_BYTES'"):
        budget.machine_memory()
    with pytest.raises(ParamsError, match="variable 'RFSTUDY_MEMORY_BYTES'"):
        load("ci")                                  # the memory estimate reads it
    monkeypatch.setenv("RFSTUDY_MEMORY_BYTES", str(8 << 30))
    assert budget.machine_memory() == 8 << 30
    monkeypatch.setenv("RFSTUDY_EXECUTOR", "unknown")
    with pytest.raises(ParamsError, match="variable 'RFSTUDY_EXECUTOR'"):
        executor.resolve(load("ci"))


def test_a_bad_variable_through_python_m_rfstudy_has_no_traceback():
    import os

    for name, value in (("RFSTUDY_BLAS_THREADS", "abc"), ("RFSTUDY_MEMORY_BYTES", "1e999")):
        res = subprocess.run([sys.executable, "-m", "rfstudy", "check", "--profile", "ci"], cwd=REPO,
                             capture_output=True, text=True, timeout=120, env=dict(os.environ, **{name: value}))
        assert res.returncode == 2 and name in one_line_error(res.stderr)


# 2. YAML semantics ------------------------------------------------------------------------------
@pytest.mark.parametrize("text, key", [
    ("inherit: ci\nsystem:\n  n_tx: 8\n  n_tx: 9\n", "system.n_tx"),
    ("inherit: ci\nsystem:\n  n_tx: 8\nscene:\n  n_targets: 3\nsystem:\n  n_rx: 9\n", "system"),
    ("inherit: ci\nprofile: a\nprofile: b\n", "profile"),
    ("inherit: ci\nscene:\n  types:\n    car: {speed_mps: 3, speed_mps: 4}\n", "scene.types.car.speed_mps"),
])
def test_a_key_written_twice_is_an_error_naming_the_file_and_the_key(tmp_path, text, key):
    path = tmp_path / "dup.yaml"
    path.write_text(text)
    with pytest.raises(ParamsError) as exc:
        load(path)
    assert exc.value.key == key and str(path) in str(exc.value) and "written twice (line" in str(exc.value)
    with pytest.raises(ParamsError, match="key 'system.n_tx': written twice"):
        parse_overrides("{system.n_tx: 3, system.n_tx: 4}")
    # YAML's merge keys are not duplicates
    merged = tmp_path / "merge.yaml"
    merged.write_text("inherit: ci\nsystem:\n  <<: {n_tx: 8, n_rx: 8}\n  n_tx: 6\n")
    assert (load(merged).system.n_tx, load(merged).system.n_rx) == (6, 8)


@pytest.mark.parametrize("key, value", [
    ("seeds", [0, 1, 0]), ("scene.q_values", [3, 3]), ("run.methods", ["kf", "kf"]),
    ("run.extra_methods", ["stonesoup_gnn", "stonesoup_gnn"]), ("run.beyond_methods", ["ddpm_plus", "ddpm_plus"]),
    ("sweep.fine_methods", ["kf", "music", "kf"]),
])
def test_lists_that_are_sets_refuse_a_repeated_entry(key, value):
    with pytest.raises(ParamsError, match=f"key '{key}': values must be distinct"):
        load("ci", **{key: value})


def test_run_workers_has_a_range_and_run_scheduler_a_form():
    for workers in (100_000, 1025, -1):
        with pytest.raises(ParamsError, match="key 'run.workers'"):
            load("ci", **{"run.workers": workers})
    assert load("ci", **{"run.workers": 1024}).run.workers == 1024
    for address in ("garbage", "tcp://", "tcp://host", "http://host:8786", "host:0", "host:65536",
                    "/path/to/scheduler.json", "tcp://a b:1"):
        with pytest.raises(ParamsError, match="key 'run.scheduler'"):
            load("ci", **{"run.scheduler": address})
        assert scheduler_problem(address)
    for address in ("", "tcp://127.0.0.1:8786", "tls://scheduler.example.org:8786", "host:8786",
                    "tcp://[::1]:8786", "ucx://10.0.0.1:13337"):
        assert scheduler_problem(address) is None, address
    assert load("ci", **{"run.scheduler": "tls://scheduler.example.org:8786"}).run.scheduler


def test_a_very_long_list_is_refused_by_its_length_not_by_aliases(tmp_path, capsys):
    path = tmp_path / "long.yaml"
    path.write_text("inherit: ci\nseeds: [" + ", ".join(map(str, range(100_000))) + "]\n")
    with pytest.raises(ParamsError) as exc:
        load(path)
    assert exc.value.key == "seeds" and "a list of 100000 entries" in str(exc.value)
    assert "alias" not in str(exc.value)
    rc, err = cli_main(["check", "--params", str(path)], capsys)
    assert rc == 2 and "a list of 100000 entries" in one_line_error(err)
    with pytest.raises(ParamsError, match="key 'seeds': a list of 20000 entries"):
        parse_overrides("seeds=[" + ",".join(map(str, range(20_000))) + "]")


# 4. Self-consistent but wrong files --------------------------------------------------------------
from rfstudy.study import runner, store  # noqa: E402
from rfstudy.study import keys
from rfstudy.study.runner import ClosedLoop  # noqa: E402

from loop_helpers import Killed, dying_loops  # noqa: E402
from test_robustness import numbers  # noqa: E402


@pytest.fixture(scope="module")
def ckpt_params():
    return load("ci", **{"run.checkpoint_every": 5, "run.methods": ["kf", "music"], "run.extra_methods": []})


@pytest.fixture(scope="module")
def clean_kf(ckpt_params, tmp_path_factory):
    return store.execute(ClosedLoop, params=ckpt_params, method="kf", n_targets=3, seed=0,
                         root=tmp_path_factory.mktemp("clean-kf"), progress=False)


def killed_run(params, root, at_block=13):
    try:
        store.execute(dying_loops(ClosedLoop, at_block), params=params, method="kf", n_targets=3, seed=0,
                      root=root, progress=False)
    except Killed:
        pass
    d = keys.run_dir(root, params, "kf", 3, 0)
    assert [b for b, _ in store.list_checkpoints(d)] == [10, 5]
    return d


def rewrite_checkpoint(path: Path, key: str, change) -> None:
    """Change the state of a checkpoint and save it again: a matching checksum, a wrong state."""
    block, state, elapsed = store.load_checkpoint(path, key=key, with_elapsed=True)
    change(state)
    store.save_checkpoint(path, state, key=key, block=block, elapsed_s=elapsed)


def bad_files(d: Path) -> list[str]:
    return sorted(p.name.split(store.BAD_SUFFIX)[0] for p in d.iterdir() if store.BAD_SUFFIX in p.name)


@pytest.mark.parametrize("where, change, message", [
    # a scene tensor with another shape: seen on load against a fresh loop's state
    ("scene.pos", lambda s: s["scene"].update(pos=s["scene"]["pos"][:2]), "tensor scene.pos has shape [2, 2]"),
    ("scene.heading", lambda s: s["scene"].update(heading=s["scene"]["heading"].float()), "tensor scene.heading is"),
    # a tracker tensor that a fresh loop does not hold yet (None): its first block fails
    ("tracker.x", lambda s: s["tracker"].update(x=s["tracker"]["x"][:2]), "does not run: its first block fails"),
])
def test_a_checkpoint_with_a_matching_checksum_and_wrong_shapes_is_set_aside(ckpt_params, clean_kf, tmp_path,
                                                                           capsys, where, change, message):
    d = killed_run(ckpt_params, tmp_path)
    key = keys.run_key(ckpt_params, "kf", 3, 0)
    rewrite_checkpoint(d / "ckpt-10.pt", key, change)
    capsys.readouterr()
    table = store.execute(ClosedLoop, params=ckpt_params, method="kf", n_targets=3, seed=0, root=tmp_path,
                          progress=False)
    err = capsys.readouterr().err
    warned = [ln for ln in err.splitlines() if "warning:" in ln]
    assert len(warned) == 1 and message in warned[0] and "ckpt-10.pt" in warned[0] and "set aside as" in warned[0], err
    assert "resumed from ckpt-5.pt" in err and table.attrs["store"]["resumed_from"] == 5
    assert bad_files(d) == ["ckpt-10.pt"]                      # kept for inspection, never loaded again
    pdt.assert_frame_equal(numbers(table), numbers(clean_kf), check_exact=True)
    capsys.readouterr()
    store.execute(ClosedLoop, params=ckpt_params, method="kf", n_targets=3, seed=0, root=tmp_path, progress=False)
    assert "reused" in capsys.readouterr().err


def test_a_result_with_a_matching_checksum_and_the_wrong_schema_is_set_aside(ckpt_params, tmp_path, capsys):
    """The issue's case: the file and meta.json agree (checksum, rows), but 'phase' is missing."""
    clean = runner.run_study(ckpt_params, out=tmp_path / "clean", progress=False)
    runner.run_study(ckpt_params, out=tmp_path, progress=False)
    d = keys.run_dir(tmp_path, ckpt_params, "kf", 3, 0)
    wrong = pd.read_parquet(d / store.RESULT_NAME).drop(columns=["phase"])
    meta = store.read_meta(d)
    meta.update(result_sha256=store._write_result(d / store.RESULT_NAME, wrong), n_rows=len(wrong))
    (d / store.META_NAME).write_text(json.dumps(meta))
    capsys.readouterr()
    table = runner.run_study(ckpt_params, out=tmp_path, progress=False)
    err = capsys.readouterr().err
    warned = [ln for ln in err.splitlines() if "warning:" in ln]
    assert len(warned) == 1 and "result.parquet of kf-Q3-s0-" in warned[0], err
    assert "wrong schema: missing column(s) ['phase']" in warned[0] and "set aside as result.parquet.bad-" in warned[0]
    assert bad_files(d) == ["result.parquet"]
    pdt.assert_frame_equal(numbers(table), numbers(clean), check_exact=True)
    # rows of another run with a matching checksum are not this run's either
    other = pd.read_parquet(keys.run_dir(tmp_path, ckpt_params, "music", 3, 0) / store.RESULT_NAME)
    meta = store.read_meta(d)
    meta.update(result_sha256=store._write_result(d / store.RESULT_NAME, other), n_rows=len(other))
    (d / store.META_NAME).write_text(json.dumps(meta))
    capsys.readouterr()
    table = runner.run_study(ckpt_params, out=tmp_path, progress=False)
    assert "rows of method music, not kf" in capsys.readouterr().err
    pdt.assert_frame_equal(numbers(table), numbers(clean), check_exact=True)


@pytest.mark.parametrize("name", [store.META_NAME, store.LOCK_NAME, store.RESULT_NAME, store.LOG_NAME, "ckpt-10.pt"])
def test_a_folder_where_a_file_should_be_is_set_aside_and_the_run_completes(ckpt_params, clean_kf, tmp_path,
                                                                          capsys, name):
    if name.startswith("ckpt-"):
        d = killed_run(ckpt_params, tmp_path)
    else:
        store.execute(ClosedLoop, params=ckpt_params, method="kf", n_targets=3, seed=0, root=tmp_path,
                      progress=False)
        d = keys.run_dir(tmp_path, ckpt_params, "kf", 3, 0)
    (d / name).unlink()
    (d / name).mkdir()
    (d / name / "inside").write_text("kept")
    capsys.readouterr()
    for _ in range(2):                              # the first call mends it, the next reuses
        table = store.execute(ClosedLoop, params=ckpt_params, method="kf", n_targets=3, seed=0, root=tmp_path,
                              progress=False)
        pdt.assert_frame_equal(numbers(table), numbers(clean_kf), check_exact=True)
    err = capsys.readouterr().err
    warned = [ln for ln in err.splitlines() if "warning:" in ln]
    assert len(warned) == 1 and f"{name} of {d.name} is a folder, not a file; set aside as {name}.bad-" in warned[0]
    assert bad_files(d) == [name] and (d / name).is_file() == (name != "ckpt-10.pt")
    (aside,) = d.glob(f"{name}.bad-*")
    assert (aside / "inside").read_text() == "kept"


# 6. Symlinks ---------------------------------------------------------------------------------------
def test_a_run_folder_that_is_a_symlink_is_refused(ckpt_params, tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    root = tmp_path / "results"
    d = keys.run_dir(root, ckpt_params, "kf", 3, 0)
    d.parent.mkdir(parents=True)
    d.symlink_to(outside, target_is_directory=True)
    with pytest.raises(store.StoreError) as exc:
        store.execute(ClosedLoop, params=ckpt_params, method="kf", n_targets=3, seed=0, root=root, progress=False)
    message = str(exc.value)
    assert "\n" not in message and str(d) in message and "symbolic link" in message and str(outside) in message
    assert not list(outside.iterdir())              # nothing written outside the results folder
    with pytest.raises(store.StoreError):
        runner.run_study(ckpt_params, out=root, progress=False, methods=["kf"], q_values=[3], seeds=[0])
    assert not list(outside.iterdir())


# 3. CLI selectors -----------------------------------------------------------------------------------
def names(notebooks) -> list[str]:
    return [nb.name for nb in notebooks]


def test_only_selects_by_exact_number_or_name():
    assert names(nbs.select(["01"])) == ["01_system_model"]                  # not 01b
    assert names(nbs.select(["01b"])) == ["01b_classical_estimators"]
    assert names(nbs.select(["05_evaluation", "notebooks/02_vae.ipynb", "05"])) == ["02_vae", "05_evaluation"]
    assert nbs.select([]) == nbs.existing()


@pytest.fixture
def nothing_may_start(monkeypatch):
    """The Dask path, with a test failure if a notebook kernel or a cluster starts."""
    import papermill

    def started(*args, **kwargs):
        raise AssertionError("a notebook kernel or a cluster started")
    monkeypatch.setenv("RFSTUDY_EXECUTOR", "dask")
    monkeypatch.setattr(papermill, "execute_notebook", started)
    monkeypatch.setattr(executor, "start_local_cluster", started)


@pytest.mark.parametrize("args, expect", [
    (["--only", "09"], "--only '09': no such notebook; known: 01_system_model, 01b_classical_estimators"),
    (["--only", ""], "--only '': empty"),
    (["--only", "0"], "--only '0': no such notebook"),
    (["--only", "05", "--only", "nope"], "--only 'nope': no such notebook"),
    (["--only", "05", "-p", "no_such_param=3"], "-p no_such_param: notebook 05_evaluation does not declare it"),
    (["-p", "no_such_param=3"], "-p no_such_param: no selected notebook declares it"),
    (["--only", "01", "-p", "smooth_blocks=3"], "-p smooth_blocks: notebook 01_system_model does not declare it"),
    (["--only", "05", "-p", "smooth_blocks=abc"], "-p smooth_blocks: notebook 05_evaluation takes an integer (int)"),
    (["--only", "05", "-p", "smooth_blocks=2.5"], "-p smooth_blocks: notebook 05_evaluation takes an integer"),
    (["--only", "05", "-p", "smooth_blocks=true"], "-p smooth_blocks: notebook 05_evaluation takes an integer"),
    (["-p", "smooth_blocks=abc"], "-p smooth_blocks: notebook 04_beam_selection takes an integer"),
    (["--only", "01", "-p", "seed=-1"], "-p seed: notebook 01_system_model takes 'scene seed: any non-negative"),
    (["--only", "01", "-p", "n_show_blocks=1"], "-p n_show_blocks: notebook 01_system_model takes"),
    (["--only", "01", "-p", "boost_db=.nan"], "-p boost_db: notebook 01_system_model takes a number (float)"),
    (["--only", "03", "-p", "sample_sizes=[4, 0]"], "-p sample_sizes: notebook 03_ddpm takes 'K values"),
    (["--only", "03", "-p", "guidance_weights=[1, x]"], "-p guidance_weights: notebook 03_ddpm takes a list of numbers"),
    (["--only", "04", "-p", "methods_shown=kf"], "-p methods_shown: notebook 04_beam_selection takes a list of text"),
    (["--only", "07", "-p", "regimes=[1]"], "-p regimes: notebook 07_beyond_the_paper takes a mapping (dict)"),
    (["--scheduler", "garbage"], "--scheduler 'garbage': must be a scheduler address"),
])
def test_selectors_that_would_do_nothing_or_fail_later_are_errors_before_anything_runs(
        tmp_path, capsys, nothing_may_start, args, expect):
    out = tmp_path / "o"
    rc, err = cli_main(["regenerate", "--profile", "ci", "--out", str(out), *args], capsys)
    assert rc == 2 and expect in one_line_error(err), err
    assert not out.exists()                         # not even the results folder


def test_a_text_parameter_takes_the_text_as_written():
    values, raw = cli._notebook_values(["second_study={system.reflectivity_offset_db: 40}",
                                        "smooth_blocks=5; ablation=all", '{extra_seeds: 2}'])
    per = nbs.notebook_parameters(nbs.select(["05", "07"]), values, raw, reserved=cli.RESERVED)
    assert per == {"05_evaluation": {"second_study": "{system.reflectivity_offset_db: 40}", "smooth_blocks": 5},
                   "07_beyond_the_paper": {"ablation": "all", "extra_seeds": 2}}
    values, raw = cli._notebook_values(['second_study=""', "offsets_db=[0, 60]"])
    per = nbs.notebook_parameters(nbs.select(["05", "06"]), values, raw)
    assert per == {"05_evaluation": {"second_study": ""}, "06_sensing_regimes": {"offsets_db": "[0, 60]"}}


# 5. Signals, dead kernels, the kernels' transport ----------------------------------------------------
def test_a_kernel_that_dies_is_one_line_naming_the_notebook(tmp_path, monkeypatch, capsys):
    import nbformat

    folder = tmp_path / "nbs"
    folder.mkdir()
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell('profile = "quick"\nparams_file = ""\noverrides = ""\nout_dir = ""')
    cell.metadata["tags"] = ["parameters"]
    nb.cells = [cell, nbformat.v4.new_code_cell("import os, signal\nos.kill(os.getpid(), signal.SIGKILL)")]
    nb.metadata["kernelspec"] = {"name": "python3", "language": "python", "display_name": "Python 3"}
    nbformat.write(nb, str(folder / "99_dies.ipynb"))
    monkeypatch.setattr(nbs, "NOTEBOOK_DIR", folder)
    monkeypatch.setattr(nbs, "NOTEBOOKS", (nbs.Notebook("99_dies", ()),))
    out = tmp_path / "o"
    rc, err = cli_main(["regenerate", "--profile", "ci", "--out", str(out), "--only", "99"], capsys)
    assert rc == 1
    assert one_line_error(err).startswith("error: notebook 99_dies: kernel died: killed by SIGKILL"), err
    assert (out / "notebooks" / "99_dies.ipynb").is_file() and not list((out / "notebooks").glob(".tmp-*"))
    assert not cli._KERNELS and not cli._IPC


def test_kernels_use_ipc_sockets_in_a_private_folder():
    km = cli._kernel_manager_class()(kernel_name="python3")
    try:
        assert km.transport == "ipc"
        folder = Path(km.ip).parent
        assert folder.name.startswith("rfstudy-kernels-") and folder.stat().st_mode & 0o777 == 0o700
    finally:
        cli._remove_ipc_dir()
    assert not folder.exists()


@pytest.mark.notebooks
def test_sighup_stops_the_kernel_like_sigterm_and_a_rerun_completes(small_reference, tmp_path):
    import signal

    from test_robustness import alive, check_tables, interrupt_when_running, regenerate, temps

    proc, err, kernels = interrupt_when_running(tmp_path, signal.SIGHUP)
    assert proc.returncode == 128 + signal.SIGHUP, err[-2000:]
    assert "Traceback" not in err and "interrupted (SIGHUP)" in err, err[-3000:]
    assert not any(alive(k) for k in kernels), "kernel still running after SIGHUP"
    assert not temps(tmp_path), "temporary files left by SIGHUP"
    again = regenerate(tmp_path)
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err[-2000:]
    check_tables(tmp_path, small_reference)
    assert not temps(tmp_path)


def test_an_interrupted_regenerate_removes_the_writes_of_the_writers_it_stopped(tmp_path):
    """A kernel killed by a signal in the middle of a checkpoint leaves its temp file; the regenerate
    that killed it removes it on the way out, and keeps a live writer's (another regenerate's)."""
    import os
    import subprocess
    import sys

    from rfstudy import cli
    from rfstudy.core import safeio

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True).stdout.strip()
    run = tmp_path / "runs" / "music-Q3-s0-0123456789abcdef"
    for folder in (run, tmp_path / "tables", tmp_path / "notebooks"):
        folder.mkdir(parents=True)
    stopped = [run / f".tmp-{dead}-00c0ffee-meta.json", tmp_path / "tables" / f".tmp-{dead}-00c0ffee-a.csv"]
    live = safeio.temp_path(run / "checkpoint.pt")             # this process: alive
    for p in stopped + [live]:
        p.write_text("partial")
    (run / "meta.json").write_text("{}")
    cli._remove_interrupted_writes(tmp_path)
    assert not any(p.exists() for p in stopped) and live.exists() and (run / "meta.json").exists()
    assert os.getpid() == int(live.name.split("-")[1])

"""Nothing wrong is reused, nothing crashes on bad input, two runs can share a folder.

Faults (a damaged but readable result, two processes on one folder, SIGINT/SIGTERM, a full disk)
end, after a rerun, with tables identical to a clean run's (wall-clock ``time_*`` columns aside);
bad inputs (an alias bomb, non-finite numbers, absurd sizes, a path as profile name, broken
YAML, a binary file, an --out that cannot be a folder) get a one-line error naming the file and
key or the path, a non-zero exit and no traceback.
"""
from __future__ import annotations

import errno
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import pandas as pd
import pandas.testing as pdt
import pytest

from rfstudy.core import budget, safeio

from rfstudy import cli

from rfstudy.study import runner, store

from rfstudy.study import keys
from rfstudy.core.params import PARAMS_DIR, ParamsError, _schema, leaves, load, parse_overrides
from rfstudy.study.runner import ClosedLoop

REPO = Path(__file__).resolve().parent.parent
WORKER = Path(__file__).resolve().parent / "store_worker.py"
SMALL = ["--profile", "ci", "--only", "05", "--set", "run.methods=[kf, music]", "--set", "run.extra_methods=[]",
         "-p", 'second_study=""']


def numbers(table: pd.DataFrame) -> pd.DataFrame:
    return table.drop(columns=[c for c in table.columns if c.startswith("time_")])


def temps(root: Path) -> list[Path]:
    return [p for p in Path(root).rglob("*") if p.name.startswith(".tmp-") or p.name.endswith(".tmp")]


@pytest.fixture(autouse=True)
def sequential_runs(monkeypatch):
    """These tests read the store's messages in this process: run the closed loops here, not on
    Dask workers (the executor path has its own tests in tests/test_executor.py)."""
    monkeypatch.setenv("RFSTUDY_EXECUTOR", "sequential")


@pytest.fixture(scope="module")
def ci():
    return load("ci")


@pytest.fixture(scope="module")
def small_reference(tmp_path_factory):
    """The study of notebook 05 on SMALL's parameters, computed once in this process."""
    out = tmp_path_factory.mktemp("small-reference")
    return runner.run_study(load("ci", **{"run.methods": ["kf", "music"], "run.extra_methods": []}), out=out,
                             progress=False)


def one_line_error(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip() and "[IPKernelApp]" not in ln]
    assert "Traceback" not in stderr, stderr[-3000:]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr[-3000:]
    assert len(lines[0]) < 400, lines[0][:400]
    return lines[0]


def cli_main(args, capsys) -> tuple[int, str]:
    rc = cli.main(list(args))
    captured = capsys.readouterr()
    cli_main.out = captured.out
    return rc, captured.err


# 1. A damaged but readable result is never reused --------------------------------------------------
def readable_flip(path: Path) -> bytes:
    """Bytes of ``path`` with one byte flipped such that the file still reads back as a table of
    the same shape, with other values (deterministic search from the start of the file)."""
    raw = path.read_bytes()
    good = numbers(pd.read_parquet(path))
    for pos in range(4, len(raw) - 8):
        bad = bytearray(raw)
        bad[pos] ^= 0x01
        try:
            t = numbers(pd.read_parquet(io.BytesIO(bytes(bad))))
        except Exception:
            continue
        if t.shape == good.shape and list(t.columns) == list(good.columns) and not t.equals(good):
            return bytes(bad)
    raise AssertionError("no single-byte flip reads back with other values")


def test_damaged_but_readable_result_is_recomputed_and_the_study_equals_a_clean_run(ci, small_reference,
                                                                                   tmp_path, capsys):
    p = ci.with_overrides(**{"run.methods": ["kf", "music"], "run.extra_methods": []})
    runner.run_study(p, out=tmp_path, progress=False)
    d = keys.run_dir(tmp_path, p, "kf", 3, 0)
    (d / store.RESULT_NAME).write_bytes(readable_flip(d / store.RESULT_NAME))
    capsys.readouterr()
    table = runner.run_study(p, out=tmp_path, progress=False)
    err = capsys.readouterr().err
    assert f"result.parquet of {d.name} not reused: checksum mismatch" in err
    assert "recomputing" in err and err.count("reused ") == 1     # music reused, kf recomputed
    _, meta = runner.load_study(tmp_path)
    assert {r["method"]: r["status"] for r in meta["runs"]} == {"kf": "computed", "music": "reused"}
    pdt.assert_frame_equal(numbers(table), numbers(small_reference), check_exact=True)
    pdt.assert_frame_equal(numbers(pd.read_parquet(tmp_path / "tables" / "closed_loop.parquet")),
                           numbers(small_reference), check_exact=True)


@pytest.mark.parametrize("damage, reason", [
    (lambda m: m.update(n_rows=m["n_rows"] - 1), "rows, meta.json records"),
    (lambda m: m.update(key="0" * 16), "metadata of another key"),
    (lambda m: m.pop("result_sha256"), "no checksum recorded"),
    (lambda m: m.update(status="running"), "not 'finished'"),
])
def test_result_row_count_key_and_checksum_are_checked_on_reuse(ci, tmp_path, capsys, damage, reason):
    first = store.execute(ClosedLoop, params=ci, method="music", n_targets=3, seed=0, root=tmp_path,
                          progress=False)
    d = keys.run_dir(tmp_path, ci, "music", 3, 0)
    meta = store.read_meta(d)
    assert meta["result_sha256"] == safeio.sha256_file(d / store.RESULT_NAME)
    assert meta["n_rows"] == len(first)
    damage(meta)
    (d / store.META_NAME).write_text(json.dumps(meta))
    capsys.readouterr()
    again = store.execute(ClosedLoop, params=ci, method="music", n_targets=3, seed=0, root=tmp_path,
                          progress=False)
    err = capsys.readouterr().err
    assert f"of {d.name} not reused" in err and reason in err
    assert again.attrs["store"]["status"] == "computed"
    pdt.assert_frame_equal(numbers(again), numbers(first), check_exact=True)


# 2. Concurrency: unique temp names, one lock per run, the kernel stops with the CLI --------------
def test_temp_names_are_unique_and_only_dead_writers_temps_are_removed(tmp_path):
    target = tmp_path / "t.parquet"
    names = {safeio.temp_path(target).name for _ in range(100)}
    assert len(names) == 100 and all(n.startswith(f".tmp-{os.getpid()}-") and n.endswith("-t.parquet")
                                     for n in names)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    mine = safeio.temp_path(target)
    mine.write_text("live writer")
    stale = tmp_path / f".tmp-{dead}-0000abcd-t.parquet"
    stale.write_text("dead writer")
    old_style = tmp_path / ".t.parquet.tmp"
    old_style.write_text("older name")
    assert sorted(safeio.remove_stale_temps(tmp_path)) == sorted([stale, old_style])
    assert mine.exists()


def test_tables_and_figures_are_written_atomically_and_killed_writers_temps_go(tmp_path):
    import pandas as pd
    import rfstudy.core.params
    import rfstudy.plots
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    for sub in ("tables", "figures"):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / f".tmp-{dead}-0000abcd-x.csv").write_text("killed mid-write")
    live = tmp_path / "tables" / safeio.temp_path("y.csv").name
    live.write_text("this process is still writing it")
    out = rfstudy.plots.output_dir(tmp_path, rfstudy.core.params.load("ci"))   # a notebook's first step
    assert sorted(p.name for p in (out / "tables").iterdir()) == [live.name]
    assert not list((out / "figures").iterdir())
    path = rfstudy.plots.save_table(pd.DataFrame({"a": [1, 2]}), out, "t.csv")
    assert path.read_text() == "a\n1\n2\n"
    assert sorted(p.name for p in (out / "tables").iterdir()) == [live.name, "t.csv", "t.meta.json"]   # with its record


def test_run_study_removes_killed_writers_temps_from_tables(tmp_path):
    from rfstudy.study import runner
    import rfstudy.core.params
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    (tmp_path / "tables").mkdir()
    (tmp_path / "tables" / f".tmp-{dead}-0000abcd-closed_loop.parquet").write_bytes(b"half")
    runner.run_study(rfstudy.core.params.load("ci"), out=tmp_path, methods=["kf"], q_values=[3], seeds=[0],
                     progress=False, executor="sequential")
    assert sorted(p.name for p in (tmp_path / "tables").iterdir()) == ["closed_loop.meta.json", "closed_loop.parquet"]


def test_a_failed_write_leaves_the_old_file_and_no_temp(tmp_path):
    target = tmp_path / "result.parquet"
    target.write_bytes(b"old")

    def full_disk(f):
        f.write(b"half")
        raise OSError(errno.ENOSPC, "No space left on device", str(target))
    with pytest.raises(OSError) as exc:
        safeio.atomic_write(target, full_disk)
    assert exc.value.errno == errno.ENOSPC
    assert target.read_bytes() == b"old" and not temps(tmp_path)


def test_two_processes_on_one_run_wait_and_reuse(ci, tmp_path):
    """The test holds the run's lock until both workers are waiting for it, then lets them race."""
    cmd = [sys.executable, str(WORKER), str(tmp_path), "kf"]
    env = dict(os.environ, RFSTUDY_PROGRESS="log")
    d = keys.run_dir(tmp_path, ci, "kf", 3, 0)
    d.mkdir(parents=True)
    with safeio.lock(d / store.LOCK_NAME):
        procs = [subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True) for _ in range(2)]
        for p in procs:
            assert p.stdout.readline().strip() == f"run_dir={d}"
        time.sleep(1.0)                          # both are now blocked on the lock
        assert [p.poll() for p in procs] == [None, None]
    outs = [(p.stdout.read(), p.stderr.read()) for p in procs]
    for p in procs:
        p.wait(timeout=240)
    assert [p.returncode for p in procs] == [0, 0], outs
    statuses = sorted(o.splitlines()[-1].split()[0] for o, _ in outs)
    assert statuses == ["status=computed", "status=reused"], outs
    assert all(f"waiting for process {os.getpid()}" in e for _, e in outs), outs
    reference = store.execute(ClosedLoop, params=ci, method="kf", n_targets=3, seed=0,
                              root=tmp_path / "ref", progress=False)
    shared = pd.read_parquet(keys.run_dir(tmp_path, ci, "kf", 3, 0) / store.RESULT_NAME)
    pdt.assert_frame_equal(numbers(shared), numbers(reference), check_exact=True)
    assert not temps(tmp_path)


def _default_stop_signals() -> None:
    """The child starts with the default SIGINT and SIGHUP whatever this test runs under (a
    background job ignores SIGINT, `nohup` SIGHUP, and the CLI keeps an ignored signal ignored)."""
    for sig in (signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def regenerate(out, *extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rfstudy", "regenerate", "--out", str(out), *SMALL, *extra],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_stop_signals)


def check_tables(out: Path, reference: pd.DataFrame) -> None:
    pdt.assert_frame_equal(numbers(pd.read_parquet(out / "tables" / "closed_loop.parquet")),
                           numbers(reference), check_exact=True)
    summary = runner.summarise(reference)
    pdt.assert_frame_equal(pd.read_csv(out / "tables" / "inference_averages.csv"),
                           pd.read_csv(io.StringIO(summary.to_csv(index=False))), check_exact=True)


@pytest.mark.notebooks
def test_two_regenerate_processes_share_one_folder(small_reference, tmp_path):
    procs = [regenerate(tmp_path), regenerate(tmp_path)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [e[-2000:] for _, e in outs]
    check_tables(tmp_path, small_reference)
    for method in ("kf", "music"):          # each run computed once, reused by the other process
        (d,) = (tmp_path / "runs").glob(f"{method}-Q3-s0-*")
        log = (d / store.LOG_NAME).read_text()
        assert log.count("computed ") == 1 and log.count("reused ") == 1, log
    assert not temps(tmp_path)


def children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def interrupt_when_running(out: Path, sig: int) -> tuple[subprocess.Popen, str, list[int]]:
    """Start SMALL's regenerate, send ``sig`` once its kernel is inside a closed loop (a run.log
    grows), return the process, its stderr and the kernel pids seen before the signal."""
    def logged() -> int:
        return sum(p.stat().st_size for p in (out / "runs").glob("*/run.log"))
    before = logged() if (out / "runs").exists() else 0
    proc = regenerate(out)
    deadline = time.monotonic() + 120
    while not (out / "runs").exists() or logged() <= before:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the notebook never reached its runs"
        time.sleep(0.05)
    kernels = children(proc.pid)
    assert kernels, "no kernel process"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    return proc, err, kernels


@pytest.mark.notebooks
def test_sigterm_and_sigint_stop_the_kernel_leave_nothing_and_a_rerun_completes(small_reference, tmp_path):
    for sig in (signal.SIGTERM, signal.SIGINT):
        proc, err, kernels = interrupt_when_running(tmp_path, sig)
        name = signal.Signals(sig).name
        assert proc.returncode == 128 + sig, err[-2000:]
        assert "Traceback" not in err and f"interrupted ({name})" in err, err[-3000:]
        assert not any(alive(k) for k in kernels), f"kernel still running after {name}"
        assert not list((tmp_path / "notebooks").glob(".tmp-*")), f"temporary notebook left by {name}"
    again = regenerate(tmp_path)
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0, err[-2000:]
    check_tables(tmp_path, small_reference)
    assert not temps(tmp_path)


# 3. YAML alias bomb: bounded memory, short messages -------------------------------------------------
def bomb(levels: int) -> str:
    """A YAML flow list of ``levels`` nested aliases, ten each: 10^levels leaves in ~50 bytes a level."""
    items = ["&a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    items += [f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, levels)]
    return "[" + ", ".join(items) + "]"


def peak_bytes(fn) -> tuple[int, BaseException | None]:
    tracemalloc.start()
    try:
        fn()
        caught = None
    except BaseException as exc:  # noqa: BLE001 (the test inspects it)
        caught = exc
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak, caught


def test_alias_bomb_in_a_file_is_refused_in_bounded_memory(tmp_path):
    # the issue's case: `seeds:` built from 9 nested aliases inside an otherwise valid profile
    path = tmp_path / "bomb.yaml"
    path.write_text(f"inherit: ci\nprofile: bomb\nseeds: {bomb(9)}\n")
    assert path.stat().st_size < 600
    peak, exc = peak_bytes(lambda: load(path))
    assert isinstance(exc, ParamsError), exc
    assert "aliases" in str(exc) and str(path) in str(exc) and len(str(exc)) < 300
    assert peak < 20 * 2**20, f"{peak / 2**20:.0f} MiB to refuse a 10^9-node document"


def test_alias_bomb_through_set_is_refused_in_bounded_memory(tmp_path):
    peak, exc = peak_bytes(lambda: load("ci", **parse_overrides(f"seeds={bomb(8)}")))
    assert isinstance(exc, ParamsError) and "aliases" in str(exc) and len(str(exc)) < 300, exc
    assert peak < 20 * 2**20
    # a small alias is fine, and a long echoed value is cut short
    assert parse_overrides("{a: &x [1, 2], b: *x}") == {"a": [1, 2], "b": [1, 2]}
    with pytest.raises(ParamsError) as long_value:
        load("ci", **{"system.n_tx": ["x" * 10_000] * 1000})
    assert len(str(long_value.value)) < 300


def test_alias_bomb_cli_exits_with_one_line_under_a_memory_limit(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(f"inherit: ci\nprofile: bomb\nseeds: {bomb(9)}\n")
    limit = "import resource, runpy, sys; resource.setrlimit(resource.RLIMIT_DATA, (2 << 30, 2 << 30)); " \
            "sys.argv = ['rfstudy', 'check', '--params', sys.argv[1]]; runpy.run_module('rfstudy', run_name='__main__')"
    res = subprocess.run([sys.executable, "-c", limit, str(path)], cwd=REPO, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2
    assert "aliases" in one_line_error(res.stderr)


# 4. Finite numbers, ranges, memory, duration ----------------------------------------------------
FLOAT_KEYS = [k for k, v in leaves(_schema()) if isinstance(v, float)]
INT_KEYS = [k for k, v in leaves(_schema()) if isinstance(v, int) and not isinstance(v, bool)]


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 10**400])
def test_every_float_must_be_finite(value):
    for key in FLOAT_KEYS:
        with pytest.raises(ParamsError, match=f"key '{key}': must be a finite number"):
            load("ci", **{key: value})


def test_every_size_has_a_range():
    for key in INT_KEYS:
        for value in (-1, 10**9):
            with pytest.raises(ParamsError) as exc:
                load("ci", **{key: value})
            assert exc.value.key == key, (key, value, str(exc.value))
    for key, bad in (("seeds", [-1]), ("seeds", [2**40]), ("seeds", list(range(2000))),
                     ("scene.q_values", [0]), ("scene.q_values", [])):
        with pytest.raises(ParamsError) as exc:
            load("ci", **{key: bad})
        assert exc.value.key == key
    with pytest.raises(ParamsError, match="cnn.kernel_size': must be odd"):
        load("ci", **{"cnn.kernel_size": 4})


def test_the_issues_absurd_values_are_refused_naming_the_key():
    for key, value in (("system.tx_power_dbm", math.nan), ("ddpm.guidance_weight", math.inf),
                       ("system.n_blocks", 10**9), ("system.n_tx", 100_000), ("system.n_rx", 100_000),
                       ("vae.hidden", 0), ("clutter.n_patches", 10**9), ("ddpm.n_samples", 10**8),
                       ("seeds", [-3])):
        with pytest.raises(ParamsError) as exc:
            load("paper", **{key: value})
        assert exc.value.key == key


def test_memory_estimate_refuses_what_does_not_fit_this_machine(monkeypatch):
    monkeypatch.setenv(budget.MEMORY_ENV, str(4 * 2**30))
    load("paper")                                       # about 2.9 GiB: fits
    with pytest.raises(ParamsError, match="key 'ddpm.n_samples': the profile needs about") as exc:
        load("paper", **{"ddpm.n_samples": 200_000})   # the guided sampler's activations
    assert "this machine has 4 GiB" in str(exc.value)
    with pytest.raises(ParamsError, match="key 'system.n_blocks'"):
        load("paper", **{"system.n_blocks": 100_000})  # result rows, checkpoints, the study table
    with pytest.raises(ParamsError, match="key 'ddpm.hidden'"):
        load("paper", **{"ddpm.hidden": 16384})        # U-Net weights and Adam state
    monkeypatch.delenv(budget.MEMORY_ENV)
    assert budget.machine_memory() > 2**28             # read from /proc/meminfo or the cgroup


def test_memory_model_matches_the_measured_checkpoint_size():
    """The state of a DDPM run at the paper's sizes (measured by `rfstudy.bench cost`: 64 MiB)."""
    _, terms = budget.memory(load("paper"))
    checkpoint = terms["checkpoint being written"][1] / 2       # written twice in memory
    assert 55 * 2**20 < checkpoint < 80 * 2**20


def test_duration_is_announced_when_a_profile_exceeds_a_day(capsys):
    assert budget.projected_seconds(load("ci")) < 600
    quick = budget.projected_seconds(load("quick"))
    assert 60 < quick < 3600                          # measured: about 6 min for notebook 05
    assert budget.DAY_S < budget.projected_seconds(load("paper")) < 4 * budget.DAY_S   # README: ~32 h
    rc, err = cli_main(["check", "--profile", "paper"], capsys)
    assert rc == 0 and "warning: profile paper is projected to take about" in err
    rc, err = cli_main(["check", "--profile", "ci"], capsys)
    assert rc == 0 and "projected" not in err


# 5. Profile names are plain names ------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../../tmp/x", "a/b", "..", "x/../y", "/abs", "a\\b", ""])
def test_profile_must_be_a_plain_name(tmp_path, name):
    path = tmp_path / "p.yaml"
    path.write_text(f"inherit: ci\nprofile: {json.dumps(name)}\n")
    with pytest.raises(ParamsError, match="key 'profile': must be a plain name"):
        load(path)
    with pytest.raises(ParamsError, match="key 'profile'"):
        load("ci", profile=name)


# 6. One-line errors, no traceback -------------------------------------------------------------------
def test_out_that_is_a_file_or_cannot_be_created(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    for out in (f, f / "below", Path("/proc/no/such/folder")):
        rc, err = cli_main(["regenerate", "--profile", "ci", "--only", "01b", "--out", str(out)], capsys)
        assert rc == 2 and str(out) in one_line_error(err)


def test_binary_empty_and_broken_inputs_give_one_line(tmp_path, capsys):
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing but a comment\n")
    deep = tmp_path / "deep.yaml"
    deep.write_text("seeds: " + "[" * 5000 + "]" * 5000 + "\n")
    big = tmp_path / "big.yaml"
    big.write_text("# " + "x" * (2 << 20) + "\n")
    cases = [
        (["check", "--params", str(binary)], "not a UTF-8 text file"),
        (["check", "--params", str(empty)], "empty parameter file"),
        (["check", "--params", str(deep)], "invalid YAML"),
        (["check", "--params", str(big)], "not a parameter file"),
        (["check", "--profile", "ci", "--set", "{a: 1"], "invalid YAML"),
        (["check", "--profile", "ci", "--set", "{1: 2}"], "a parameter name must be text"),
        (["check", "--profile", "ci", "--set", "system.n_tx=[1"], "invalid YAML"),
        (["regenerate", "--profile", "ci", "--out", str(tmp_path / "o"), "-p", "{block: 1"], "invalid YAML"),
    ]
    for args, message in cases:
        rc, err = cli_main(args, capsys)
        assert rc == 2 and message in one_line_error(err), (args, err)


def test_full_disk_gives_one_line_naming_the_path(tmp_path, capsys, monkeypatch):
    import papermill

    where = tmp_path / "notebooks" / "x.ipynb"

    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(where))
    monkeypatch.setattr(papermill, "execute_notebook", no_space)
    rc, err = cli_main(["regenerate", "--profile", "ci", "--only", "01b", "--out", str(tmp_path)], capsys)
    assert rc == 1
    line = one_line_error(err)
    assert "no space left on device" in line and str(where) in line
    assert not list((tmp_path / "notebooks").glob(".tmp-*"))


# 7. A file without `profile:` is named after itself ---------------------------------------------
def test_a_file_without_profile_is_named_after_the_file(tmp_path, capsys, monkeypatch):
    import papermill

    def executed(source, output, **kwargs):    # no kernel: only where the notebook would be written
        Path(output).write_text("{}")
    monkeypatch.setattr(papermill, "execute_notebook", executed)
    path = tmp_path / "my_study.yaml"
    path.write_text("inherit: ci\nsystem:\n  n_blocks: 30\n")
    p = load(path)
    assert p.profile == "my_study" and p.system.n_blocks == 30
    named = tmp_path / "named.yaml"
    named.write_text("inherit: ci\nprofile: mine\n")
    assert load(named).profile == "mine"
    assert load("ci").profile == "ci" and load("paper").profile == "paper"
    rc, _ = cli_main(["check", "--params", str(path)], capsys)
    assert rc == 0 and "profile my_study" in cli_main.out
    # the default output folder is results/<file stem>/, never the parent's results/ci/
    rc, _ = cli_main(["regenerate", "--params", str(path), "--only", "01b"], capsys)
    try:
        assert rc == 0 and f"profile my_study ({path})" in cli_main.out
        assert f"-> {REPO / 'results' / 'my_study'}" in cli_main.out
    finally:
        import shutil

        shutil.rmtree(REPO / "results" / "my_study", ignore_errors=True)
    for text in ("{}\n", ""):
        path.write_text(text)
        with pytest.raises(ParamsError, match="parameter"):
            load(path)

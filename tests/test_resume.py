"""Long runs survive: SIGKILL and resume, a damaged checkpoint, and reuse, on the real ClosedLoop.

A helper process (tests/store_worker.py) runs one ci-profile closed loop through
rfstudy.study.store.execute; the test SIGKILLs it once a checkpoint is on disk, starts it again and
compares its final table with an uninterrupted run's, exactly. Only the ``time_*`` columns
(wall-clock measurements, rfstudy.study.runner) are left out of the comparison.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pandas.testing as pdt
import pytest

from rfstudy.core import runtime

from rfstudy.study import store

from rfstudy.study import keys
from rfstudy.core.params import load
from rfstudy.study.runner import ClosedLoop

from loop_helpers import Killed, dying_loops

WORKER = Path(__file__).resolve().parent / "store_worker.py"
REPO = WORKER.parent.parent


def numbers(table: pd.DataFrame) -> pd.DataFrame:
    """The reproducible part of a result table (wall-clock columns dropped)."""
    return table.drop(columns=[c for c in table.columns if c.startswith("time_")])


@pytest.fixture(scope="module")
def params():
    return load("ci")


@pytest.fixture(scope="module")
def reference(params, tmp_path_factory):
    """Uninterrupted runs, in this process, computed once per method."""
    root = tmp_path_factory.mktemp("reference")
    cache: dict[str, pd.DataFrame] = {}

    def get(method: str) -> pd.DataFrame:
        runtime.apply_torch_threads(params)   # run.torch_threads, as the worker process computes
        if method not in cache:
            cache[method] = store.execute(ClosedLoop, params=params, method=method, n_targets=3,
                                          seed=0, root=root, progress=False)
        return cache[method]
    return get


def worker(root, method, *extra) -> list[str]:
    return [sys.executable, str(WORKER), str(root), method, "--profile", "ci", "--q", "3",
            "--seed", "0", *extra]


@pytest.mark.parametrize("method", ["ddpm"])   # the heaviest state; the others resume in-process below
def test_sigkill_then_resume_gives_the_same_table(method, params, reference, tmp_path):
    # Both processes import a frozen copy of the package, so that the code version (part of the
    # run key) cannot change between the kill and the restart while the checkout is being edited.
    src = tmp_path / "src"
    for part in ("rfstudy", "params"):
        shutil.copytree(REPO / part, src / part, ignore=shutil.ignore_patterns("__pycache__"))
    env = dict(os.environ, RFSTUDY_PROGRESS="log", RFSTUDY_SRC=str(src))
    proc = subprocess.Popen(worker(tmp_path, method, "--delay", "0.1"), cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        d = Path(proc.stdout.readline().strip().removeprefix("run_dir="))
        assert d.parent == tmp_path / "runs", d
        first = store.checkpoint_path(d, params.run.checkpoint_every)
        deadline = time.monotonic() + 120
        while not first.exists():
            assert proc.poll() is None, f"worker ended early: {proc.communicate()}"
            assert time.monotonic() < deadline, "no checkpoint within 120 s"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not (d / store.RESULT_NAME).exists() and store.list_checkpoints(d)
    done = subprocess.run(worker(tmp_path, method), cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "resumed from ckpt-" in done.stderr and "status=resumed" in done.stdout
    resumed = pd.read_parquet(d / store.RESULT_NAME)
    pdt.assert_frame_equal(numbers(resumed), numbers(reference(method)), check_exact=True)
    assert not store.list_checkpoints(d)            # a finished run drops its checkpoints


def dying_after(n_blocks):
    return dying_loops(ClosedLoop, n_blocks)


@pytest.mark.parametrize("method", ["kf", "music", "esprit"])   # cnn passes too (slow at ci sizes)
def test_truncated_checkpoint_is_reported_and_the_run_completes(method, params, reference, tmp_path,
                                                                capsys):
    """Dies after block 19 of 24 (checkpoints 8 and 16), ckpt-16 is truncated, the run resumes
    from ckpt-8 across the training/inference boundary (12) and ends with the reference table."""
    every = params.run.checkpoint_every                     # ci: 8 of 24 blocks
    with pytest.raises(Killed):
        store.execute(dying_after(2 * every + 3), params=params, method=method, n_targets=3, seed=0,
                      root=tmp_path, progress=False)
    d = keys.run_dir(tmp_path, params, method, 3, 0)
    newest = store.checkpoint_path(d, 2 * every)
    raw = newest.read_bytes()
    newest.write_bytes(raw[: len(raw) // 3])
    capsys.readouterr()
    table = store.execute(ClosedLoop, params=params, method=method, n_targets=3, seed=0,
                          root=tmp_path, progress=False)
    err = capsys.readouterr().err
    assert f"skipping checkpoint ckpt-{2 * every}.pt: unreadable" in err
    assert f"resumed from ckpt-{every}.pt" in err
    pdt.assert_frame_equal(numbers(table), numbers(reference(method)), check_exact=True)


def test_reuse_recomputes_nothing_and_a_change_only_the_affected_runs(params, tmp_path, capsys):
    built: list[str] = []

    def counting(params, method, n_targets, seed):
        built.append(method)
        return ClosedLoop(params, method, n_targets, seed)

    def regenerate(p):
        return {m: store.execute(counting, params=p, method=m, n_targets=3, seed=0, root=tmp_path,
                                 progress=False) for m in ("kf", "music")}
    first = regenerate(params)
    assert built == ["kf", "music"]
    built.clear()
    capsys.readouterr()
    again = regenerate(params)
    assert built == [] and capsys.readouterr().err.count("reused ") == 2
    for m in first:
        pdt.assert_frame_equal(again[m], first[m], check_exact=True)
    changed = regenerate(params.with_overrides(**{"kf.meas_std_angle_deg": 4.0}))
    assert built == ["kf"]
    assert changed["kf"].attrs["store"]["status"] == "computed"
    assert changed["music"].attrs["store"]["status"] == "reused"

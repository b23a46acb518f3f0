"""A cluster that is not this process's: a separate ``dask scheduler`` and two ``dask worker``
processes on loopback, as a user who outgrows one machine starts them (docs/operations.md), run a
ci notebook through ``rfstudy regenerate --scheduler``; its tables equal a run without Dask bit
for bit, and the test stops exactly the processes it started."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rfstudy.bench.compare import compare_dirs
from rfstudy.core import runtime

REPO = Path(__file__).resolve().parent.parent
DASK = Path(sys.executable).parent / "dask"


def _start(args, env, log: Path) -> subprocess.Popen:
    return subprocess.Popen([str(DASK), *args], env=env, stdout=log.open("w"), stderr=subprocess.STDOUT,
                            cwd=REPO, start_new_session=True)


def _regenerate(out: Path, *extra) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rfstudy", "regenerate", "--profile", "ci", "--only", "04",
                           "--out", str(out), *extra], capture_output=True, text=True, cwd=REPO, timeout=900)


@pytest.mark.slow
def test_a_separate_scheduler_and_workers_give_the_local_tables_bit_for_bit(tmp_path):
    assert DASK.is_file(), "the dask command line is not installed in this environment"
    # what each worker needs (docs/operations.md): the lock's environment, the study importable,
    # the arithmetic the CLI pins and one BLAS thread
    env = {**os.environ, **runtime.portable_settings(), "PYTHONPATH": str(REPO),
           "OPENBLAS_NUM_THREADS": "1", "RFSTUDY_BLAS_THREADS": "1"}
    info = tmp_path / "scheduler.json"
    # loopback only (tests/test_network.py): --no-dashboard still serves the HTTP routes (health,
    # metrics) on the dashboard address, every interface by default, so that address is given too
    procs = [_start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(info)], env, tmp_path / "scheduler.log")]
    try:
        deadline = time.monotonic() + 120
        while not info.is_file() and time.monotonic() < deadline:
            assert procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()[-2000:]
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(_start(["worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                                 "--dashboard-address", "127.0.0.1:0", "--name", f"w{i}"], env, tmp_path / f"worker{i}.log"))
        from distributed import Client

        with Client(address, timeout=60) as c:
            c.wait_for_workers(2, timeout=120)
            assert len(c.scheduler_info()["workers"]) == 2
        from test_network import LOOPBACK, listening

        sockets = set().union(*(listening(p.pid) for p in procs))      # scheduler, nannies, workers
        assert len(sockets) >= 5 and {ip for _, ip, _ in sockets} <= LOOPBACK, sorted(sockets)

        remote = _regenerate(tmp_path / "remote", "--scheduler", address)
        assert remote.returncode == 0, remote.stderr[-3000:]
        assert f"runs on Dask at {address}" in remote.stdout + remote.stderr
        assert "    run 1/" in remote.stdout and " done: " in remote.stdout      # progress in the terminal
        local = _regenerate(tmp_path / "local", "--executor", "sequential")
        assert local.returncode == 0, local.stderr[-3000:]
        diffs = compare_dirs(tmp_path / "remote", tmp_path / "local")
        assert diffs and not any(diffs.values()), {k: v for k, v in diffs.items() if v}
        assert list((tmp_path / "remote" / "runs").iterdir())            # the runs went through the store
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
    assert all(p.returncode is not None for p in procs)                 # every process it started has ended

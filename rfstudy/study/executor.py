"""Where the study's runs execute: one after the other in this process, or as tasks on Dask.

A *run* is one closed loop of Algorithm 1 for a (parameters, method, Q, seed): independent of
every other run, computed and kept on disk by :func:`rfstudy.study.store.execute`. A study is a list of
runs (:class:`RunSpec`); :func:`execute_runs` executes them and returns their result tables in
the order given, whatever the executor, so the tables gathered from them are the same.

Executors (``run.executor``, or the ``executor=`` argument of :func:`rfstudy.study.runner.run_study`):

``sequential``
    :func:`rfstudy.study.store.execute` for each run in turn, in this process.
``dask``
    Each run a task on ``dask.distributed``. The cluster is, in this order of precedence:
    the scheduler address given (``scheduler=`` / ``run.scheduler`` / ``regenerate --scheduler``),
    the environment variable ``RFSTUDY_SCHEDULER`` (``regenerate`` starts one ``LocalCluster``
    and sets it, so every notebook kernel it runs reaches the same cluster), or a
    ``LocalCluster`` started once by this process (a notebook run on its own) and closed at exit.
    A ``LocalCluster`` has ``run.workers`` worker *processes* (0 = one per core) of one thread
    each; every task limits torch and BLAS to one thread before it runs (:func:`limit_threads`),
    so there is no oversubscription.

*Same numbers.* A run draws only from generators built from its seed, and its torch work is
single-threaded in a worker (as on one core in this process), so a task computes exactly what the
sequential path computes; the tables are bit-identical (``tests/test_executor.py`` checks it on a
two-worker cluster). Only the ``time_*`` wall-clock columns differ.

*Idempotent, resumable.* Tasks are named by the run's folder (``<method>-Q<q>-s<seed>-<key>``, the
store's run key), so a run submitted twice to one cluster (two studies sharing it, a re-submission)
is one task computed once; the store reuses a finished run and resumes a partial one from its
newest checkpoint, so an interrupted study continues where it stopped.

*Progress.* One bar for the study, finished/total runs (``rfstudy.core.progress.RunProgress`` with
``unit="run"``): a tqdm bar on a terminal, a log line per finished run otherwise (papermill, logs).
The per-block progress of each run goes to its ``run.log`` only.

*Length.* Over 400 lines on purpose: the serial and Dask executors, the cluster's lifetime and
the run watcher share the task names and their order, which one module keeps consistent.
"""
from __future__ import annotations

import atexit
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence, TextIO

import pandas as pd

from rfstudy.core import envvars

EXECUTORS = envvars.EXECUTORS   # "dask" | "sequential"
SCHEDULER_ENV = "RFSTUDY_SCHEDULER"      # set by `regenerate` for the notebooks' kernels
EXECUTOR_ENV = "RFSTUDY_EXECUTOR"        # overrides run.executor (e.g. RFSTUDY_EXECUTOR=sequential)

# Relative cost of a run by method, only to submit the longest runs first (a better schedule; it
# never changes a number). Measured per-block costs at the paper's sizes (python -m rfstudy.bench cost).
_COST_RANK = {"ddpm": 100.0, "ddpm_plus": 100.0, "cnn": 20.0, "cnn_plus": 20.0}


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: the effective parameters, method, Q and seed."""

    params: Any
    method: str
    n_targets: int
    seed: int
    extra: dict = field(default_factory=dict, compare=False)

    @property
    def label(self) -> str:
        return f"{self.method} Q={int(self.n_targets)} seed={int(self.seed)}"

    def run_name(self, root) -> str:
        """The store's run folder name, ``<method>-Q<q>-s<seed>-<key>``: the run's identity."""
        from rfstudy.study import keys

        return keys.run_dir(root, self.params, self.method, self.n_targets, self.seed).name

    def rank(self) -> float:
        return _COST_RANK.get(self.method, 1.0) * int(self.n_targets)


def launch_order(runs: dict[str, RunSpec], done=frozenset()) -> list[str]:
    """The run names of ``runs`` in the order they go to the workers: those of ``done`` (finished
    in the store: reused at once) first, then longest first (:meth:`RunSpec.rank`); among runs of
    equal rank, the first seed of every study before the second of any (then the order given).
    Runs of one study that differ only in the seed share a pre-trained model
    (:func:`rfstudy.study.pretraining.pretrained`), so side by side two workers would train the
    same one (one waits for the other's file); spread out, each trains another."""
    seen: dict[tuple, int] = {}
    nth = {}
    for n, s in runs.items():
        if n in done:
            continue
        group = (s.method, int(s.n_targets), s.params.digest())
        nth[n] = seen.get(group, 0)
        seen[group] = nth[n] + 1
    index = {n: i for i, n in enumerate(runs)}
    return sorted(runs, key=lambda n: (n not in done, -runs[n].rank(), nth.get(n, 0), index[n]))


def cores() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def limit_threads(torch_threads: int = 1) -> None:
    """torch intra-op threads of this process set to ``torch_threads``; NumPy/SciPy's BLAS as
    every other study process sets it (:func:`rfstudy.core.runtime.limit_threads`)."""
    import torch

    from rfstudy.core.runtime import limit_threads as limit_blas

    if torch.get_num_threads() != torch_threads:
        torch.set_num_threads(int(torch_threads))
    limit_blas()


def resolve(params, executor: str | None = None, scheduler: str | None = None) -> tuple[str, str]:
    """``(executor, scheduler address or "")`` from the arguments, the environment and ``params.run``."""
    name = executor or envvars.executor() or str(params.run.executor)
    if name not in EXECUTORS:
        raise ValueError(f"unknown executor {name!r}; known: {EXECUTORS}")
    address = scheduler if scheduler is not None else (str(params.run.scheduler) or envvars.scheduler())
    return name, address


# The cluster --------------------------------------------------------------------------------------
LOOPBACK = "127.0.0.1"   # the only interface a cluster started here listens on
_LOCAL: dict[str, Any] = {}     # this process's LocalCluster and Client (started once)
_CLIENTS: dict[str, Any] = {}   # Clients of existing schedulers, by address


def start_local_cluster(n_workers: int = 0):
    """A ``LocalCluster`` of ``n_workers`` single-threaded worker processes (0 = one per core),
    listening on the loopback interface only (its dashboard too) and with quiet logs; BLAS/OpenMP
    limited to one thread in every worker."""
    import logging

    from distributed import LocalCluster

    import dask

    n = int(n_workers) or cores()
    # Dask's default "pre-spawn" variables (OMP/MKL/OPENBLAS_NUM_THREADS=1) are written into this
    # process's os.environ, which would change torch's default threads here and in every notebook
    # kernel started afterwards (and so the sequential path's numbers): set them in the workers only.
    env = {"OPENBLAS_NUM_THREADS": "1", "RFSTUDY_BLAS_THREADS": "1", "MALLOC_TRIM_THRESHOLD_": "65536"}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": {}}):
        # one task per worker at a time; a worker that dies (out of memory) is replaced by its nanny
        # loopback only: the scheduler, the workers, their nannies and the dashboard listen on
        # 127.0.0.1 (":0" would serve the dashboard on every interface); tests/test_network.py
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host=LOOPBACK,
                            dashboard_address=f"{LOOPBACK}:0", silence_logs=logging.CRITICAL, env=env)


def client(n_workers: int = 0, address: str = ""):
    """A ``distributed.Client``: of the scheduler at ``address``, else of this process's own
    ``LocalCluster`` (started on first use with ``n_workers``, kept for later studies, closed at exit)."""
    from distributed import Client

    if address:
        c = _CLIENTS.get(address)
        if c is None or c.status not in ("running", "connecting"):
            c = _CLIENTS[address] = Client(address, set_as_default=False)
        return c
    c = _LOCAL.get("client")
    if c is None or c.status not in ("running", "connecting"):
        cluster = start_local_cluster(n_workers)
        c = Client(cluster, set_as_default=False)
        _LOCAL.update(cluster=cluster, client=c)
    return c


def shutdown() -> None:
    """Close this process's clients and its LocalCluster (also done at exit)."""
    for c in list(_CLIENTS.values()):
        try:
            c.close()
        except Exception:
            pass
    _CLIENTS.clear()
    _AHEAD.clear()
    c, cluster = _LOCAL.pop("client", None), _LOCAL.pop("cluster", None)
    for obj in (c, cluster):
        if obj is not None:
            try:
                obj.close()
            except Exception:
                pass


atexit.register(shutdown)


# One run, wherever it executes --------------------------------------------------------------------
def study_threads(params) -> int:
    """The torch intra-op threads a run computes with: ``run.torch_threads``, or (0) this
    process's current torch threads (torch's default unless changed). The learned methods' numbers depend on it at float rounding (MKL's
    matrix products split their work by thread), so a Dask worker uses the same count as the
    sequential path would, and the tables are bit-identical."""
    import torch

    return int(params.run.torch_threads) or torch.get_num_threads()


def _execute_one(spec: RunSpec, root: str, force: bool, force_token: str | None,
                 progress: bool | str, threads: int) -> tuple[pd.DataFrame, dict]:
    """Run ``spec`` through the store (in a worker: ``threads`` > 0 torch threads, BLAS one;
    in this process: ``threads`` = 0); returns the table and its store attributes (status,
    run_dir, key, resumed_from)."""
    from rfstudy.study import pretraining, store
    from rfstudy.study.closed_loop import COLUMNS, ClosedLoop

    limit = threads > 0
    if limit:
        limit_threads(threads)
    saved = os.environ.get(store.FORCE_ENV)
    if force_token:   # the force token of `regenerate --force`, handed to the worker
        os.environ[store.FORCE_ENV] = force_token
    try:
        def make_loop():
            return ClosedLoop(spec.params, spec.method, spec.n_targets, spec.seed)

        # a finished result is reused only with every documented column (rfstudy.study.store.result_problem);
        # the pre-trained models of ddpm_plus / cnn_plus are shared through the results folder
        with pretraining.shared_in(root):
            if limit:   # a worker: the run's per-block progress goes to its run.log only
                with open(os.devnull, "w") as sink:
                    table = store.execute(make_loop, params=spec.params, method=spec.method,
                                          n_targets=spec.n_targets, seed=spec.seed, root=root, force=force,
                                          progress=False, stream=sink, required_columns=tuple(COLUMNS))
            else:
                table = store.execute(make_loop, params=spec.params, method=spec.method,
                                      n_targets=spec.n_targets, seed=spec.seed, root=root, force=force,
                                      progress=progress, required_columns=tuple(COLUMNS))
    finally:
        if force_token:
            if saved is None:
                os.environ.pop(store.FORCE_ENV, None)
            else:
                os.environ[store.FORCE_ENV] = saved
    attrs = dict(table.attrs.get("store", {}))
    table.attrs = {}
    return table, attrs


#: futures of runs submitted ahead (``execute_runs(..., wait=False)``), by task key: held here so
#: that Dask keeps each task (and its result) until a later ``execute_runs`` of the same run collects it
_AHEAD: dict[str, Any] = {}


def execute_runs(specs: Sequence[RunSpec], *, root, executor: str | None = None,
                 scheduler: str | None = None, workers: int | None = None, force: bool = False,
                 progress: bool | str = True, stream: TextIO | None = None,
                 label: str = "study", wait: bool = True) -> list[tuple[pd.DataFrame, dict]]:
    """Execute every run of ``specs`` and return ``(table, store attributes)`` per spec, in order.

    ``executor``, ``scheduler``, ``workers``: default ``run.executor``, ``run.scheduler`` (or
    ``RFSTUDY_SCHEDULER``) and ``run.workers`` of the first spec's parameters. Specs naming the
    same run (same store folder) are executed once. ``progress``: one bar (or log line per run)
    for the study on the Dask path; the store's per-run progress on the sequential path.

    ``wait=False`` (Dask only; the sequential path does nothing then and returns ``[]``) submits
    the runs and returns at once: a later call with the same runs finds their tasks in flight (a
    task's key is its run's identity, so the scheduler shares it, also with another process's
    client) instead of queueing them behind a barrier. This is how a notebook puts all of its
    studies on the cluster before it waits for the first (:func:`rfstudy.study.runner.submit_studies`).
    """
    from rfstudy.study import store
    from rfstudy.core.progress import RunProgress

    specs = list(specs)
    if not specs:
        return []
    p0 = specs[0].params
    name, address = resolve(p0, executor, scheduler)
    root = str(Path(root))
    token = os.environ.get(store.FORCE_ENV, "").strip() or None
    mode = {True: "auto", False: "off"}.get(progress, progress)
    stream = stream if stream is not None else sys.stderr
    names = [s.run_name(root) for s in specs]
    unique: dict[str, RunSpec] = {}
    for n, s in zip(names, specs):
        unique.setdefault(n, s)
    if name == "sequential":
        if not wait:
            return []
        done: dict[str, tuple[pd.DataFrame, dict]] = {}
        for n in names:
            if n not in done:
                done[n] = _execute_one(unique[n], root, force, None, progress, 0)
        return [(done[n][0].copy(), dict(done[n][1])) for n in names]

    from distributed import as_completed

    c = client(int(p0.run.workers if workers is None else workers), address)
    n_workers = len(c.scheduler_info().get("workers", {})) or "?"
    order = launch_order(unique, done={n for n in unique if (Path(root) / "runs" / n / store.RESULT_NAME).is_file()})
    threads = study_threads(p0)
    force_tag = token or (f"force-{time.time_ns()}" if force else "")
    futures = {}
    for i, n in enumerate(order):
        # the task's key is the run's identity (plus a force token): a run submitted twice is one task
        key = f"rfstudy-run-{n}" + (f"-{force_tag}" if force_tag else "")
        fut = _AHEAD.pop(key, None) if wait else None
        if fut is None:
            fut = c.submit(_execute_one, unique[n], root, force, token, False, threads, key=key,
                           priority=len(order) - i)
        futures[fut] = n
        if not wait:
            _AHEAD[key] = fut
    if not wait:
        return []
    results: dict[str, tuple[pd.DataFrame, dict]] = {}
    with RunProgress(len(order), f"{label}: {len(order)} runs on {n_workers} Dask worker(s)",
                     mode=mode, stream=stream, unit="run", every=1) as bar:
        try:
            for fut in as_completed(list(futures), loop=c.loop):
                n = futures[fut]
                table, attrs = fut.result()     # re-raises a run's exception here
                results[n] = (table, attrs)
                bar.update(1, note=f"{unique[n].label} {attrs.get('status', 'done')}")
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
    return [(results[n][0].copy(), dict(results[n][1])) for n in names]


def _run_states(dask_scheduler) -> dict[str, str]:       # runs on the scheduler (run_on_scheduler)
    return {str(k): ts.state for k, ts in dask_scheduler.tasks.items() if str(k).startswith("rfstudy-run-")}


class RunWatcher:
    """Progress of every closed-loop run on a scheduler, for the terminal of ``regenerate`` (the
    notebooks' own progress stays inside the executed notebooks): a thread that asks the scheduler
    every ``interval`` seconds which study runs it holds and prints one line per run that
    finished, ``run i/n done: <method> Q=<q> seed=<s> (elapsed, ETA)``. ``n`` counts every run
    the scheduler has been given so far (a notebook submits all of its runs before it waits).
    On a terminal (``live``: default, when the stream is a TTY) the lines become one live bar,
    redrawn in place (``[#####.....] i/n runs, last: ...``); :meth:`newline` ends it before
    anything else is printed."""

    def __init__(self, address: str, stream=None, interval: float = 2.0, live: bool | None = None):
        import threading

        self.address, self.stream, self.interval = address, stream or sys.stdout, float(interval)
        if live is None:
            isatty = getattr(self.stream, "isatty", None)
            live = bool(isatty and isatty())
        self.live = bool(live)
        self._open = False                      # a live bar is on the current line
        self.last: tuple | None = None          # (i, n, what, run, elapsed, eta) of the last finished run
        self.seen: dict[str, str] = {}
        self.finished: set[str] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="rfstudy-run-watcher", daemon=True)
        self.t0 = time.monotonic()

    def __enter__(self) -> "RunWatcher":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.newline()

    def newline(self) -> None:
        """End the live bar's line (nothing when no bar is showing), so the next print starts clean."""
        with self._lock:
            if self._open:
                self.stream.write("\n")
                self.stream.flush()
                self._open = False

    def emit(self, lines: list[str]) -> None:
        """Show what :meth:`poll` found: the lines, or on a terminal the live bar redrawn in place."""
        if not lines:
            return
        if not self.live:
            for line in lines:
                print(line, file=self.stream, flush=True)
            return
        from rfstudy.core.progress import hms

        i, n, what, run, elapsed, eta = self.last
        k = int(round(20 * i / max(n, 1)))
        with self._lock:
            self.stream.write(f"\r    [{'#' * k}{'.' * (20 - k)}] {i}/{n} runs, last {what}: {run} "
                              f"({hms(elapsed)} elapsed, ETA {hms(eta)})\x1b[K")
            self.stream.flush()
            self._open = True

    def reset(self) -> None:
        """Count from here (a new notebook): runs already finished are not counted again."""
        self.newline()
        with self._lock:
            self.finished |= set(self.seen)
            self.seen = {}
            self.t0 = time.monotonic()

    @staticmethod
    def describe(key: str) -> str:
        """``rfstudy-run-<method>-Q<q>-s<seed>-<key>[-force...]`` -> ``<method> Q=<q> seed=<seed>``."""
        import re

        m = re.match(r"rfstudy-run-(.+)-Q(\d+)-s(\d+)-[0-9a-f]+", key)
        return f"{m.group(1)} Q={m.group(2)} seed={m.group(3)}" if m else key

    def poll(self, states: dict[str, str]) -> list[str]:
        """The lines for one look at the scheduler's ``states`` (key -> task state)."""
        from rfstudy.core.progress import hms

        lines = []
        with self._lock:
            for k, s in states.items():
                if k not in self.finished:
                    self.seen.setdefault(k, s)
            done = {k for k in self.seen if states.get(k, "memory") in ("memory", "erred")}   # gone: read and released
            for k in sorted(done - self.finished):
                self.finished.add(k)
                i = len([x for x in self.seen if x in self.finished])
                n = len(self.seen)
                elapsed = time.monotonic() - self.t0
                eta = elapsed / i * (n - i)
                what = "failed" if states.get(k) == "erred" else "done"
                self.last = (i, n, what, self.describe(k), elapsed, eta)
                lines.append(f"    run {i}/{n} {what}: {self.describe(k)} ({hms(elapsed)} elapsed, ETA {hms(eta)})")
        return lines

    def _loop(self) -> None:
        from distributed import Client

        try:
            c = Client(self.address, timeout=30, set_as_default=False)
        except Exception:     # no progress is better than a failed regenerate
            return
        try:
            while not self._stop.wait(self.interval):
                try:
                    states = c.run_on_scheduler(_run_states)
                except Exception:
                    continue
                self.emit(self.poll(states))
        finally:
            c.close()


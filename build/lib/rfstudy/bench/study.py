"""Study throughput of the Dask executor against the sequential path, and the paper profile's
projected wall time on P cores.

``python -m rfstudy.bench study [--profile quick] [--blocks 0] [--workers 0] [--project paper]
[--no-throughput] [--no-projection] [--set KEY=VALUE ...]``

1. *Throughput* (same run, side by side): the closed-loop study of notebook 05 on ``--profile``
   (every method of ``run.methods`` x Q values x seeds), once on the sequential path (this
   process, torch's threads as the study uses them) and once on a fresh Dask ``LocalCluster`` of
   ``--workers`` processes (0 = one per core), each run in a new results folder, so both compute
   every run. Prints both wall times, their ratio, the load average before/after (the machine is
   shared: only the ratio of this one run means anything) and whether the two tables are
   bit-identical (``time_*`` columns aside). ``--blocks B`` shortens the runs to B blocks (B/2
   training) for a quicker check; 0 keeps the profile's L.
2. *Projection* of ``--project`` (default paper): per-block costs of every method at that
   profile's sizes, measured here with one torch thread (:func:`rfstudy.bench.cost.measure`, the
   cost a single-threaded Dask worker pays), give each run's cost
   ``L_train t_train + (L - L_train) t_infer`` (all Q priced at Q = scene.n_targets). The runs of
   ``regenerate`` come in four batches, each finished before the next starts (notebook 04's
   tracked study and its beam policies, notebook 05's study and its second study; runs already
   computed by an earlier batch are reused). Each batch is scheduled longest-run-first on P
   single-threaded workers (LPT list scheduling; no batch finishes before its longest run), and
   the wall time is the sum over batches, printed for P = 1, 2, 16 and 64; next to it the wall
   time of ``regenerate --notebook-jobs 4``, where the notebooks run side by side and each
   submits all of its studies first (:func:`rfstudy.study.runner.submit_studies`): one LPT pool of all
   runs, bounded below by the longest run instead of one longest run per batch.
"""
from __future__ import annotations

import argparse
import heapq
import os
import tempfile
import time
from pathlib import Path


def _load() -> str:
    la = os.getloadavg()
    return f"{la[0]:.2f} {la[1]:.2f} {la[2]:.2f}"


def lpt_makespan(costs, workers: int) -> float:
    """Wall time of running jobs of ``costs`` seconds on ``workers`` identical workers, longest
    first, each job to the worker that frees up first (at least the longest job)."""
    costs = sorted((float(c) for c in costs), reverse=True)
    if not costs:
        return 0.0
    free = [0.0] * max(1, int(workers))
    heapq.heapify(free)
    for c in costs:
        heapq.heappush(free, heapq.heappop(free) + c)
    return max(free)


def paper_batches(params) -> list[list[tuple[str, int, int, str]]]:
    """The runs ``regenerate`` executes on ``params``, as batches of (method, Q, seed, variant):
    notebook 04 (its tracked study of ddpm and kf at Q = scene.n_targets, then the fixed, random
    and oracle policies on the first seed), notebook 05 (every method of run.methods +
    run.extra_methods x Q x seed, then the second study at Q = scene.n_targets). A run already in an earlier batch is not repeated."""
    from rfstudy.study.runner import study_q_values

    q, seeds = int(params.scene.n_targets), [int(s) for s in params.seeds]
    methods = list(params.run.methods) + list(params.run.extra_methods)   # notebook 05 draws both
    shown = [m for m in ("ddpm", "kf") if m in methods]
    batches = [
        [(m, q, s, "main") for m in shown for s in seeds],
        [(m, q, seeds[0], pol) for m in shown for pol in ("fixed", "random", "oracle")],
        [(m, qq, s, "main") for m in methods for qq in study_q_values(params) for s in seeds],
        [(m, q, s, "second") for m in methods for s in seeds],
    ]
    seen, out = set(), []
    for b in batches:
        new = [r for r in b if r not in seen]
        seen.update(new)
        out.append(new)
    return out


def throughput(params, *, workers: int, stream=None) -> dict:
    """Wall time of the closed-loop study on the sequential path and on a fresh LocalCluster."""
    import pandas as pd

    from rfstudy.study import executor as ex
    from rfstudy.study import runner

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        la0 = _load()
        t0 = time.perf_counter()
        seq = runner.run_study(params, out=Path(tmp) / "seq", executor="sequential", progress=False)
        out["sequential_s"] = time.perf_counter() - t0
        la1 = _load()
        t0 = time.perf_counter()
        cluster = ex.start_local_cluster(workers)
        out["cluster_start_s"] = time.perf_counter() - t0
        try:
            n_workers = len(cluster.workers)
            dask = runner.run_study(params, out=Path(tmp) / "dask", executor="dask",
                                    scheduler=cluster.scheduler_address, progress="log")
        finally:
            ex.shutdown()
            cluster.close()
        out["dask_s"] = time.perf_counter() - t0
        la2 = _load()
        cols = [c for c in seq.columns if not c.startswith("time_")]
        try:
            pd.testing.assert_frame_equal(seq[cols], dask[cols], check_exact=True)
            out["identical"] = True
        except AssertionError:
            out["identical"] = False
    out.update(load_before=la0, load_between=la1, load_after=la2, n_workers=n_workers,
               n_runs=len(seq.groupby(["method", "Q", "seed"])), threads=ex.study_threads(params))
    return out


def projection(params, *, q: int | None = None, methods=None) -> dict:
    """Per-run costs of every method at ``params``' sizes with one torch thread, and the
    projected wall time of :func:`paper_batches` on 1, 2, 16 and 64 workers."""
    import torch

    from rfstudy.bench.cost import measure, project

    q = int(q or params.scene.n_targets)
    methods = list(methods or list(params.run.methods) + list(params.run.extra_methods))
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        per_run = {}
        for m in methods:
            meas = measure(params, m, q, n_train=3, n_late=2, n_infer=3)
            per_run[m] = {"t_train": meas["t_train"], "t_infer": meas["t_infer"],
                          "per_run_s": project(params, meas)["per_run_s"]}
            print(f"  {m:8s} t_train {meas['t_train']:8.4f} s  t_infer {meas['t_infer']:8.4f} s  "
                  f"one run {per_run[m]['per_run_s'] / 3600:7.2f} h (1 thread)", flush=True)
    finally:
        torch.set_num_threads(old)
    batches = paper_batches(params)
    walls = {}
    for p in (1, 2, 16, 64):
        walls[p] = sum(lpt_makespan([per_run[r[0]]["per_run_s"] for r in b if r[0] in per_run], p)
                       for b in batches)
    # regenerate --notebook-jobs 4 with every notebook submitting all of its studies first
    # (runner.submit_studies): no barrier between batches, one LPT pool of all runs
    together = {p: lpt_makespan([per_run[r[0]]["per_run_s"] for b in batches for r in b if r[0] in per_run], p)
                for p in walls}
    longest = max(v["per_run_s"] for v in per_run.values())
    return {"per_run": per_run, "batches": [len(b) for b in batches], "walls": walls, "together": together,
            "longest_s": longest}


def main(argv=None) -> int:
    from rfstudy.study import executor as ex
    from rfstudy.core.params import load, parse_overrides

    ap = argparse.ArgumentParser(prog="python -m rfstudy.bench study", description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="quick", help="profile of the throughput measurement (default quick)")
    ap.add_argument("--blocks", type=int, default=0, help="shorten every run to this many blocks (0: the profile's L)")
    ap.add_argument("--workers", type=int, default=0, help="LocalCluster workers (0 = one per core)")
    ap.add_argument("--project", default="paper", help="profile whose wall time is projected (default paper)")
    ap.add_argument("--no-throughput", action="store_true")
    ap.add_argument("--no-projection", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a parameter")
    args = ap.parse_args(argv)
    sets = parse_overrides("; ".join(args.set))
    if not args.no_throughput:
        params = load(args.profile, **sets)
        if args.blocks:
            params = params.with_overrides(**{"system.n_blocks": args.blocks,
                                              "system.n_train_blocks": max(1, args.blocks // 2)})
        s = params.system
        print(f"study throughput: profile {params.profile}, L = {s.n_blocks} (L_train {s.n_train_blocks}), "
              f"methods {list(params.run.methods)}, Q {runner_q(params)}, seeds {list(params.seeds)}; "
              f"{ex.cores()} cores; load average {_load()} at start", flush=True)
        r = throughput(params, workers=args.workers)
        print(f"  sequential (this process, {r['threads']} torch thread(s)): {r['sequential_s']:8.1f} s  "
              f"(load average after: {r['load_between']})")
        print(f"  Dask LocalCluster, {r['n_workers']} worker processes x 1 task, {r['threads']} torch thread(s) "
              f"each: {r['dask_s']:8.1f} s including {r['cluster_start_s']:.1f} s cluster start "
              f"(load average after: {r['load_after']})")
        print(f"  throughput ratio Dask / sequential: {r['sequential_s'] / r['dask_s']:.2f}x over {r['n_runs']} runs; "
              f"tables bit-identical: {r['identical']}", flush=True)
    if not args.no_projection:
        pp = load(args.project, **sets)
        s = pp.system
        print(f"projection: profile {pp.profile}, L = {s.n_blocks} (L_train {s.n_train_blocks}), per-block costs "
              f"at Q = {pp.scene.n_targets} with 1 torch thread; load average {_load()}", flush=True)
        pr = projection(pp)
        print(f"  runs per batch (04 tracked, 04 policies, 05 study, 05 second study): {pr['batches']} "
              f"= {sum(pr['batches'])}; longest run {pr['longest_s'] / 3600:.2f} h")
        print("  single-threaded workers: batches one after another (regenerate) | all runs submitted at once "
              "(regenerate --notebook-jobs 4)")
        for p, w in pr["walls"].items():
            print(f"  {p:3d} workers: {w / 3600:8.2f} h | {pr['together'][p] / 3600:8.2f} h")
    return 0


def runner_q(params):
    from rfstudy.study.runner import study_q_values

    return study_q_values(params)


if __name__ == "__main__":
    raise SystemExit(main())

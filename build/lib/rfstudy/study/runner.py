"""The study over (method, Q, seed): every closed loop of :class:`rfstudy.study.closed_loop.ClosedLoop`
(Algorithm 1 for one tracker) run through the store, on Dask or in this process, and the combined
tables. ``ClosedLoop``, ``COLUMNS``, ``TABLE_NAME`` and ``parse_list`` are importable from here too.
"""
from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np
import pandas as pd

from rfstudy.estimators.metrics import band95

from rfstudy.core import runtime
from rfstudy.study.closed_loop import COLUMNS, TABLE_NAME, ClosedLoop, parse_list  # noqa: F401  (public here too)

# The study over (method, Q, seed) ----------------------------------------------------------------
def study_q_values(params) -> list[int]:
    """The Q values of a study: ``scene.q_values`` plus ``scene.n_targets`` (the over-blocks figure)."""
    return sorted({int(q) for q in params.scene.q_values} | {int(params.scene.n_targets)})


def run_study(params, *, out, methods=None, q_values=None, seeds=None, force: bool = False,
              progress: bool | str = True, table_name: str = TABLE_NAME, executor: str | None = None,
              scheduler: str | None = None) -> pd.DataFrame:
    """Run every (method, Q, seed) closed loop through :func:`rfstudy.study.store.execute` and write the
    combined table.

    Parameters
    ----------
    params : rfstudy.core.params.Params.
    out : results folder (``rfstudy.plots.output_dir``); runs are kept under ``out/runs/`` by the
        store, the combined table goes to ``out/tables/<table_name>.parquet`` with
        ``<table_name>.meta.json`` next to it (profile, parameter hash, seeds, package versions,
        git commit), both written atomically.
    methods : default ``params.run.methods``.
    q_values : default :func:`study_q_values`.
    seeds : default ``params.seeds``.
    force : recompute runs even when the store has them.
    progress : ``True``/``"auto"``, ``"bar"``, ``"log"``, ``False``: on the Dask path one bar (or
        one log line per finished run) for the study, on the sequential path the store's per-run progress.
    executor : ``dask`` | ``sequential``; default ``run.executor`` (or ``RFSTUDY_EXECUTOR``). See
        :mod:`rfstudy.study.executor`: the table is bit-identical either way (``time_*`` columns aside).
    scheduler : address of a running Dask scheduler; default ``run.scheduler``, else
        ``RFSTUDY_SCHEDULER`` (set by ``regenerate``), else a LocalCluster of this process.

    Returns
    -------
    The combined tidy table (one row per seed, Q, method, block).
    """
    return run_studies([dict(params=params, methods=methods, q_values=q_values, seeds=seeds,
                             table_name=table_name)], out=out, force=force, progress=progress,
                       executor=executor, scheduler=scheduler)[0]


def run_studies(studies, *, out, force: bool = False, progress: bool | str = True,
                executor: str | None = None, scheduler: str | None = None) -> list[pd.DataFrame]:
    """Several studies at once: their runs are executed together (on Dask, as one set of tasks,
    so e.g. notebook 04's beam policies run side by side), then each study's table is written
    as :func:`run_study` writes it. ``studies``: a list of dicts with ``params`` and optionally
    ``methods``, ``q_values``, ``seeds``, ``table_name`` (the keywords of :func:`run_study`).
    Returns the tables in the order of ``studies``."""
    from rfstudy.study import executor as ex

    plans = _plan(studies)
    if not plans:
        return []
    p0 = plans[0][0]
    force = bool(force)  # the store also reads RFSTUDY_FORCE (a token per `regenerate --force`)
    name, _ = ex.resolve(p0, executor, scheduler)
    if name == "sequential":
        runtime.apply_torch_threads(p0)
    out = Path(out)
    t0 = time.perf_counter()
    all_specs = [s for plan in plans for s in plan[5]]
    label = ", ".join(plan[4] for plan in plans)
    results = ex.execute_runs(all_specs, root=out, executor=executor, scheduler=scheduler, force=force,
                              progress=progress, label=label if len(label) <= 60 else f"{len(plans)} studies")
    wall = round(time.perf_counter() - t0, 3)
    tables_out, i = [], 0
    for params, methods, q_values, seeds, table_name, specs in plans:
        chunk, i = results[i:i + len(specs)], i + len(specs)
        tables = [t for t, _ in chunk]
        runs = [{"method": s.method, "Q": s.n_targets, "seed": s.seed, **attrs}
                for s, (_, attrs) in zip(specs, chunk)]
        tables_out.append(_write_study(params, out, tables, runs, methods=methods, q_values=q_values,
                                       seeds=seeds, table_name=table_name, wall_s=wall, executor=name))
    return tables_out


def submit_studies(studies, *, out, executor: str | None = None, scheduler: str | None = None) -> int:
    """Put the runs of ``studies`` (as for :func:`run_studies`) on the Dask cluster and return at
    once, so that a notebook's later studies do not wait behind its first one: the
    :func:`run_study` / :func:`run_studies` calls that follow collect the same tasks (the run's
    identity is the task's key; see :func:`rfstudy.study.executor.execute_runs`). With
    ``regenerate --notebook-jobs N`` the notebooks also share one scheduler, so every run of a
    profile can be in flight at once and the wall time tends to the longest run's. Returns the
    number of runs submitted (0 on the sequential path, where this does nothing). Runs are
    recomputed only under ``regenerate --force``'s token (``RFSTUDY_FORCE``)."""
    from rfstudy.study import executor as ex

    plans = _plan(studies)
    if not plans:
        return 0
    name, _ = ex.resolve(plans[0][0], executor, scheduler)
    if name == "sequential":
        return 0
    specs = [s for plan in plans for s in plan[5]]
    ex.execute_runs(specs, root=Path(out), executor=executor, scheduler=scheduler, progress=False, wait=False)
    return len({s.run_name(out) for s in specs})


def _plan(studies) -> list[tuple]:
    """``(params, methods, q_values, seeds, table_name, specs)`` of every study (defaults filled in)."""
    from rfstudy.study import executor as ex
    from rfstudy.trackers import METHODS

    plans = []
    for st in studies:
        params = st["params"]
        methods = list(params.run.methods if st.get("methods") is None else st["methods"])
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown method(s) {unknown}; known: {sorted(METHODS)}")
        q_values = study_q_values(params) if st.get("q_values") is None else [int(q) for q in st["q_values"]]
        seeds = [int(s) for s in (params.seeds if st.get("seeds") is None else st["seeds"])]
        specs = [ex.RunSpec(params, method, q, seed) for method in methods for q in q_values for seed in seeds]
        plans.append((params, methods, q_values, seeds, str(st.get("table_name") or TABLE_NAME), specs))
    return plans


def _write_study(params, out: Path, tables, runs, *, methods, q_values, seeds, table_name, wall_s,
                 executor) -> pd.DataFrame:
    from rfstudy.core import safeio
    from rfstudy.study import store
    from rfstudy.study import keys

    table = pd.concat(tables, ignore_index=True)
    table["phase"] = pd.Categorical(table["phase"].astype(str), categories=["training", "inference"])
    meta = {
        "profile": params.profile, "params_source": params.source, "params_digest": params.digest(),
        "methods": methods, "q_values": q_values, "seeds": seeds, "policy": str(params.beams.policy),
        "n_rows": int(len(table)), "columns": {c: COLUMNS.get(c, "tracker diagnostic") for c in table.columns},
        "runs": runs, "code_version": keys.code_version(), "git_commit": store.git_commit(),
        "versions": store.versions(), "python": platform.python_version(), "host": platform.node(),
        "wall_s": wall_s, "executor": executor, "parameters": params.to_dict(),
    }
    tables_dir = out / "tables"
    tables_dir.mkdir(parents=True, exist_ok=True)
    safeio.remove_stale_temps(tables_dir)       # of a writer that was killed (never a live one's)
    path = tables_dir / f"{table_name}.parquet"
    safeio.atomic_write(path, lambda f: table.to_parquet(f, index=False))   # unique temp name
    safeio.write_text(tables_dir / f"{table_name}.meta.json", json.dumps(meta, indent=1, default=str))
    return table


def load_study(out, *, table_name: str = TABLE_NAME) -> tuple[pd.DataFrame, dict]:
    """Read back the combined table and its metadata written by :func:`run_study`."""
    tables_dir = Path(out) / "tables"
    table = pd.read_parquet(tables_dir / f"{table_name}.parquet")
    meta = json.loads((tables_dir / f"{table_name}.meta.json").read_text())
    return table, meta


def summarise(table: pd.DataFrame, *, phase: str = "inference",
              metrics=("rsse_angle_deg", "rsse_distance_m", "gospa")) -> pd.DataFrame:
    """Average of each metric over the blocks of ``phase`` per (method, Q, seed), then mean,
    standard error and the half-width of the 95 % Student t interval (``<metric>_ci95``,
    :func:`rfstudy.estimators.metrics.band95`) over seeds: one row per (method, Q)."""
    if phase not in ("training", "inference", "all"):
        raise ValueError(f"unknown phase {phase!r}")
    t = table if phase == "all" else table[table["phase"].astype(str) == phase]
    per_seed = t.groupby(["method", "Q", "seed"], observed=True)[list(metrics)].mean()
    g = per_seed.groupby(["method", "Q"], observed=True)
    mean = g.mean()
    n = g.size().to_numpy()
    std = g.std(ddof=1).fillna(0.0)
    sem = std / np.sqrt(n)[:, None]                                              # 0 with one seed
    ci = pd.DataFrame(band95(std.to_numpy(), n[:, None]), index=std.index, columns=std.columns)
    res = mean.join(sem.add_suffix("_sem")).join(ci.add_suffix("_ci95")).join(g.size().rename("n_seeds"))
    return res.reset_index()

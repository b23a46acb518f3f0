"""The closed loop of Algorithm 1 for any tracker, and the study over (method, Q, seed).

One :class:`ClosedLoop` drives one tracker (DDPM, CNN, KF, MUSIC, ESPRIT, or any
:class:`~rfstudy.trackers.base.Tracker` registered in :data:`rfstudy.trackers.METHODS`) through
the blocks of Algorithm 1. Per block l:

1. simulate the block (:func:`rfstudy.scene.simulate_block`): X_l from the current beams and
   powers (Algorithm 1 line 5; symbols from the stream ``[seed, 1, l]``) and the echo R_l
   (eq:vector-echo-mono-dopp; noise from ``[seed, 2, l]``),
2. advance the scene to block l+1 (its evolution never depends on the beams),
3. the driver loop (:func:`rfstudy.loop.step`): ``tracker.observe`` (R_l; the true state of block
   l only in training blocks l < L_train), ``tracker.predict`` the state of block l+1 (K samples)
   and, in training blocks, ``tracker.learn(truth_{l+1})``,
4. select the beams of block l+1 (eq:beam-score averaged over the K samples, top-M_s, equal power
   P_Tx/M_s; Algorithm 1 lines 15-16) under ``params.beams.policy``,
5. score the prediction against truth_{l+1} (rfstudy.metrics) and append the result row.

Common random numbers (:mod:`rfstudy.seeds`): the scene's evolution draws only from its own
generators built from the seed, and the symbols and noise come from per-block streams keyed by
(seed, l); so every method sees the same trajectories, reflectivities, clutter and noise draws,
and two methods' echoes differ only through their beams.

Result rows are tidy (one per block): see :data:`COLUMNS`. Columns starting with ``time_`` are
wall-clock measurements, the only columns that are not bit-reproducible.
"""
from __future__ import annotations

import json
import platform
import time
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd

from rfstudy import loop, runtime, seeds
from rfstudy.array import steering
from rfstudy.beams import POLICIES, BeamSelector
from rfstudy.echo import equal_powers
from rfstudy.metrics import SCORE_COLUMNS
from rfstudy.scene import Scene, initial_beams, simulate_block
from rfstudy.trackers import make_tracker
from rfstudy.types import TargetState

# Documented columns of a result row (tracker diagnostics follow as ``diag_<name>``).
COLUMNS: dict[str, str] = {
    "seed": "scene seed",
    "Q": "number of targets",
    "method": "tracker name (rfstudy.trackers.METHODS)",
    "policy": "beam policy (params.beams.policy)",
    "block": "l, 0-based; the row scores the prediction of block l+1 made at the end of block l",
    "phase": "training (l < L_train) | inference",
    "rsse_angle_deg": "RSSE of angles [deg] under the method's own scoring (by index if it keeps identities, else by assignment)",
    "rsse_distance_m": "RSSE of distances [m], same scoring",
    "rsse_angle_deg_index": "RSSE of angles, target q against output q",
    "rsse_distance_m_index": "RSSE of distances, by index",
    "rsse_angle_deg_assign": "RSSE of angles under the optimal assignment (eq:per-target-loss-split)",
    "rsse_distance_m_assign": "RSSE of distances under that assignment",
    "gospa": "GOSPA total (metrics.gospa_c_deg, metrics.gospa_p, alpha = 2)",
    "gospa_loc": "GOSPA localisation part", "gospa_missed": "GOSPA missed part", "gospa_false": "GOSPA false part",
    "beams": "codebook indices probed in block l (comma-separated, best score first)",
    "next_beams": "codebook indices chosen for block l+1",
    "beam_hit_rate": "fraction of the Q targets of block l whose nearest codebook beam was probed in block l",
    "illumination_db": "mean over targets of sum_m (P_m/P_Tx)|a_t(theta_q)^H v_m|^2 in block l, dB",
    "echo_dbm": "mean received power of R_l per rx antenna per slot [dBm]",
    "target_echo_dbm": "same for the target part of R_l alone (no clutter, no noise) [dBm]",
    "true_angles_deg": "true angles of block l+1 [deg], comma-separated (exact repr)",
    "true_distances_m": "true distances of block l+1 [m]",
    "est_angles_deg": "predicted point estimate of block l+1 [deg] (Prediction.point())",
    "est_distances_m": "predicted distances of block l+1 [m]",
    "time_observe_s": "wall time of tracker.observe [s]",
    "time_predict_s": "wall time of tracker.predict [s]",
    "time_learn_s": "wall time of tracker.learn [s] (0 in inference)",
    "time_s": "wall time the method spent in this block (observe + predict + learn) [s]",
}

TABLE_NAME = "closed_loop"


def _fmt(values) -> str:
    """A 1-D array as an exact, comma-separated string (``repr`` of each float)."""
    return ",".join(repr(float(v)) for v in np.ravel(values))


def parse_list(column: Iterable[str], *, dtype=float) -> np.ndarray:
    """Inverse of the comma-separated list columns: an iterable of B strings -> ``(B, n)`` array."""
    return np.array([[dtype(v) for v in s.split(",")] if s else [] for s in column], dtype=dtype)


def _dbm(power_w: float) -> float:
    return float(10.0 * np.log10(max(power_w, 1e-300)) + 30.0)


class ClosedLoop:
    """One closed loop of Algorithm 1: one tracker, one scene, L blocks.

    Parameters
    ----------
    params : rfstudy.params.Params.
    method : a name of :data:`rfstudy.trackers.METHODS`.
    n_targets : Q.
    seed : the scene seed; the tracker is built with the same seed, and the symbols and noise of
        block l come from the streams ``[seed, 1, l]`` and ``[seed, 2, l]`` (:mod:`rfstudy.seeds`).

    Attributes
    ----------
    block : the next block to run, 0..L.
    done : True once all L blocks have run.
    rows : the result rows so far (dicts of Python scalars and strings).
    """

    def __init__(self, params, method: str, n_targets: int, seed: int):
        self.params = params
        self.method = str(method)
        self.n_targets = int(n_targets)
        self.seed = int(seed)
        self.policy = str(params.beams.policy)
        if self.policy not in POLICIES:
            raise ValueError(f"unknown beam policy {self.policy!r}; known: {POLICIES}")
        s = params.system
        self.n_blocks, self.n_train = int(s.n_blocks), int(s.n_train_blocks)
        self.selector = BeamSelector(params)
        self.scene = Scene(params, self.n_targets, seed=self.seed)
        self.tracker = make_tracker(self.method, params, self.n_targets, seed=self.seed)
        self.initial = np.asarray(initial_beams(params), dtype=int)
        self.beams = self.initial.copy()                       # v_{m,l}: codebook indices
        self.powers = equal_powers(params, len(self.beams))   # P_{m,l}
        self.block = 0
        self.rows: list[dict[str, Any]] = []
        # the last block's prediction and beam scores (for notebook 04; transient, not in state_dict)
        self.last_prediction = None
        self.last_scores = None

    # -- Algorithm 1 ------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.block >= self.n_blocks

    def step(self) -> dict[str, Any]:
        """Run block l = ``self.block`` of Algorithm 1; append and return its result row."""
        if self.done:
            raise RuntimeError(f"all {self.n_blocks} blocks have run")
        p, l = self.params, self.block
        training = l < self.n_train
        # 1. X_l from v_{m,l}, P_{m,l} and the echo R_l; clutter and noise draws shared by every method
        blk = simulate_block(self.scene, self.beams, self.powers, target_echo=True)
        illum = self._illumination(blk.truth, blk.vectors)
        # 2. advance the scene to block l+1 (never depends on the beams)
        self.scene.advance()
        nxt = self.scene.truth()
        # 3. observe, predict block l+1, learn from truth_{l+1} in training blocks (Algorithm 1 lines 6-27)
        st = loop.step(self.tracker, blk.observation(training), nxt)
        pred = st.prediction
        # 4. beams of block l+1 (Algorithm 1 lines 15-16)
        next_beams = self._next_beams(pred, nxt, l)
        self.last_prediction = pred
        # 5. score the prediction of block l+1
        row = {"seed": self.seed, "Q": self.n_targets, "method": self.method, "policy": self.policy,
               "block": l, "phase": "training" if training else "inference"}
        point = pred.point()
        row.update(self._score(nxt, point))
        row.update({
            "beams": ",".join(str(int(b)) for b in self.beams),
            "next_beams": ",".join(str(int(b)) for b in next_beams),
            "beam_hit_rate": illum["hit"], "illumination_db": illum["db"],
            "echo_dbm": _dbm(float(np.mean(np.abs(blk.echo) ** 2))),
            "target_echo_dbm": _dbm(float(np.mean(np.abs(blk.target_echo) ** 2))),
            "true_angles_deg": _fmt(np.degrees(nxt.angles)), "true_distances_m": _fmt(nxt.distances),
            "est_angles_deg": _fmt(np.degrees(point.angles)), "est_distances_m": _fmt(point.distances),
            "time_observe_s": st.time_observe_s, "time_predict_s": st.time_predict_s,
            "time_learn_s": st.time_learn_s, "time_s": st.time_s,
        })
        for k, v in self.tracker.diagnostics().items():
            row[f"diag_{k}"] = float(v)
        self.rows.append(row)
        self.beams = next_beams
        self.powers = equal_powers(p, len(next_beams))
        self.block += 1
        return row

    def run(self, n_blocks: int | None = None) -> pd.DataFrame:
        """Step ``n_blocks`` more blocks (default: to the end) and return :meth:`table`."""
        stop = self.n_blocks if n_blocks is None else min(self.n_blocks, self.block + int(n_blocks))
        while self.block < stop:
            self.step()
        return self.table()

    def table(self) -> pd.DataFrame:
        """The result rows so far as a tidy DataFrame (one row per block)."""
        df = pd.DataFrame(self.rows)
        if len(df):
            df["phase"] = pd.Categorical(df["phase"], categories=["training", "inference"])
        return df

    # -- pieces ------------------------------------------------------------------------------------
    def _next_beams(self, pred, nxt: TargetState, l: int) -> np.ndarray:
        # random: a stateless per-block generator, so nothing to checkpoint
        rng = seeds.random_beams_generator(self.seed, l) if self.policy == "random" else None
        beams, self.last_scores = self.selector.next_beams(self.policy, pred, nxt, fixed=self.initial, rng=rng)
        return beams

    def _illumination(self, truth: TargetState, V: np.ndarray) -> dict[str, float]:
        """Beam hit rate (the target's best codebook beam was probed) and the mean normalised
        illumination sum_m (P_m/P_Tx)|a_t(theta_q)^H v_m|^2 of the true targets of block l."""
        a_h = steering(truth.angles, V.shape[1]).conj()                  # a_t(theta_q)^H: (Q, N_t)
        illum = (np.abs(a_h @ V.T) ** 2) @ (self.powers / self.params.tx_power_w)   # (Q,)
        best = (np.abs(a_h @ self.selector.codebook.T) ** 2).argmax(axis=1)       # (Q,)
        hit = np.isin(best, self.beams).mean()
        return {"hit": float(hit), "db": float(10 * np.log10(max(illum.mean(), 1e-300)))}

    def _score(self, truth: TargetState, est: TargetState) -> dict[str, float]:
        """RSSE by index and by assignment, and GOSPA with its parts, of one block
        (:func:`rfstudy.metrics.score`); ``rsse_*`` follow the method's own scoring rule
        (docs/decisions.md, scoring: by index if it keeps identities, else by assignment)."""
        from rfstudy import metrics

        sc = metrics.score(truth.angles, est.angles, truth.distances, est.distances, self.params)
        out = {k: float(np.asarray(sc[k]).ravel()[0]) for k in SCORE_COLUMNS}
        suffix = "index" if self.tracker.keeps_identity else "assign"
        return {"rsse_angle_deg": out[f"rsse_angle_deg_{suffix}"],
                "rsse_distance_m": out[f"rsse_distance_m_{suffix}"], **out}

    # -- state ---------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything mutable: tracker, scene, beams, powers, block and rows (tensors and Python
        scalars only, so ``torch.load(..., weights_only=True)`` reads it)."""
        return {
            "method": self.method, "n_targets": self.n_targets, "seed": self.seed, "policy": self.policy,
            "block": self.block,
            "beams": [int(b) for b in self.beams], "powers": [float(x) for x in self.powers],
            "rows": [dict(r) for r in self.rows],
            "scene": self.scene.state_dict(),
            "tracker": self.tracker.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`; the loop then continues bit for bit."""
        for key in ("method", "n_targets", "seed", "policy"):
            if state[key] != getattr(self, key):
                raise ValueError(f"state of {key}={state[key]!r} does not fit this loop ({getattr(self, key)!r})")
        self.block = int(state["block"])
        self.beams = np.asarray(state["beams"], dtype=int)
        self.powers = np.asarray(state["powers"], dtype=float)
        self.rows = [dict(r) for r in state["rows"]]
        self.scene.load_state_dict(state["scene"])
        self.tracker.load_state_dict(state["tracker"])


# The study over (method, Q, seed) ----------------------------------------------------------------
def study_q_values(params) -> list[int]:
    """The Q values of a study: ``scene.q_values`` plus ``scene.n_targets`` (the over-blocks figure)."""
    return sorted({int(q) for q in params.scene.q_values} | {int(params.scene.n_targets)})


def run_study(params, *, out, methods=None, q_values=None, seeds=None, force: bool = False,
              progress: bool | str = True, table_name: str = TABLE_NAME, executor: str | None = None,
              scheduler: str | None = None) -> pd.DataFrame:
    """Run every (method, Q, seed) closed loop through :func:`rfstudy.store.execute` and write the
    combined table.

    Parameters
    ----------
    params : rfstudy.params.Params.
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
        :mod:`rfstudy.executor`: the table is bit-identical either way (``time_*`` columns aside).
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
    from rfstudy import executor as ex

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
    identity is the task's key; see :func:`rfstudy.executor.execute_runs`). With
    ``regenerate --notebook-jobs N`` the notebooks also share one scheduler, so every run of a
    profile can be in flight at once and the wall time tends to the longest run's. Returns the
    number of runs submitted (0 on the sequential path, where this does nothing). Runs are
    recomputed only under ``regenerate --force``'s token (``RFSTUDY_FORCE``)."""
    from rfstudy import executor as ex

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
    from rfstudy import executor as ex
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
    from rfstudy import safeio, store

    table = pd.concat(tables, ignore_index=True)
    table["phase"] = pd.Categorical(table["phase"].astype(str), categories=["training", "inference"])
    meta = {
        "profile": params.profile, "params_source": params.source, "params_digest": params.digest(),
        "methods": methods, "q_values": q_values, "seeds": seeds, "policy": str(params.beams.policy),
        "n_rows": int(len(table)), "columns": {c: COLUMNS.get(c, "tracker diagnostic") for c in table.columns},
        "runs": runs, "code_version": store.code_version(), "git_commit": store.git_commit(),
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
    """Average of each metric over the blocks of ``phase`` per (method, Q, seed), then mean and
    standard error over seeds: one row per (method, Q)."""
    if phase not in ("training", "inference", "all"):
        raise ValueError(f"unknown phase {phase!r}")
    t = table if phase == "all" else table[table["phase"].astype(str) == phase]
    per_seed = t.groupby(["method", "Q", "seed"], observed=True)[list(metrics)].mean()
    g = per_seed.groupby(["method", "Q"], observed=True)
    mean = g.mean()
    sem = g.std(ddof=1).fillna(0.0) / np.sqrt(g.size().to_numpy())[:, None]   # 0 with one seed
    res = mean.join(sem.add_suffix("_sem")).join(g.size().rename("n_seeds"))
    return res.reset_index()

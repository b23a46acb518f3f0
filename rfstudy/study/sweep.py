r"""The sensing-regime map of notebook 06: every method over (reflectivity offset x clutter), with
the echo-free references and the angle CRBs of :mod:`rfstudy.estimators.bounds` on the same blocks.

A *regime* is one pair (``system.reflectivity_offset_db``, ``clutter.total_power_dbm``) from the
profile's ``sweep`` section; every regime runs at Q = ``scene.n_targets`` over the profile's
seeds. The methods are ``run.methods + run.extra_methods + run.beyond_methods + sweep.clutter_methods``:
those named in ``sweep.fine_methods`` (the cheap ones) run at every offset of ``sweep.offsets_db``,
those of ``sweep.clutter_methods`` (clutter-aware estimators) there too but only in the regimes
with clutter, every other method at the offsets of ``sweep.coarse_offsets_db`` (on the paper
profile both grids are the same). Each regime is
one :func:`rfstudy.study.runner.run_study` call with exactly these two overrides, so its runs are
computed, resumed or reused by :mod:`rfstudy.study.store` like all others; where a regime coincides
with one of notebook 05 (offset 0 or +100 dB with the paper's clutter) its runs are reused.

On top of the runs, per regime, from the blocks' own data (no method is rerun):

* the echo-free references of :func:`rfstudy.study.diagnostics.reference_predictors` (``train-mean``
  by index, ``grid`` by assignment) on the same true states;
* per inference block of every method (every ``sweep.crb_every``-th one), the CRBs of the angles for the block's actual transmit
  matrix: the scene of the seed is re-simulated (its evolution never depends on the beams) and
  X_l rebuilt from the ``beams`` column by the runner's block simulator
  (:class:`rfstudy.sim.scene.BlockWalk`: equal powers, symbols ``[seed, 1, l]``); then :func:`rfstudy.estimators.bounds.receive_only_crb` and :func:`rfstudy.estimators.bounds.full_crb`, with
  the regime's clutter as known-covariance interference (``crb_rx_deg``, ``crb_full_deg``) and
  with noise only (``crb_rx_noise_deg``, ``crb_full_noise_deg``), and in the regimes with clutter
  :func:`rfstudy.estimators.bounds.fitted_clutter_crb`, the full bound with the clutter an unknown
  monostatic channel estimated from the block (``crb_fitted_deg``: nothing of the patches known but
  the structure ``doa.clutter_suppression: monostatic`` fits), each as the root-sum over the
  block's *lit* targets (those whose nearest codebook beam was probed), in degrees: the angle
  RSSE a perfect snapshot estimator would reach on them.

:func:`run_sweep` writes one tidy table ``tables/<name>.parquet`` (one row per regime, method,
seed and block: the columns of ``closed_loop.parquet`` plus ``offset_db``, ``clutter_dbm``, the
CRB columns and ``n_lit``) with ``<name>.meta.json``, and the per-target table
``tables/<name>_targets.parquet`` (inference blocks; one row per regime, method, seed, block and
target: post-integration SNR, lit, detected within ``sweep.detection_tol_deg``, per-target CRBs).
Both are written atomically.
"""
from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import numpy as np
import pandas as pd

from rfstudy.estimators import bounds
from rfstudy.estimators.metrics import band95

from rfstudy.core import safeio
from rfstudy.study import diagnostics, runner
from rfstudy.sim.array import nearest_beam, steering
from rfstudy.study.runner import parse_list
from rfstudy.sim.scene import BlockWalk

TABLE_NAME = "sensing_regimes"
REGIME_COLUMNS = ("offset_db", "clutter_dbm")
CRB_COLUMNS = {
    "crb_rx_deg": "receive-only (deterministic) CRB, root-sum over the lit targets of block l, clutter as interference [deg]",
    "crb_full_deg": "full CRB with the known X, same targets, clutter as interference [deg]",
    "crb_rx_noise_deg": "receive-only CRB, lit targets, noise only [deg]",
    "crb_full_noise_deg": "full CRB, lit targets, noise only [deg]",
    "crb_fitted_deg": "full CRB, lit targets, the clutter an unknown monostatic channel of doa.monostatic_terms slow terms estimated from the block (bounds.fitted_clutter_crb; regimes with clutter only) [deg]",
    "n_lit": "number of targets of block l whose nearest codebook beam was probed in block l",
}
NO_CLUTTER_BELOW_DB = 100.0   # a clutter power this far below the noise is labelled "none"


def methods(params) -> list[str]:
    """``run.methods + run.extra_methods + run.beyond_methods + sweep.clutter_methods`` (order
    kept, duplicates dropped)."""
    return list(dict.fromkeys([*params.run.methods, *params.run.get("extra_methods", []),
                               *params.run.get("beyond_methods", []), *params.sweep.get("clutter_methods", [])]))


def has_clutter(params, clutter_dbm: float) -> bool:
    """Whether a regime of this clutter power has clutter (:func:`clutter_label` is not ``none``)."""
    return clutter_dbm > params.system.noise_power_dbm - NO_CLUTTER_BELOW_DB


def clutter_label(params, clutter_dbm: float) -> str:
    """``"none"`` for a clutter power at least 100 dB below the noise, else ``"<x> dBm"``."""
    if not has_clutter(params, clutter_dbm):
        return "none"
    return f"{clutter_dbm:g} dBm"


def regime_params(params, offset_db: float, clutter_dbm: float):
    """The profile with the regime's two overrides (validated)."""
    return params.with_overrides(**{"system.reflectivity_offset_db": float(offset_db),
                                    "clutter.total_power_dbm": float(clutter_dbm)})


def regimes(params, method_list=None) -> list[dict]:
    """The regimes of the profile's ``sweep`` section, each ``{offset_db, clutter_dbm, methods}``:
    every offset of ``sweep.offsets_db`` and ``sweep.coarse_offsets_db`` (ascending) times every
    clutter power; the methods of a regime are those that run at its offset (those of
    ``sweep.clutter_methods`` at the fine offsets of the regimes with clutter only)."""
    sw = params.sweep
    ms = methods(params) if method_list is None else list(method_list)
    fine, clutter_only = set(sw.fine_methods), set(sw.get("clutter_methods", []))

    def runs_at(m, offset, clutter):
        if m in clutter_only:
            return offset in sw.offsets_db and has_clutter(params, clutter)
        return offset in (sw.offsets_db if m in fine else sw.coarse_offsets_db)

    out = []
    for c in sw.clutter_dbm:
        for o in sorted(set(sw.offsets_db) | set(sw.coarse_offsets_db)):
            here = [m for m in ms if runs_at(m, o, c)]
            if here:
                out.append({"offset_db": float(o), "clutter_dbm": float(c), "methods": here})
    return out


# ------------------------------------------------------------------------ per-block quantities
def _walk(params, n_targets: int, seed: int, beams_of: dict[int, np.ndarray]) -> dict:
    """Re-simulate the scene of ``seed`` (its evolution never depends on the beams) with the
    runner's block simulator: in every block l of ``beams_of`` (block -> the codebook beams the run
    probed there) the walk (:class:`rfstudy.sim.scene.BlockWalk`) rebuilds X_l with equal powers
    and the symbols ``[seed, 1, l]``; returns per such block X_l, the targets' angles,
    coefficients, Dopplers and distances, and the clutter as interference (:meth:`rfstudy.sim.scene.Scene.clutter_powers`)."""
    walk = BlockWalk(params, n_targets, seed=seed)
    scene = walk.scene
    blocks = sorted(beams_of)
    out = {k: [] for k in ("X", "angles", "gains", "dopplers", "distances", "c_ang", "c_pow", "c_dop")}
    last = blocks[-1] if blocks else -1
    for l in range(last + 1):
        if l in beams_of:
            walk.steer(beams_of[l])
            blk = walk.simulate()
            ang, gain, dop = scene.target_scatterers()
            c_ang, c_pow, c_dop = scene.clutter_powers(blk.transmit)
            for k, v in (("X", blk.transmit), ("angles", ang), ("gains", gain), ("dopplers", dop),
                         ("distances", scene.distances), ("c_ang", c_ang), ("c_pow", c_pow), ("c_dop", c_dop)):
                out[k].append(v)
        walk.advance()
    return {k: np.stack(v) if v else np.zeros(0) for k, v in out.items()}


def block_bounds(run_table: pd.DataFrame, params, *, tol_deg: float = 2.0, chunk: int = 32
                 ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """CRBs, lit targets and detections of one run (one method, Q, seed) on its inference blocks.

    Returns ``(per_block, per_target)``: per block the columns of :data:`CRB_COLUMNS` (keyed by
    ``block``); per target ``block``, ``target``, ``snr_db`` (post-integration SNR of target q in
    block l under X_l: :math:`|\\beta_q|^2\\sum_n|\\mathbf a_t^H\\mathbf s[n]|^2/\\sigma_r^2`),
    ``distance_m``, ``lit``, ``detected`` (some estimate of row l within ``tol_deg`` of the
    target's scored state, block l+1) and the per-target ``crb_rx_deg``, ``crb_full_deg``
    (clutter as interference; sqrt of the bound, inf without information).
    """
    sy = params.system
    g = run_table.sort_values("block")
    seed, q = int(g["seed"].iloc[0]), int(g["Q"].iloc[0])
    inf = g[g["phase"].astype(str) == "inference"]
    blocks = inf["block"].to_numpy(int)
    beams = [np.array([int(b) for b in s_.split(",")]) for s_ in inf["beams"]]
    data = _walk(params, q, seed, dict(zip(blocks.tolist(), beams)))
    X, ang, gain, dop = data["X"], data["angles"], data["gains"], data["dopplers"]
    c_ang, c_pow, c_dop = data["c_ang"], data["c_pow"], data["c_dop"]
    kw = dict(n_rx=sy.n_rx, slot_duration=sy.slot_duration_s, noise_power=params.noise_power_w)
    res = {k: np.full(ang.shape, np.nan) for k in ("rx", "full", "rx_noise", "full_noise", "fitted")}
    every = int(params.sweep.crb_every)
    with_clutter = c_ang.shape[1] > 0 and clutter_label(params, params.clutter.total_power_dbm) != "none"
    todo = np.flatnonzero((blocks - blocks.min() if len(blocks) else blocks) % every == 0)
    for s in range(0, len(todo), chunk):
        sl = todo[s:s + chunk]
        args = (X[sl], ang[sl], gain[sl], dop[sl])
        white = bounds.angle_crbs(*args, **kw)
        res["rx_noise"][sl], res["full_noise"][sl] = white["rx"], white["full"]
        if with_clutter:
            col = bounds.angle_crbs(*args, clutter=(c_ang[sl], c_pow[sl], c_dop[sl]), **kw)
            res["rx"][sl], res["full"][sl] = col["rx"], col["full"]
            res["fitted"][sl] = bounds.fitted_clutter_crb(*args, terms=params.doa.monostatic_terms, **kw)
        else:
            res["rx"][sl], res["full"][sl] = white["rx"], white["full"]
    a_t = steering(ang, sy.n_tx)                                                  # (B, Q, Nt)
    best = nearest_beam(ang, sy.codebook_size)                                    # (B, Q)
    lit = np.stack([np.isin(b_, bm) for b_, bm in zip(best, beams)])
    snr = np.abs(gain) ** 2 * np.sum(np.abs(a_t.conj() @ X) ** 2, axis=-1) / params.noise_power_w
    per_block = pd.DataFrame({"block": blocks, "n_lit": lit.sum(1)})
    for key, col in (("rx", "crb_rx_deg"), ("full", "crb_full_deg"), ("rx_noise", "crb_rx_noise_deg"),
                     ("full_noise", "crb_full_noise_deg"), ("fitted", "crb_fitted_deg")):
        rs = bounds.root_sum_deg(np.nan_to_num(res[key], nan=0.0, posinf=np.inf), lit)   # an infinite bound stays infinite
        per_block[col] = np.where(np.isnan(res[key]).any(1), np.nan, rs)
    est = np.radians(parse_list(inf["est_angles_deg"]))                            # (B, K)
    scored = np.radians(parse_list(inf["true_angles_deg"]))                         # block l+1, (B, Q)
    detected = (np.abs(scored[:, :, None] - est[:, None, :]) < np.radians(tol_deg)).any(-1)
    per_target = pd.DataFrame({
        "block": np.repeat(blocks, q), "target": np.tile(np.arange(q), len(blocks)),
        "snr_db": 10 * np.log10(np.maximum(snr, 1e-300)).ravel(),
        "distance_m": data["distances"].ravel(),
        "lit": lit.ravel(), "detected": detected.ravel(),
        "crb_rx_deg": np.degrees(np.sqrt(res["rx"])).ravel(),
        "crb_full_deg": np.degrees(np.sqrt(res["full"])).ravel(),
        "crb_fitted_deg": np.degrees(np.sqrt(res["fitted"])).ravel(),
    })
    return per_block, per_target


# ------------------------------------------------------------------------ the sweep
def _write(table: pd.DataFrame, path: Path) -> None:
    """Atomically, through a temp name unique to this writer (:func:`rfstudy.core.safeio.atomic_write`):
    a fixed ``.<name>.tmp`` is what another notebook's clean-up of stale temps in the same tables
    folder deletes (``make figures`` runs notebooks 06 and 07 side by side)."""
    safeio.atomic_write(path, lambda f: table.to_parquet(f, index=False))


def run_sweep(params, *, out, method_list=None, seeds=None, force: bool = False, progress: bool | str = True,
              table_name: str = TABLE_NAME) -> pd.DataFrame:
    """Run every regime of :func:`regimes` (one :func:`rfstudy.study.runner.run_study` per regime, at
    Q = ``scene.n_targets``; on Dask all regimes' runs are submitted first, so they run side by
    side while the bounds of finished regimes are computed here), add the references and the CRBs, and write the tables (module
    docstring). Returns the per-block table; :func:`load_sweep` reads both tables back.

    The per-regime combined tables of ``run_study`` go to ``tables/<table_name>_runs/``.
    """
    from rfstudy.study import store
    from rfstudy.study import keys

    out = Path(out)
    q = int(params.scene.n_targets)
    tol = float(params.sweep.detection_tol_deg)
    runs_dir = out / "tables" / f"{table_name}_runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    blocks_out, targets_out, regime_meta = [], [], []
    todo = [(reg, regime_params(params, reg["offset_db"], reg["clutter_dbm"])) for reg in regimes(params, method_list)]
    if not force:   # every regime's runs on the cluster at once (Dask; nothing on the sequential path)
        runner.submit_studies([dict(params=P, methods=reg["methods"], q_values=[q], seeds=seeds) for reg, P in todo],
                              out=out)
    for reg, P in todo:
        o, c = reg["offset_db"], reg["clutter_dbm"]
        name = f"offset{o:g}_clutter{c:g}"
        t_reg = time.perf_counter()
        table = runner.run_study(P, out=out, methods=reg["methods"], q_values=[q], seeds=seeds, force=force,
                                 progress=progress, table_name=f"{table_name}_runs/{name}")
        _, meta = runner.load_study(out, table_name=f"{table_name}_runs/{name}")
        t_runs = time.perf_counter() - t_reg
        parts = []
        for (method, seed), g in table.groupby(["method", "seed"], observed=True):
            per_block, per_target = block_bounds(g, P, tol_deg=tol)
            parts.append(g.merge(per_block, on="block", how="left"))
            per_target.insert(0, "seed", int(seed))
            per_target.insert(0, "method", str(method))
            targets_out.append(per_target.assign(offset_db=o, clutter_dbm=c))
        refs = diagnostics.reference_predictors(table, P)
        blocks_out.append(pd.concat(parts + [refs], ignore_index=True).assign(offset_db=o, clutter_dbm=c))
        regime_meta.append({"offset_db": o, "clutter_dbm": c, "clutter": clutter_label(params, c),
                            "methods": reg["methods"], "runs": meta["runs"], "runs_s": round(t_runs, 3),
                            "bounds_s": round(time.perf_counter() - t_reg - t_runs, 3)})
    table = pd.concat(blocks_out, ignore_index=True)
    table["phase"] = pd.Categorical(table["phase"].astype(str), categories=["training", "inference"])
    targets = pd.concat(targets_out, ignore_index=True)
    tables_dir = out / "tables"
    _write(table, tables_dir / f"{table_name}.parquet")
    _write(targets, tables_dir / f"{table_name}_targets.parquet")
    columns = {c: runner.COLUMNS.get(c, CRB_COLUMNS.get(c, "tracker diagnostic")) for c in table.columns}
    columns.update(offset_db="system.reflectivity_offset_db of the regime [dB]",
                   clutter_dbm="clutter.total_power_dbm of the regime [dBm]")
    meta = {
        "profile": params.profile, "params_source": params.source, "params_digest": params.digest(),
        "n_targets": q, "seeds": [int(s) for s in (params.seeds if seeds is None else seeds)],
        "methods": methods(params) if method_list is None else list(method_list),
        "references": list(diagnostics.REFERENCES), "regimes": regime_meta,
        "n_rows": int(len(table)), "n_target_rows": int(len(targets)), "columns": columns,
        "code_version": keys.code_version(), "git_commit": store.git_commit(), "versions": store.versions(),
        "python": platform.python_version(), "host": platform.node(),
        "wall_s": round(time.perf_counter() - t0, 3), "parameters": params.to_dict(),
    }
    safeio.write_text(tables_dir / f"{table_name}.meta.json", json.dumps(meta, indent=1, default=str))
    return table


def load_sweep(out, *, table_name: str = TABLE_NAME) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """Read back ``(per_block, per_target, meta)`` written by :func:`run_sweep`."""
    d = Path(out) / "tables"
    return (pd.read_parquet(d / f"{table_name}.parquet"), pd.read_parquet(d / f"{table_name}_targets.parquet"),
            json.loads((d / f"{table_name}.meta.json").read_text()))


# ------------------------------------------------------------------------ summaries
SUMMARY_METRICS = ("rsse_angle_deg_assign", "rsse_distance_m_assign", "gospa", "crb_rx_deg", "crb_full_deg",
                   "crb_rx_noise_deg", "crb_full_noise_deg", "crb_fitted_deg")


def per_seed(table: pd.DataFrame, metrics=SUMMARY_METRICS) -> pd.DataFrame:
    """Inference averages per (offset_db, clutter_dbm, method, seed): what :func:`summarise`
    takes the mean and the band of (the CRB columns over the blocks where they are finite)."""
    t = table[table["phase"].astype(str) == "inference"]
    metrics = [m for m in metrics if m in t.columns]
    crb = [m for m in metrics if m.startswith("crb_")]
    t = t.assign(**{m: t[m].replace([np.inf, -np.inf], np.nan) for m in crb})   # a bound without information
    return t.groupby(["offset_db", "clutter_dbm", "method", "seed"], observed=True)[metrics].mean()


def summarise(table: pd.DataFrame, metrics=SUMMARY_METRICS) -> pd.DataFrame:
    """Inference averages per (regime, method, seed), then mean and 95 % half-width (Student t,
    :func:`rfstudy.estimators.metrics.band95`; 0 with one seed) over seeds: one row per (offset_db, clutter_dbm, method). The CRB
    columns average the blocks where they are finite (a block whose lit targets include one with
    no angle information, e.g. two lit targets on one angle, is left out of the bound's mean)."""
    g = per_seed(table, metrics).groupby(["offset_db", "clutter_dbm", "method"], observed=True)
    n = g.size()
    std = g.std(ddof=1).fillna(0.0)
    band = pd.DataFrame(band95(std.to_numpy(), n.to_numpy()[:, None]), index=std.index, columns=std.columns)
    return g.mean().join(band.add_suffix("_band")).join(n.rename("n_seeds")).reset_index()


def first_below_reference(summary: pd.DataFrame, metric: str = "rsse_angle_deg_assign",
                          references=diagnostics.REFERENCES) -> pd.DataFrame:
    """Per (clutter, method): the smallest offset at which the method's inference average of
    ``metric`` is below every echo-free reference's in the same regime (NaN if never), and the
    offsets the method ran at. The tracking references (persistence, truth_cv) are no method."""
    rows = []
    methods = summary[~summary["method"].isin(tuple(references) + diagnostics.TRACKING_REFERENCES)]
    for (c, m), g in methods.groupby(["clutter_dbm", "method"]):
        ref = summary[(summary["clutter_dbm"] == c) & summary["method"].isin(references)]
        best_ref = ref.groupby("offset_db")[metric].min()
        g = g.sort_values("offset_db")
        below = [o for o, v in zip(g["offset_db"], g[metric]) if o in best_ref.index and v < best_ref[o]]
        rows.append({"clutter_dbm": c, "method": m, "first_offset_below_db": below[0] if below else np.nan,
                     "offsets_db": ",".join(f"{o:g}" for o in g["offset_db"])})
    return pd.DataFrame(rows)


def gap_to_bound(summary: pd.DataFrame, offset_db: float, metric: str = "rsse_angle_deg_assign",
                 bound: str = "crb_full_deg") -> pd.DataFrame:
    """Per (clutter, method) at ``offset_db``: the method's inference average of ``metric``, the
    bound's, their ratio and their difference in dB (20 log10 of the ratio)."""
    s = summary[(summary["offset_db"] == offset_db) & summary[bound].notna()]
    out = s[["clutter_dbm", "method", metric, bound]].copy()
    out["ratio"] = out[metric] / out[bound]
    out["above_db"] = 20 * np.log10(out["ratio"])
    return out.reset_index(drop=True)


def gap_to_fitted_bound(summary: pd.DataFrame, blocks: pd.DataFrame, targets: pd.DataFrame, offset_db: float,
                        metric: str = "rsse_angle_deg_assign") -> pd.DataFrame:
    """:func:`gap_to_bound` against ``crb_fitted_deg`` (the bound with the clutter estimated from
    the block; regimes with clutter), with per (clutter, method) at ``offset_db`` the medians of both
    full bounds over the same inference blocks (``crb_full_deg_median``, ``crb_fitted_deg_median``;
    a lit target of near-zero Doppler keeps next to no information once the clutter is estimated,
    and such blocks set the means, the fitted one's leaving out the blocks with none at all), their
    ratio in dB (``fitted_over_known_db``), and the share of lit target-blocks without angle
    information (an infinite bound) under each (``no_info_known``, ``no_info_fitted``)."""
    out = gap_to_bound(summary, offset_db, metric, bound="crb_fitted_deg")
    keys = ["clutter_dbm", "method"]
    at = blocks[(blocks["phase"].astype(str) == "inference") & (blocks["offset_db"] == offset_db)
                & blocks["crb_fitted_deg"].notna()]
    med = at.groupby(keys, observed=True)[["crb_full_deg", "crb_fitted_deg"]].median()
    out = out.join(med.add_suffix("_median"), on=keys)
    out["fitted_over_known_db"] = 20 * np.log10(out["crb_fitted_deg_median"] / out["crb_full_deg_median"])
    lit = targets[targets["lit"] & (targets["offset_db"] == offset_db) & targets["crb_fitted_deg"].notna()]
    no_info = lit.assign(known=np.isinf(lit["crb_full_deg"]), fitted=np.isinf(lit["crb_fitted_deg"])).groupby(
        keys, observed=True)[["known", "fitted"]].mean()
    return out.join(no_info.add_prefix("no_info_"), on=keys)


def detection_curve(targets: pd.DataFrame, *, edges_db=None, n_targets: int | None = None,
                    tol_deg: float = 2.0, sector_half_width: float = np.pi / 3) -> pd.DataFrame:
    """Detection probability against the per-target post-integration SNR, pooled over offsets and
    seeds: one row per (clutter_dbm, method, lit, SNR bin) with ``snr_db`` (bin centre), ``p``
    (share of target-blocks with an estimate within the tolerance), its 95 % half-width
    (binomial, normal approximation) and ``n``; bins with fewer than 5 target-blocks are dropped.
    ``chance`` (a column) is the rate of Q angles drawn uniformly over the sector,
    :math:`1-(1-2\\,\\mathrm{tol}/\\mathrm{width})^Q`."""
    snr = targets["snr_db"].to_numpy()
    if edges_db is None:
        lo, hi = np.floor(np.nanpercentile(snr, 1) / 10) * 10, np.ceil(np.nanpercentile(snr, 99) / 10) * 10
        edges_db = np.arange(lo, hi + 10, 10.0)
    edges = np.asarray(edges_db, float)
    t = targets.assign(snr_bin=pd.cut(targets["snr_db"], edges, labels=0.5 * (edges[:-1] + edges[1:])))
    g = t.groupby(["clutter_dbm", "method", "lit", "snr_bin"], observed=True)["detected"]
    res = pd.DataFrame({"p": g.mean(), "n": g.size()}).reset_index()
    res = res[res["n"] >= 5].rename(columns={"snr_bin": "snr_db"})
    res["snr_db"] = res["snr_db"].astype(float)
    res["band"] = 1.96 * np.sqrt(res["p"] * (1 - res["p"]) / res["n"])
    q = int(targets["target"].max()) + 1 if n_targets is None else int(n_targets)
    width = 2.0 * np.degrees(sector_half_width)
    res["chance"] = 1.0 - (1.0 - min(1.0, 2.0 * tol_deg / width)) ** q
    return res.reset_index(drop=True)

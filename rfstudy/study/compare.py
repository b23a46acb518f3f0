"""Labelled configurations of the closed loop on the same scenes, paired by seed: the tool behind
the tuning and evaluation tables of docs/decisions.md (``rfstudy compare``).

A *configuration* is a method with parameter overrides, e.g. ``music_clutter`` as it is, or
``stonesoup_gnn`` with ``{stonesoup.detector: music, doa.clutter_suppression: monostatic}``. Every
configuration runs one :class:`~rfstudy.study.closed_loop.ClosedLoop` per seed in this process
(nothing stored: a comparison is cheap methods on a few seeds), and the echo-free references of
:func:`rfstudy.study.diagnostics.reference_predictors` are scored on the same true states. The
scenes never depend on the beams or the method (common random numbers), so every configuration
sees the same truth; one whose overrides change the true states (the mobility, the sector) is
refused, as its pairing would mean nothing. With one seed there is no interval (``nan``).

* :func:`run_configs`: the inference means per (label, seed), a tidy table;
* :func:`summarise`: per label the mean with its 95 % Student t band over the seeds and the
  per-seed values, and the difference to each label of ``against`` paired by seed (mean, the ends
  of its 95 % t interval, the seeds on which the label is lower).
"""
from __future__ import annotations

from typing import Callable, Mapping

import numpy as np
import pandas as pd

from rfstudy.estimators.metrics import band95
from rfstudy.study import diagnostics
from rfstudy.study.closed_loop import ClosedLoop

METRICS = ("rsse_angle_deg_assign", "gospa", "rsse_distance_m_assign")
REFERENCES = ("grid", "train-mean")


def run_configs(params, configs: Mapping[str, tuple[str, dict]], seeds, n_targets: int | None = None,
                progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Inference means of :data:`METRICS` per (label, seed) for every configuration
    ``{label: (method, overrides)}`` and the echo-free references (labels ``grid``, ``train-mean``),
    at Q = ``n_targets`` (default ``scene.n_targets``)."""
    q = int(params.scene.n_targets if n_targets is None else n_targets)
    if not configs:
        raise ValueError("no configuration to compare")
    clash = sorted(set(configs) & set(REFERENCES))
    if clash:
        raise ValueError(f"label {clash[0]!r} is an echo-free reference's; choose another")
    rows = []
    for seed in seeds:
        truth = None
        for label, (method, overrides) in configs.items():
            p = params.with_overrides(**dict(overrides))
            table = ClosedLoop(p, method, q, int(seed)).run()
            inf = table[table["phase"] == "inference"]
            if truth is None:
                truth = table["true_angles_deg"].tolist()
                refs = diagnostics.reference_predictors(table, p, tracking=False)
                for name, g in refs[refs["phase"] == "inference"].groupby("method"):
                    rows.append({"label": name, "seed": int(seed), **{m: float(g[m].mean()) for m in METRICS}})
            elif table["true_angles_deg"].tolist() != truth:
                raise ValueError(f"configuration {label!r} changes the scenes of seed {seed}: "
                                 "its overrides must leave the scene, Q and the link budget alone")
            rows.append({"label": label, "seed": int(seed), **{m: float(inf[m].mean()) for m in METRICS}})
            if progress:
                progress(f"{label} seed {seed}: angle {rows[-1][METRICS[0]]:.2f} deg")
    return pd.DataFrame(rows)


def summarise(table: pd.DataFrame, against=REFERENCES, metric: str = METRICS[0]) -> pd.DataFrame:
    """One row per label: ``mean``, ``band95`` (half-width of the 95 % t interval over the seeds),
    ``per_seed`` (the values, seeds ascending), and for each label ``o`` of ``against`` present:
    ``minus_<o>`` (the mean of the per-seed differences), ``minus_<o>_lo`` / ``_hi`` (its 95 % t
    interval) and ``minus_<o>_better`` (the seeds on which the label is lower)."""
    wide = table.pivot_table(index="seed", columns="label", values=metric, sort=True)
    n = len(wide)
    rows = []
    for label in dict.fromkeys(table["label"]):
        v = wide[label]
        row = {"label": label, "seeds": n, "mean": float(v.mean()),
               "band95": float(band95(v.std(ddof=1), n)) if n > 1 else np.nan,
               "per_seed": " ".join(f"{x:.2f}" for x in v)}
        for o in against:
            if o == label or o not in wide:
                continue
            d = v - wide[o]
            half = float(band95(d.std(ddof=1), n)) if n > 1 else np.nan
            row.update({f"minus_{o}": float(d.mean()), f"minus_{o}_lo": float(d.mean()) - half,
                        f"minus_{o}_hi": float(d.mean()) + half, f"minus_{o}_better": int((d < 0).sum())})
        rows.append(row)
    return pd.DataFrame(rows).set_index("label")


def markdown(summary: pd.DataFrame, against=REFERENCES, unit: str = "deg") -> str:
    """The summary as a Markdown table: mean ± band, each paired difference with its interval."""
    head = ["label", f"mean ± 95 % t [{unit}]"] + [f"− {o} (95 % t), seeds lower" for o in against] + ["per seed"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for label, r in summary.iterrows():
        cells = [f"`{label}`", f"{r['mean']:.2f}" + ("" if pd.isna(r["band95"]) else f" ± {r['band95']:.2f}")]
        for o in against:
            key = f"minus_{o}"
            if key not in r or pd.isna(r[key]):
                cells.append("")
                continue
            interval = "" if pd.isna(r[key + "_lo"]) else f" ({r[key + '_lo']:+.2f}, {r[key + '_hi']:+.2f})"
            cells.append(f"{r[key]:+.2f}{interval}, {int(r[key + '_better'])}/{int(r['seeds'])}")
        cells.append(r["per_seed"])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def parse_config(spec: str, parse_overrides) -> tuple[str, tuple[str, dict]]:
    """``LABEL=METHOD`` or ``LABEL=METHOD:OVERRIDES`` (a YAML flow mapping ``{a.b: 1}`` or
    ``a.b=1; c.d=2``) -> ``(label, (method, overrides))``; ``parse_overrides`` is the profile
    loader's (it names what it cannot read)."""
    label, eq, rest = spec.partition("=")
    method, _, overrides = rest.partition(":")
    if not eq or not label.strip() or not method.strip():
        raise ValueError(f"--config {spec!r}: expected LABEL=METHOD or LABEL=METHOD:{{key: value, ...}}")
    return label.strip(), (method.strip(), parse_overrides(overrides.strip(), source=f"--config {label.strip()}"))


def seed_list(spec: str) -> list[int]:
    """``0,1,2`` or ``100-104`` (or a mix) -> the seeds."""
    out = []
    for part in (s.strip() for s in spec.split(",") if s.strip()):
        lo, dash, hi = part.partition("-")
        if not lo.isdigit() or (dash and not hi.isdigit()):
            raise ValueError(f"--seeds {spec!r}: expected numbers like 0,1,2 or 100-104")
        out += list(range(int(lo), int(hi) + 1)) if dash else [int(lo)]
    if not out:
        raise ValueError(f"--seeds {spec!r}: no seed (a range runs upwards: 100-104)")
    if len(set(out)) != len(out):
        raise ValueError(f"--seeds {spec!r}: a seed is repeated")
    return out
